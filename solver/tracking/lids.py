"""The lids' own measurement of a blink: each eye's opening, read from its six landmarks against the
performer's calibrated rest, as a term of the weight fit.

Why: once the rest is calibrated (:mod:`solver.fitting.neutral`) the detected lids still solve as
too little eyeBlink — ``benchmarks/bench_real.py``: peaks 0.22 of the truth with MediaPipe, 0.18
with dlib; ``single_face.mp4``'s shut eyes 0.36. The 68-point fit explains a closing lid partly by
other shapes that move the same points (browDown on james's blinks, where the truth has none; a
one-off probe)
and the prior pulls the rest back. The eye aspect ratio (Soukupová and Čech 2016; the six lid points'
height over width, :func:`solver.landmarks.eyes.eye_aspect_ratio`) is a measurement of the lid's
closure alone: a brow that comes down does not change it.

What (:func:`lid_targets`, :class:`MeasuredTerm`): per eye, at the frame's pose, the aspect ratio of
the rig's calibrated rest projected (``r``), of the rest with that eye's eyeBlink shape at 1 (``c``)
and of the detected lids (``o``) give the closure the lids show, ``(r − o)/(r − c)`` clipped to 0..1;
the fit adds ``κ·(α_blink − closure)²`` for both eyes (and, where the rig has eyeWide, the same
opening read as eyeWide: ``κ·(α_wide − widening)²``, 0 for a closing lid). The landmark data and the prior still
decide the other shapes, and κ how far the lids' reading counts against them.
"""

from __future__ import annotations

import numpy as np

from ..landmarks.eyes import EYE_POINTS, eye_aspect_ratio
from ..names import shape_key
from .pose import project

#: The rig's shapes that close each eye (row 0 the performer's right eye, iBUG 36–41).
BLINK_SHAPES = ("eyeBlinkRight", "eyeBlinkLeft")
#: The rig's shapes that open each eye wider than at rest.
WIDE_SHAPES = ("eyeWideRight", "eyeWideLeft")


def _columns(names: list[str], shapes: tuple[str, str]) -> tuple[int, int] | None:
    keys = [shape_key(n) for n in names]
    want = [shape_key(n) for n in shapes]
    if not all(w in keys for w in want):
        return None
    return keys.index(want[0]), keys.index(want[1])


def blink_columns(names: list[str]) -> tuple[int, int] | None:
    """The rig's eyeBlink shape positions (right eye, left eye) in any naming, or None."""
    return _columns(names, BLINK_SHAPES)


def wide_columns(names: list[str]) -> tuple[int, int] | None:
    """The rig's eyeWide shape positions (right eye, left eye) in any naming, or None."""
    return _columns(names, WIDE_SHAPES)


def lid_targets(neutral: np.ndarray, deltas: np.ndarray, columns: tuple[int, int], points: np.ndarray,
                rvec, tvec, K: np.ndarray, closed: np.ndarray | None = None,
                wide: tuple[int, int] | None = None) -> list[tuple[int, float]]:
    """``[(shape position, closure 0..1), …]`` for the eyes whose lids can be read this frame.

    Parameters
    ----------
    neutral : ndarray, shape (68, 3)
        The landmarks' calibrated rest (the tracker's basis neutral, offsets included).
    deltas : ndarray, shape (N, 68, 3)
        The shapes' deltas at the landmarks.
    columns : (int, int)
        :func:`blink_columns` of the rig.
    points : ndarray, shape (68, 2)
        The frame's landmarks (pixels, undistorted).
    rvec, tvec, K
        The frame's pose and the camera matrix.
    closed : ndarray, shape (2,), optional
        Each eye's aspect ratio at the take's fullest blinks (:func:`closed_levels`; NaN: none
        seen). Where the detector's shut eye stays more open than the rig's, that is closure 1.
    wide : (int, int), optional
        :func:`wide_columns` of the rig: the same opening then also reads eyeWide, ``(o − r)/(w − r)``
        clipped to 0..1 with ``w`` the rest's ratio with that eye's eyeWide at 1 — so a closing lid
        holds eyeWide at 0. Without it a blink read against the take's closed level came with
        eyeWide 0.27 / 0.32 on the real videos' shut eyes (the fit's answer to lid points that show
        less closure than the term asks for); with it 0.01 (``benchmarks/real_curves.py``).
    """
    # per eye, its six lid points at rest, shut and (with ``wide``) wide, projected in one call
    eyes = []
    for e, col in enumerate(columns):
        idx = list(EYE_POINTS[e])
        eyes += [neutral[idx], neutral[idx] + deltas[col, idx]]
        if wide is not None:
            eyes.append(neutral[idx] + deltas[wide[e], idx])
    lids = project(np.concatenate(eyes), rvec, tvec, K).reshape(len(eyes), 6, 2)
    per_eye = len(eyes) // 2
    out = []
    for e, col in enumerate(columns):
        rest, shut = lids[e * per_eye], lids[e * per_eye + 1]
        r, c, o = eye_aspect_ratio(rest), eye_aspect_ratio(shut), eye_aspect_ratio(points[list(EYE_POINTS[e])])
        if closed is not None and c < closed[e] < r:       # NaN compares False: the rig's closure
            c = float(closed[e])
        if r - c > 1e-6 and np.isfinite(o):
            out.append((int(col), float(np.clip((r - o) / (r - c), 0.0, 1.0))))
            if wide is not None:
                w = eye_aspect_ratio(lids[e * per_eye + 2])
                if w - r > 1e-6:
                    out.append((int(wide[e]), float(np.clip((o - r) / (w - r), 0.0, 1.0))))
    return out


class MeasuredTerm:
    """``E(α) = κ·Σ s_i (α_i − target_i)²`` over a few shapes: a measurement of them, as a prior
    term (``value_grad_hess``), optionally added to another prior (``base``). Targets are
    ``(shape, target)`` or ``(shape, target, s_i)`` (``s_i`` 1 when not given)."""

    def __init__(self, targets: list[tuple], weight: float, base=None) -> None:
        self.targets = [(int(t[0]), float(t[1]), float(t[2]) if len(t) > 2 else 1.0) for t in targets]
        self.weight, self.base = float(weight), base

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        n = len(alpha)
        if self.base is not None:
            E, g, H = self.base.value_grad_hess(alpha)
            g, H = np.array(g, np.float64), np.array(H, np.float64)
        else:
            E, g, H = 0.0, np.zeros(n), np.zeros((n, n))
        for i, t, scale in self.targets:
            d, k = float(alpha[i]) - t, self.weight * scale
            E += k * d * d
            g[i] += 2.0 * k * d
            H[i, i] += 2.0 * k
        return float(E), g, H


def closed_levels(landmarks: np.ndarray | None, lost: np.ndarray, times: np.ndarray | None = None,
                  rest: np.ndarray | None = None, open_level: np.ndarray | None = None) -> np.ndarray | None:
    """(2,) each eye's aspect ratio at the take's own fullest blinks: the median over its blinks
    (runs of shut frames, :func:`solver.tracking.gaze.blinks`: with ``times``, only runs short
    enough to be blinks, and eyes held surely shut) of each blink's smallest ratio; NaN for an eye
    that never shuts; None without landmarks.

    Why: detectors close a shut eye only part of the way. On ``benchmarks/bench_real.py``'s clips
    their lid points follow 34–89 % of the true lid travel (a one-off check against the warp's true
    points), so a full blink read against the rig's shut lid peaked at 0.77 (MediaPipe) / 0.51
    (dlib) of the truth, and ``single_face.mp4``'s shut eyes at 0.65–0.70. The take's blinks show
    how far this detector closes this performer's eye; :func:`lid_targets` counts that as shut.
    A take without a blink keeps the rig's closure, so a squint is never stretched into a blink,
    and a held look down (as narrow as a detector's blink) is not taken for one.

    ``rest``: a (T,) mask of the performer's rest frames, whose eyes are the open level a blink
    drops from (:func:`solver.tracking.gaze.open_levels`; None: the take's median); ``open_level``
    (2,) that level measured on another take (a rest take), in place of ``rest``.
    """
    from .gaze import blinks, brief_run, eye_openness, open_levels, runs

    ear = eye_openness(landmarks, lost)
    if ear is None:
        return None
    shut = blinks(ear, times, open_level=open_levels(ear, rest) if open_level is None else open_level)
    brief = brief_run(times) if times is not None else (lambda a, b: True)
    out = np.full(2, np.nan)
    for e in range(2):
        found = runs(shut[:, e])
        if found:
            out[e] = float(np.median([_shut_level(ear[a:b, e], held=not brief(a, b)) for a, b in found]))
    return out


def _shut_level(ear: np.ndarray, held: bool) -> float:
    """One run of shut frames' level: a brief blink's fullest frame, eyes held shut where they are
    held (their median). Why: the fullest frame of eyes held shut for seconds is their noisiest,
    not their level — ``single_face.mp4``'s blink held shut for 4 s with 0.5 px of noise read
    eyeBlink 0.79 / 0.88 against its held run's smallest ratio (MediaPipe; dlib 0.76 / 0.84),
    0.91 / 0.96 (0.90 / 0.93) against its median (a one-off probe of
    ``tests/solver/fitting/test_neutral.py``'s held take)."""
    return float(np.nanmedian(ear) if held else np.nanmin(ear))


def lid_coefficients(rig, columns: list[int], landmark_offsets: np.ndarray | None = None,
                     head_rotation: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(changes (2, len(columns)), rest (2,))``: each eye's aspect ratio at rest and how each of
    ``columns``' shapes at 1 changes it, read from the rig's six lid points (rest: its landmark
    vertices plus ``landmark_offsets``) seen from in front of the face: along the rig's +z, turned
    by ``head_rotation`` (the calibrated rest's, :func:`solver.fitting.neutral.rest_head_rotation`),
    the frame the gaze's eyeball model uses (:class:`solver.tracking.gaze.EyeModel`)."""
    idx = np.asarray(rig.landmark_vertices)
    rest = rig.neutral[idx].astype(np.float64)
    if landmark_offsets is not None:
        rest = rest + np.asarray(landmark_offsets, np.float64).reshape(68, 3)
    M = np.eye(3) if head_rotation is None else np.asarray(head_rotation, np.float64)
    B = M.T[:, :2]                                 # the face's x and y axes in the rig's frame
    out, ratios = np.zeros((2, len(columns))), np.zeros(2)
    for e, pts in enumerate(EYE_POINTS):
        r = ratios[e] = eye_aspect_ratio(rest[pts] @ B)
        for k, c in enumerate(columns):
            out[e, k] = eye_aspect_ratio((rest[pts] + rig.deltas[c][idx[pts]]) @ B) - r
    return out, ratios


def sustained(values: np.ndarray, frames: int) -> np.ndarray:
    """(T, C) ``values`` without their peaks shorter than ``frames``: a grey opening over time
    (SciPy's ``grey_opening``: the running minimum, then the running maximum, per column). Give it
    no NaN (lost frames held, :meth:`solver.result.TakeResult.held_weights`): SciPy does not
    document what its filters do with NaN."""
    from scipy.ndimage import grey_opening

    v = np.asarray(values, np.float64)
    if frames <= 1 or len(v) == 0:
        return v.copy()
    return grey_opening(v, size=(int(frames), 1), mode="nearest")


def lids_beyond_the_look(weights: np.ndarray, held: np.ndarray, rig,
                         landmark_offsets: np.ndarray | None = None, brief: int = 1,
                         head_rotation: np.ndarray | None = None) -> None:
    """Make each eye's eyeBlink (eyeWide) the closure (widening) of its lids *beyond* what its
    eyeLook weights already make in the rig, in place: ``(b − l) / (1 − l)`` with ``b`` the fit's
    eyeBlink and ``l`` the look's own closure in eyeBlink units — a look that narrows the lids as
    far as they are seen to narrow leaves no blink, and eyes shut (``b`` = 1) stay shut.

    Why: the fit reads each eye's opening from its lids (:func:`lid_targets`) and puts all of its
    narrowing into eyeBlink; the gaze then writes the eyeLook shapes, which in a rig move the lids
    too (ICT's eyeLookDown lowers the upper lid 0.63 cm, its eyeBlink 0.77), so a look down was
    lowered twice: with the rig's own lids at eyeLookDown 0.8 and 0.5 and irises placed at that gaze,
    eyeBlink 0.75 / 0.49 on top of eyeLookDown 0.98 / 0.68, the rig's eye 0.24 / 0.17 cm open where
    the truth's is 0.50 / 0.63; with this, eyeBlink 0.00 and 0.41 / 0.54 cm (a one-off probe). In
    Live Link Face's ARKit takes a look down comes with little eyeBlink (median 0.14–0.31 at
    eyeLookDown 0.3–0.5, alex_rom_3/4), and a blink is a blink at any gaze.

    ``l`` is linear in the shapes' aspect-ratio changes (:func:`lid_coefficients`), from the rig's
    eyeLook weights in ``held`` (``weights`` with lost frames held,
    :meth:`solver.result.TakeResult.held_weights`) that last longer than ``brief`` frames
    (:func:`sustained`): during a blink the detected iris sinks under the closing lid and reads as
    a brief look down. ``head_rotation``: the calibrated rest's turn, which says where in front of
    the face is (:func:`lid_coefficients`).
    """
    from .gaze import eyelook_columns

    blink, wide = blink_columns(rig.names), wide_columns(rig.names)
    look_columns = sorted(eyelook_columns(rig.names))
    if blink is None or not look_columns:
        return
    own = [blink[0], blink[1]] + ([wide[0], wide[1]] if wide is not None else [])
    k, _ = lid_coefficients(rig, own + list(look_columns), landmark_offsets, head_rotation)
    look = sustained(np.asarray(held)[:, look_columns], brief)              # (T, C)
    for e in range(2):
        kb, kw = k[e, e], (k[e, 2 + e] if wide is not None else 0.0)
        change = look @ k[e, len(own):]                                     # the look's ratio change
        if kb < 0:
            shut = np.clip(change / kb, 0.0, 0.95)                          # its closure, blink units
            b = weights[:, blink[e]]
            weights[:, blink[e]] = np.clip((b - shut) / (1.0 - shut), 0.0, 1.0)
        if wide is not None and kw > 0:
            opened = np.clip(change / kw, 0.0, 0.95)                        # its widening, wide units
            w = weights[:, wide[e]]
            weights[:, wide[e]] = np.clip((w - opened) / (1.0 - opened), 0.0, 1.0)
