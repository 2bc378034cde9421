"""Clips with known weights from real Live Link takes, and per-shape scores of a solve against them.

The benchmark with the real detector in the loop (``benchmarks/bench_real.py``) animates several
faces with weights taken from a real Live Link Face take: a few windows of the take (its real blinks,
smiles, jaw and brows, with their timing), only the channels in :data:`DRIVEN` (every other shape is
exactly zero, so any weight it gets is a false activation), separated by stretches of true neutral
(all weights zero). :func:`livelink_clip` builds those weights; :func:`score_take` scores a solve:

* **neutral bias** — mean |w| over every shape on the true-neutral frames (and the worst shape);
* **peak ratio and lag** per group of shapes (blink, smile, jaw, brows) — for every event of the
  truth (a run above :data:`EVENT_LEVEL` of the curve's peak), the solved maximum near the event over
  the true maximum, and the shift (frames, + = late) that best aligns the solved curve with the truth
  there (cross-correlation within ±:data:`MAX_LAG` frames);
* **false activation** — max and mean weight of the shapes the clip never uses;
* **3D error** — mean per-vertex face error (rig units, cm for ICT) of the solved weights against the
  true ones (:func:`solver.evaluation.metrics.weight_vertex_errors`), when a rig is given.

Lost frames (NaN rows) count as weight 0 for peaks (a missed blink is a miss) and are left out of
the neutral and false-activation means.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import FacecapError

#: ARKit channels a benchmark clip drives; every other shape stays exactly 0.
DRIVEN = ("eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "mouthSmileRight", "jawOpen",
          "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "browDownLeft", "browDownRight")

#: Channels a warped clip cannot show (its irises are the photo's; ICT-FaceKit has no tongue):
#: left out of :func:`take_channels`.
UNSHOWABLE = ("eyeLook", "tongueOut")


def take_channels(names: list[str]) -> tuple[str, ...]:
    """Every blendshape channel of a take (ARKit, e.g. Live Link's PascalCase ``MouthSmileLeft``)
    but the :data:`UNSHOWABLE` ones: the truth of ``bench_real.py --truth full``, where a smile
    comes with the companions the performer really made (at alex_rom_4's smile peak, row 1115:
    mouthSmile 0.83 with mouthUpperUp 0.6, mouthStretch 0.54, mouthLowerDown 0.5,
    mouthShrugUpper 0.46).

    >>> take_channels(["EyeBlinkLeft", "EyeLookInLeft", "MouthSmileLeft", "TongueOut"])
    ('EyeBlinkLeft', 'MouthSmileLeft')
    """
    lowered = tuple(u.lower() for u in UNSHOWABLE)
    return tuple(n for n in names if not n.lower().startswith(lowered))


#: Shape groups scored for peaks and lag: group → ARKit base names (sides are matched by
#: :func:`solver.names.shape_key`, so ``eyeBlink`` covers eyeBlinkLeft, eyeBlink_L, …).
GROUPS = {"blink": ("eyeBlink",), "smile": ("mouthSmile",), "jaw": ("jawOpen",),
          "brows": ("browInnerUp", "browOuterUp", "browDown")}

EVENT_LEVEL = 0.5   # an event: the truth above half its curve's peak
MIN_PEAK = 0.3      # curves whose true peak is lower are not scored for peaks
MAX_LAG = 6         # frames searched either side for the lag
NEUTRAL_LEVEL = 1e-6

#: Targets of issue 16 (printed next to the table; the benchmark asserts nothing).
TARGETS = {"neutral": "≤ 0.05", "blink": "≥ 0.90, lag ≤ 1", "smile": "≥ 0.85", "jaw": "≥ 0.85",
           "brows": "≥ 0.85", "false": "≤ 0.10"}


def livelink_clip(names: list[str], weights: np.ndarray, windows: list[tuple[int, int]],
                  pad: int = 15, ramp: int = 6, driven: tuple[str, ...] = DRIVEN) -> np.ndarray:
    """ARKit weights (T, len(names)) of a clip: ``pad`` neutral frames, then each window of the take
    (rows ``a:b``, only the ``driven`` channels, faded in and out over ``ramp`` frames), each
    followed by ``pad`` neutral frames. Values are clipped to [0, 1]."""
    W = np.clip(np.asarray(weights, np.float64), 0.0, 1.0)
    lower = [n.lower() for n in names]
    keep = np.zeros(len(names), bool)
    for d in driven:
        if d.lower() not in lower:
            raise FacecapError(f"the take has no {d!r} channel")
        keep[lower.index(d.lower())] = True
    parts = [np.zeros((pad, len(names)))]
    for a, b in windows:
        if not 0 <= a < b <= len(W):
            raise FacecapError(f"window {a}:{b} is outside the take's {len(W)} rows")
        seg = W[a:b] * keep
        n = min(ramp, (b - a) // 2)
        if n > 0:
            fade = 0.5 - 0.5 * np.cos(np.pi * (np.arange(n) + 1) / (n + 1))
            seg[:n] *= fade[:, None]
            seg[-n:] *= fade[::-1, None]
        parts += [seg, np.zeros((pad, len(names)))]
    return np.concatenate(parts)


def group_columns(names: list[str]) -> dict[str, list[int]]:
    """Column indices of each of :data:`GROUPS` in ``names`` (a rig's or ARKit names)."""
    from ..names import shape_key

    out: dict[str, list[int]] = {}
    for group, bases in GROUPS.items():
        keys = {shape_key(b)[0] for b in bases}
        out[group] = [i for i, n in enumerate(names) if shape_key(n)[0] in keys]
    return out


def events(curve: np.ndarray, level: float = EVENT_LEVEL) -> list[tuple[int, int]]:
    """Runs ``(start, end)`` (end exclusive) where ``curve`` ≥ ``level`` × its maximum.

    >>> events(np.array([0, .2, .9, 1, .3, 0, .8, .1]))
    [(2, 4), (6, 7)]
    """
    c = np.asarray(curve, np.float64)
    peak = float(c.max()) if c.size else 0.0
    if peak <= 0:
        return []
    on = np.r_[False, c >= level * peak, False]
    edges = np.flatnonzero(np.diff(on.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def best_lag(truth: np.ndarray, solved: np.ndarray, a: int, b: int, max_lag: int = MAX_LAG) -> int:
    """The shift ``k`` (frames) maximising the correlation of ``truth[a:b]`` with ``solved[a+k:b+k]``
    (+ = the solve is late); 0 when the solve is flat there."""
    best, best_c = 0, -np.inf
    t = truth[a:b] - truth[a:b].mean()
    for k in range(-max_lag, max_lag + 1):
        if a + k < 0 or b + k > len(solved):
            continue
        s = solved[a + k:b + k] - solved[a + k:b + k].mean()
        norm = np.linalg.norm(s) * np.linalg.norm(t)
        if norm < 1e-9:
            continue
        c = float(t @ s) / norm
        if c > best_c + 1e-12 or (abs(c - best_c) <= 1e-12 and abs(k) < abs(best)):
            best, best_c = k, c
    return best


def peak_scores(truth: np.ndarray, solved: np.ndarray, margin: int = MAX_LAG
                ) -> list[tuple[float, int]]:
    """``(solved peak / true peak, lag)`` for every event of one shape's true curve.

    The solved peak is the maximum within ``margin`` frames of the event; the lag comes from
    :func:`best_lag` over the event widened by ``margin`` frames on each side.
    """
    t = np.asarray(truth, np.float64)
    s = np.nan_to_num(np.asarray(solved, np.float64), nan=0.0)
    if t.max(initial=0.0) < MIN_PEAK:
        return []
    out = []
    for a, b in events(t):
        lo, hi = max(0, a - margin), min(len(t), b + margin)
        true_peak = float(t[a:b].max())
        out.append((float(s[lo:hi].max()) / true_peak, best_lag(t, s, lo, hi)))
    return out


@dataclass
class TakeScores:
    """Scores of one solve against a clip's truth (see the module docstring)."""

    neutral_mean: float
    neutral_worst: str
    neutral_worst_mean: float
    peak: dict[str, float] = field(default_factory=dict)       # group → mean peak ratio
    lag: dict[str, float] = field(default_factory=dict)        # group → median lag (frames)
    n_events: dict[str, int] = field(default_factory=dict)
    false_max: float = float("nan")
    false_mean: float = float("nan")
    false_worst: str = ""
    error_3d: float = float("nan")
    n_lost: int = 0


def score_take(names: list[str], truth: np.ndarray, solved: np.ndarray, rig=None) -> TakeScores:
    """Score ``solved`` (T, N) against ``truth`` (T, N), both over ``names`` (NaN rows = lost).

    With ``rig`` (whose shapes are ``names``) the 3D face error is included.
    """
    truth = np.asarray(truth, np.float64)
    solved = np.asarray(solved, np.float64)
    if truth.shape != solved.shape or truth.shape[1] != len(names):
        raise FacecapError(f"truth {truth.shape} and solve {solved.shape} differ (or ≠ {len(names)} shapes)")
    ok = np.isfinite(solved).all(1)
    neutral = ok & (np.abs(truth).max(1) <= NEUTRAL_LEVEL)
    if neutral.any():
        per_shape = np.abs(solved[neutral]).mean(0)
        worst = int(per_shape.argmax())
        scores = TakeScores(float(per_shape.mean()), names[worst], float(per_shape[worst]))
    else:
        scores = TakeScores(float("nan"), "", float("nan"))
    scores.n_lost = int((~ok).sum())
    for group, cols in group_columns(names).items():
        results = [r for c in cols for r in peak_scores(truth[:, c], solved[:, c])]
        scores.n_events[group] = len(results)
        if results:
            scores.peak[group] = float(np.mean([r for r, _ in results]))
            scores.lag[group] = float(np.median([lag for _, lag in results]))
    unused = np.flatnonzero(np.abs(truth).max(0) <= NEUTRAL_LEVEL)
    if len(unused) and ok.any():
        vals = np.abs(solved[ok][:, unused])
        scores.false_max = float(vals.max())
        scores.false_mean = float(vals.mean())
        scores.false_worst = names[int(unused[vals.max(0).argmax()])]
    if rig is not None and ok.any():
        from .metrics import weight_vertex_errors

        err = weight_vertex_errors(rig, np.where(ok[:, None], solved, np.nan), truth,
                                   rig.vertex_region("face"))
        scores.error_3d = float(np.nanmean(err))
    return scores


# ----------------------------------------------------------------------------- hand labels

@dataclass
class LabelCheck:
    """One check of a hand-labelled segment: ``what`` was measured, its ``value`` and the verdict."""

    segment: str
    what: str
    value: float
    passed: bool


_OPS = {"<=": np.less_equal, ">=": np.greater_equal}


def _label_columns(base: str, names: list[str]) -> list[tuple[str, list[int]]]:
    """``(ARKit name, columns)`` a label's base name is checked on, the same for every naming.

    A base that ARKit has per side (``eyeBlink``) gives one check per side (an unsided source
    shape serves both); a base ARKit has once (``cheekPuff``) gives one check over every matching
    column (a rig that splits it L/R: the larger of the two per frame).
    """
    from ..names import ARKIT_NAMES, shape_key

    key = shape_key(base)[0]
    sides = sorted({shape_key(n)[1] for n in ARKIT_NAMES if shape_key(n)[0] == key})
    cols = {side: [i for i, n in enumerate(names) if shape_key(n) == (key, side)] for side in ("", "L", "R")}
    everything = cols[""] + cols["L"] + cols["R"]
    if not everything:
        return []
    if sides == ["L", "R"]:
        return [(f"{base}{word}", cols[side] or cols[""]) for side, word in (("L", "Left"), ("R", "Right"))]
    return [(base, everything)]


def check_labels(labels: dict, names: list[str], weights: np.ndarray) -> list[LabelCheck]:
    """Check solved or scored ``weights`` (T, len(names); NaN rows = no face) against hand labels.

    ``labels`` as in ``benchmarks/labels/*.json``: ``segments``, each with inclusive ``frames``
    ``[a, b]`` and ``checks`` ``{"shapes", "stat", "op", "value"}``. ``shapes`` lists ARKit base
    names (one check per ARKit shape: ``eyeBlink`` → eyeBlinkLeft and eyeBlinkRight, whatever the
    source's naming; see :func:`_label_columns`), or is ``"all"`` (the mean |w| over every shape, one
    check) or ``"lost"`` (``stat`` "fraction": the share of frames without a face). ``stat`` "mean"
    or "max" over the segment's frames with a face; a segment without any such frame fails its
    shape checks (the face was there and got lost). The list of checks is the same for every
    source, so sources can be compared check by check.
    """
    W = np.asarray(weights, np.float64)
    found = np.isfinite(W).all(1)
    out: list[LabelCheck] = []
    for seg in labels.get("segments", []):
        a, b = (int(x) for x in seg["frames"])
        if not 0 <= a <= b:
            raise FacecapError(f"label segment {seg.get('label')!r}: bad frames {seg['frames']}")
        rows = np.arange(a, min(b, len(W) - 1) + 1)
        for chk in seg.get("checks", []):
            op = _OPS.get(chk["op"])
            if op is None:
                raise FacecapError(f"label check {chk}: op must be <= or >=")
            target = float(chk["value"])
            if chk["shapes"] == "lost":
                value = float(np.mean(~found[rows])) if len(rows) else float("nan")
                out.append(LabelCheck(seg["label"], f"no face on {chk['op']} {target:g} of frames",
                                      value, bool(op(value, target))))
                continue
            ok_rows = rows[found[rows]]
            if chk["shapes"] == "all":
                targets = [("all shapes mean |w|", list(range(W.shape[1])))]
            else:
                targets = [t for base in chk["shapes"] for t in _label_columns(base, names)]
                if not targets:
                    raise FacecapError(f"label check {chk}: no shape named {', '.join(chk['shapes'])}")
            for what, c in targets:
                if not len(ok_rows):
                    value = float("nan")
                else:
                    block = np.abs(W[np.ix_(ok_rows, c)])
                    vals = block.mean(1) if chk["shapes"] == "all" else block.max(1)
                    value = float(vals.mean() if chk["stat"] == "mean" else vals.max())
                passed = bool(np.isfinite(value) and op(value, target))
                out.append(LabelCheck(seg["label"], f"{what} {chk['stat']} {chk['op']} {target:g}", value, passed))
    return out
