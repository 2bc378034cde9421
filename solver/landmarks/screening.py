"""Per-frame screening of landmarks before the tracker sees them: one absurd frame is treated as
lost, never allowed to drag the filters, the pose and the weights away for the rest of the take.

A frame is rejected (with the reason) when its 68 points cannot be a face:

* **non-finite** — an inf (a NaN row is simply a lost frame);
* **outside the image** — beyond :data:`MAX_ABS_PX`, or, when the image size is known, a point
  farther from the image centre than half its diagonal plus its longer side, or a face that
  misses the image entirely (faces cut by the border are fine);
* **collapsed** — an RMS radius under :data:`MIN_RADIUS_PX`, or flattened onto a line (second
  principal spread below :data:`MIN_FLATNESS` of the first);
* **a jump** — compared with the previous frame when that one was accepted and is the frame just
  before: a scale change beyond :data:`MAX_SCALE_STEP`, a move of the centre by more than
  :data:`MAX_SHIFT_RADII` face radii, an in-plane turn beyond :data:`MAX_TURN_RAD`, or a shape
  change (what a similarity cannot explain) beyond :data:`MAX_SHAPE_STEP` face radii (RMS).

The jump tests only look one frame back, so after a rejected or lost frame the next frame is
judged on its own and tracking resumes at once (a detector that really switched to another face
costs one frame). The thresholds are far outside what a face does in 1/30 s: the closed-loop
benchmark (σ = 1–4 px, 2 % outliers of 10 px) and the pinned tests (one 12 px outlier) reject
nothing. The arithmetic is a few complex-number sums per frame (2-D points as ``x + iy``: the
optimal similarity between two centred shapes is one complex ratio), no LAPACK call, so the
per-frame path stays fast.

>>> import numpy as np
>>> face = np.c_[np.cos(np.arange(68)), 0.8 * np.sin(np.arange(68))] * 40 + [320, 240]
>>> screen = LandmarkScreen((640, 480))
>>> screen.check(0, face), screen.check(1, face * 1e9), screen.check(2, face + 1)
(None, 'coordinates beyond ±1e+06 px', None)
"""

from __future__ import annotations

import math

import numpy as np

MAX_ABS_PX = 1e6
MIN_RADIUS_PX = 1.0
MIN_FLATNESS = 0.02
MAX_SCALE_STEP = 1.6
MAX_SHIFT_RADII = 1.5
MAX_TURN_RAD = math.radians(45.0)
MAX_SHAPE_STEP = 0.5


class LandmarkScreen:
    """Judges one frame at a time (see module docstring); ``image_size`` (width, height) or None."""

    def __init__(self, image_size: tuple[int, int] | None = None) -> None:
        self.image_size = None if image_size is None else (float(image_size[0]), float(image_size[1]))
        self._prev_frame: int | None = None
        self._prev_shape: np.ndarray | None = None  # centred complex points of the last accepted frame
        self._prev_centre = 0j
        self._prev_radius = 0.0

    def check(self, frame: int, points: np.ndarray) -> str | None:
        """None when ``points`` (68, 2) may be a face, else the reason it is rejected."""
        z = np.ascontiguousarray(points, dtype=np.float64).view(np.complex128).ravel()  # x + iy, no copy
        n = len(z)
        c = complex(z.sum()) / n
        reason, d, radius = self._absurd(z, c)
        if reason is None:
            power = radius * radius
            anis = abs(complex(np.dot(d, d))) / n  # |mean d²| = λ1 − λ2 of the 2-D covariance
            if radius < MIN_RADIUS_PX:
                reason = f"collapsed (face radius {radius:.2g} px)"
            elif (power - anis) < MIN_FLATNESS * (power + anis):
                reason = "collapsed onto a line"
            elif self._prev_shape is not None and frame == self._prev_frame + 1:
                reason = self._jump(c, d, radius)
            if reason is None:
                self._prev_frame, self._prev_shape, self._prev_centre, self._prev_radius = frame, d, c, radius
                return None
        self._prev_frame = self._prev_shape = None
        return reason

    def _absurd(self, z: np.ndarray, c: complex):
        """(reason or None, centred points, RMS radius); the centre is finite only if every point is."""
        if not (math.isfinite(c.real) and math.isfinite(c.imag)):
            return "non-finite coordinates", None, 0.0
        d = z - c
        far = float(np.abs(d).max())  # the farthest point from the centre
        if abs(c) + far > MAX_ABS_PX:
            return f"coordinates beyond ±{MAX_ABS_PX:g} px", None, 0.0
        if self.image_size is not None:
            w, h = self.image_size
            off = c - complex(w / 2, h / 2)
            if abs(off) + far > math.hypot(w, h) / 2 + max(w, h):
                return f"points far outside the {w:.0f}x{h:.0f} image", None, 0.0
            if abs(off.real) > w / 2 + far or abs(off.imag) > h / 2 + far:
                return f"face entirely outside the {w:.0f}x{h:.0f} image", None, 0.0
        return None, d, math.sqrt(float(np.vdot(d, d).real) / len(d))

    def _jump(self, c: complex, d: np.ndarray, radius: float) -> str | None:
        q, r0 = self._prev_shape, self._prev_radius
        ratio = radius / r0
        if not 1.0 / MAX_SCALE_STEP <= ratio <= MAX_SCALE_STEP:
            return f"size jumped ×{ratio:.2g} from the frame before"
        shift = abs(c - self._prev_centre) / max(radius, r0)
        if shift > MAX_SHIFT_RADII:
            return f"jumped {shift:.1f} face radii from the frame before"
        qd = complex(np.vdot(q, d))
        a = qd / (len(q) * r0 * r0)  # best similarity q → d: d ≈ a·q
        turn = abs(math.atan2(a.imag, a.real))
        if turn > MAX_TURN_RAD:
            return f"turned {math.degrees(turn):.0f}° from the frame before"
        # ‖d − a·q‖² = ‖d‖² − |qᴴd|² / ‖q‖² (least-squares residual), without forming it
        resid2 = max(radius * radius - abs(qd) ** 2 / (len(q) * r0 * r0) / len(q), 0.0)
        step = math.sqrt(resid2) / radius
        if step > MAX_SHAPE_STEP:
            return f"shape changed by {step:.2f} face radii from the frame before"
        return None


def screened(track, label: str):
    """``track`` (:class:`~solver.landmarks.io.LandmarkTrack`) with the frames :class:`LandmarkScreen`
    rejects made lost (NaN), and a one-line note of how many (None when none), for the commands that
    read a landmark file without solving it frame by frame (``fit-actor``, ``train-aam``): they must
    not learn a face from points that ``solve`` would refuse as no face."""
    import copy

    screen = LandmarkScreen(track.image_size)
    points = track.points.copy()
    why = {}
    for k, (frame, pts) in enumerate(zip(track.frames, points)):
        if np.isfinite(pts).all():
            reason = screen.check(int(frame), pts)
            if reason is not None:
                points[k] = np.nan
                why.setdefault(reason, []).append(int(frame))
    if not why:
        return track, None
    out = copy.copy(track)
    out.points = points
    n = sum(len(v) for v in why.values())
    reason, frames = max(why.items(), key=lambda kv: len(kv[1]))
    return out, (f"{label}: {n} frames are no face and were left out (e.g. frame {frames[0]}: {reason})")
