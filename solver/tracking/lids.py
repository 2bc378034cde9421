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


def closed_levels(landmarks: np.ndarray | None, lost: np.ndarray, times: np.ndarray | None = None
                  ) -> np.ndarray | None:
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
    """
    from .gaze import blinks, eye_openness

    ear = eye_openness(landmarks, lost)
    if ear is None:
        return None
    shut = blinks(ear, times)
    out = np.full(2, np.nan)
    for e in range(2):
        edges = np.diff(np.r_[0, shut[:, e].astype(np.int8), 0])
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        if len(starts):
            out[e] = float(np.median([np.nanmin(ear[a:b, e]) for a, b in zip(starts, ends)]))
    return out

