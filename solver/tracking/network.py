"""The detector's own blendshape scores as a measurement in the fit, for the shapes 68 points
barely see.

MediaPipe's FaceLandmarker scores 51 ARKit blendshapes per frame (all but tongueOut) with a small
network (:mod:`solver.landmarks.scores`). It reads a crying face as a smile of 0.87 (issue 16's
held-out clip) and barely moves the brows (``benchmarks/bench_real.py``'s peer row: brows 0.22 of
the truth), so it is not the answer; but for the shapes whose motion the 68 points hardly show —
puffed cheeks, rolled or pressed lips, a shrug, a jaw pushed forward — it looks at the whole face
where the fit can only guess from a few points and the prior. :func:`network_targets` turns a
take's scores into per-frame targets for those shapes (:data:`QUIET_SHAPES`), measured from the
take's own level, and the tracker adds them to the fit as
:class:`~solver.tracking.lids.MeasuredTerm` with ``settings.network_weight``.

Why the take's median is the zero: the network reads a resting face as more than 0 for some of
these shapes, and the performer's rest is what the calibrated fit calls 0. On bench_real's true-
neutral frames it reads mouthPress at 0.09–0.31 on average (up to 0.40 on breakingbad) and
james_turned's mouthShrugLower at 0.30 (a one-off read of the peer scores). A take rarely holds one
of these shapes for more than half its frames, so the median is its rest level. A one-off sweep on
``bench_real.py``'s MediaPipe tracks (weight 200, with mouthPucker and mouthFunnel in the set and
the term in the rest trials then): with the scores raw the neutral bias rose 0.042 → 0.048,
measured from their 5th percentile 0.048, from the median 0.043, while the 3D error fell 0.105 →
0.097 cm.

``python benchmarks/bench_real.py``, all faces, without → with this term (weight 200):
MediaPipe neutral 0.042 → 0.044, blink 0.82 → 0.94 (breakingbad's 3/4 view 0.23 → 0.57, whose
landmarks never shut far enough for :func:`~solver.tracking.lids.closed_levels`), smile 0.50,
jaw 0.86 → 0.85, brows 0.63, false-activation mean 0.071 → 0.070, 3D error 0.105 → 0.103 cm;
dlib blink 0.66 → 0.84, 3D 0.129 → 0.125 cm. A one-off prototype of the blinks gave 0.86 / 0.92
at 1.5 × / 5 × the weight. The hand labels of the real videos (``benchmarks/check_labels.py``)
stay 37 of 37; with MediaPipe their shut eyes read 0.93–0.98 (was 0.88–0.95), their smiling open
eyes 0.13–0.17 (was 0.22–0.29).
"""

from __future__ import annotations

import numpy as np

from ..names import map_shape_names

#: ARKit shapes the network measures for the fit: those 68 points barely see. Not the smile (the
#: network reads crying as smiling), the brows (it barely moves them), the lids' widening and
#: squint (the lids' own term reads the opening from the landmarks, :mod:`solver.tracking.lids`;
#: the blinks join apart, :data:`BLINK_SHAPES`) or the gaze (the irises,
#: :mod:`solver.tracking.gaze`). One-off sweeps (MediaPipe, the term then in the rest trials too):
#: adding mouthSmile at weight 200–400 raised the smile peak 0.50 → 0.58–0.62 but the neutral bias
#: 0.043 → 0.047–0.050 and the 3D error 0.097 → 0.101 cm, and it lowered the 3/4-view face's smile
#: (0.70 → 0.54–0.57); mouthStretch and mouthLowerDown left the smile at 0.51. mouthPucker and
#: mouthFunnel are left out because the network reads a talking mouth as puckered: with them the
#: real videos' never-puckered segments read mouthPucker up to 0.13 / 0.15 (0.06 / 0.05 without the
#: term, 0.23 / 0.25 at weight 1000, over the labels' 0.2), for 0.002 cm of the bench's 3D error.
QUIET_SHAPES = ("cheekPuff", "mouthRollLower", "mouthRollUpper", "mouthPressLeft", "mouthPressRight",
                "mouthDimpleLeft", "mouthDimpleRight", "mouthShrugLower", "mouthShrugUpper", "jawForward")


#: The network's blink scores also join the fit, each eye measured from the take's median (open)
#: to its 99th percentile (the take's fullest blinks), with this × ``network_weight``: its raw
#: blink peaks are person-dependent (99th percentiles 0.34–0.66 on ``bench_real.py``'s faces,
#: whose eyes the truth shuts fully, with james's medians, open, at 0.27–0.39; a one-off read of
#: the peer scores), so only the take's own range says what shut is, as
#: :func:`solver.tracking.lids.closed_levels` does for the landmarks.
BLINK_SHAPES = ("eyeBlinkLeft", "eyeBlinkRight")
BLINK_SCALE = 5.0
#: An eye whose 99th percentile is less than this above its median has no blink the network
#: saw: it gets no blink target.
MIN_BLINK_RANGE = 0.15


def network_targets(scores, rig_names: list[str], blink_scale: float = BLINK_SCALE
                    ) -> dict[int, list[tuple[int, float, float]]] | None:
    """Frame index → ``[(rig column, target weight, weight scale)]`` from a take's
    :class:`~solver.landmarks.scores.TakeScores`, for the :data:`QUIET_SHAPES` and (scaled by
    ``blink_scale``; 0: not) the :data:`BLINK_SHAPES` the rig has; None when there are none.

    A quiet shape's target is its score above the take's median, rescaled so that 1 stays 1:
    ``clip((s − m) / (1 − m), 0, 1)``; a blink's is ``clip((s − m) / (p99 − m), 0, 1)``.

    >>> from solver.landmarks.scores import TakeScores
    >>> s = TakeScores()
    >>> for f, v in enumerate([0.1, 0.1, 0.1, 0.55, 1.0]):
    ...     s.add(f, ["cheekPuff", "jawOpen"], np.array([v, 0.5]))
    >>> t = network_targets(s, ["jawOpen", "cheekPuff_L", "cheekPuff_R"])
    >>> t[0], [(c, round(v, 3), k) for c, v, k in t[3]]
    ([(1, 0.0, 1.0), (2, 0.0, 1.0)], [(1, 0.5, 1.0), (2, 0.5, 1.0)])
    """
    if scores is None or not len(scores) or scores.names is None:
        return None
    frames = sorted(scores.by_frame)
    out: dict[int, list[tuple[int, float, float]]] = {f: [] for f in frames}
    for wanted, scale, full in ((QUIET_SHAPES, 1.0, _full_at_one), (BLINK_SHAPES, blink_scale, _full_at_peak)):
        picked = [n for n in scores.names if n in wanted]
        mapping = map_shape_names(picked, list(rig_names))
        columns = [t for t in range(len(rig_names)) if mapping.matrix[t].any()]
        if scale <= 0 or not columns:
            continue
        at = [scores.names.index(n) for n in picked]
        values = np.array([scores.by_frame[f][at] for f in frames])          # (T, Q)
        rest = np.nanmedian(values, axis=0)
        measured = np.clip((values - rest) / np.maximum(full(values) - rest, 1e-6), 0.0, 1.0)
        M = mapping.matrix[columns]                                          # (C, Q)
        unusable = (~np.isfinite(measured)).astype(float) @ (M != 0).T > 0   # NaN: no target there
        measured = np.nan_to_num(measured) @ M.T
        for k, f in enumerate(frames):
            out[f] += [(c, float(v), scale) for c, v, bad in zip(columns, measured[k], unusable[k]) if not bad]
    return out if any(out.values()) else None


def _full_at_one(values: np.ndarray) -> np.ndarray:
    return np.ones(values.shape[1])


def _full_at_peak(values: np.ndarray) -> np.ndarray:
    """Each eye's 99th percentile, NaN for an eye with no blink the network saw."""
    top = np.nanpercentile(values, 99, axis=0)
    return np.where(top - np.nanmedian(values, axis=0) >= MIN_BLINK_RANGE, top, np.nan)
