"""Gaze: each eye's yaw and pitch in the head's frame, from the iris centres, the eye corners and
the head pose the face tracker solved; Kalman-smoothed, both eyes coupled; and the eight eyeLook
weights and Live Link eye angles made from them.

**Angles** (radians, facecap's convention, like :func:`solver.geometry.rotations.rvec_to_ypr` for
the head): the gaze direction in the rig's frame (ICT/ARKit: +x the performer's left, +y up, +z out
of the face) is ``Ry(yaw)·Rx(pitch)·(0, 0, 1)``, so ``yaw > 0`` looks toward the performer's left
and ``pitch > 0`` looks down. Eye rows: 0 the performer's right eye, 1 the left eye
(:mod:`solver.landmarks.eyes`). Live Link Face's ``LeftEyeYaw, LeftEyePitch, LeftEyeRoll`` are
``(−yaw, pitch, 0)`` (the head's map, :func:`solver.retarget.livelink.head_ypr_to_livelink`; the
shared iPhone takes confirm it: ``LeftEyeYaw`` rises with ``EyeLookInLeft``, pitch with ``EyeLookDown``).

**Eyeball model** (:class:`EyeModel`): per eye a sphere whose centre lies behind the midpoint of the
rig's two eye-corner landmark vertices (iBUG 36/39, 42/45) and along which the iris centre moves.
From standard adult anatomy: palpebral fissure (corner to corner) ≈ 30 mm, iris-centre rotation
radius ≈ 10 mm (a 12 mm eyeball whose iris plane sits ~2 mm inside the corneal apex), rotation
centre ≈ 5 mm behind the corner line; both are scaled by the rig's own corner distance, so the model
works in any rig unit. **Per frame** (:func:`raw_gaze`, vectorised over a take; :func:`solve_gaze`
for one frame): the eyeball centre is placed by the head pose (optionally also moved within its
depth plane so that the rig's corner midpoint lands on the *detected* one; the session does not,
as two noisy corners add more error than the 68-point pose has), the iris pixel's camera ray is
intersected with the sphere (nearer hit; the silhouette point when the ray misses), and the
direction from the centre, rotated into the head's frame, is the gaze.

**Smoothing and coupling** (:class:`GazeFilter`): the eyes move together, so the filter tracks the
*conjugate* gaze (mean yaw, shared pitch; vertical vergence is ~0) and the *vergence*
``yaw_right − yaw_left`` (clipped to :data:`VERGENCE_LIMITS_DEG`: converging for near targets,
barely diverging; a take's between a far target's and the lens's, :func:`take_vergence_limits`),
each with a constant-velocity Kalman filter (:class:`ConstantVelocityKalman`,
the project's :class:`~solver.tracking.kalman.PolyKalman` in plain floats). One
eye alone updates the conjugate gaze with the last vergence and leaves the vergence alone, so one
lost or wrong iris cannot make the two eyes fly apart. Each eye counts by its trust — the detector's
confidence times :func:`eye_visibility` (on a turned head the far eye, foreshortened and cut by the
nose, counts little) — both in the two eyes' average and as the measurement's variance
(``measurement_noise² / trust``, trust 1 for two fully trusted eyes, ½ for one), so a lone doubtful
eye nudges the estimate instead of setting it. Two eyes that disagree beyond
:data:`DISAGREEMENT_DEG` cannot both be right: the one clearly nearer the estimate is kept. A raw
gaze beyond :data:`MAX_EYE_ROTATION_DEG` from the head's axis is dropped.

**Calibration** (:func:`calibrate_model`, then :func:`calibration_offset`): looking into the lens
is the reference. Per performer the eyeballs are moved, then a constant per eye and angle is chosen so that the frames where the performer looks into
the lens get the lens's own direction from each eye (for a face squarely in front of the camera ≈ 0):
by default the median of the take's open-eyed frames (:func:`open_eyed_frames`; most takes look at
the lens most of the time), or frames the user marks.

**eyeLook weights** (:func:`eyelook_weights`): linear in the angle, clipped to 0..1, with weight 1
at :data:`EYELOOK_FULL_DEG` — the scale measured on the shared iPhone (ARKit) takes
``alex_rom_3/4.csv``: a least-squares line of ``EyeLookOut − EyeLookIn`` against ``LeftEyeYaw``
reaches 1 at 34.0–34.8° (r = 0.999), ``EyeLookDown − EyeLookUp`` against pitch at 31.4–32.1°
(r = 0.995).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import FacecapError
from ..names import shape_key

#: Eye-corner landmarks (iBUG) of each eye: performer's right (36 outer, 39 inner), left (42 inner, 45 outer).
CORNERS = ((36, 39), (42, 45))
#: Eyeball model as fractions of the corner-to-corner distance (30 mm): iris rotation radius
#: (10 mm) and depth of the rotation centre behind the corner midpoint (5 mm).
IRIS_RADIUS = 10.0 / 30.0
CENTRE_DEPTH = 5.0 / 30.0
#: Vergence ``yaw_right − yaw_left`` allowed, degrees: up to 15° converging (a target ~12 cm from
#: the eyes), 3° diverging (the physiological limit is ~2–4°).
VERGENCE_LIMITS_DEG = (-3.0, 15.0)
#: A take's vergence lies between a far target's (0) and the lens's, each this much wider (degrees):
#: a performer in front of a camera looks at the lens or past it, rarely at anything nearer
#: (:func:`take_vergence_limits`). Why: the detectors' irises move apart and together as the lids
#: narrow, and the vergence followed them: ``single_face.mp4``'s eyes converged 7–10° more at rest
#: than in its smile (−3.4° to +12.8° about the take's median; now −1.7° to +5.2°), and
#: ``benchmarks/bench_real.py``'s james clip crossed its eyes in the smile (eyeLookIn up to
#: 0.33 and 0.46 on the two eyes). Measured with it and the held vergence of
#: :meth:`GazeFilter._vergence`: ``bench_online.py``'s gaze scene 2.86° → 2.80° mean error;
#: ``bench_real.py``'s eyeLook weights (their truth is each face's fixed irises) stray from the
#: take's median by 0.059 → 0.056 on average with MediaPipe, 0.099 → 0.098 with dlib (a one-off
#: read of the solves); its table, "all faces": MediaPipe neutral 0.039 → 0.038 and false mean
#: 0.062 → 0.061, dlib false mean 0.070 → 0.069, the rest while the head turns max 0.76 → 0.84
#: (mean 0.053 as before), every other score the same. Holding the take's median vergence instead
#: read 2.65° and 0.056 / 0.097, but a look past the lens (parallel eyes) then kept the lens's
#: convergence, 4° off on each eye in ``tests/solver/tracking/test_gaze.py``'s drawn take.
#: Margins of 0° and 2° read 2.80–2.81°.
LENS_VERGENCE_MARGIN_DEG = 1.0
#: Angles at which an eyeLook weight reaches 1 (horizontal In/Out, vertical Up/Down), degrees.
EYELOOK_FULL_DEG = (34.4, 31.8)
#: Two eyes whose angles differ by more than this beyond the vergence limits (degrees, yaw or
#: pitch) cannot both be right: the filter then takes the one that agrees with its own prediction,
#: if it is clearly the nearer (:class:`GazeFilter`).
DISAGREEMENT_DEG = 20.0
#: Farthest a raw gaze may point from the head's forward axis, degrees. No eye turns this far (the
#: human oculomotor range is ~50–55°, Guitton & Volle 1987), so a raw gaze beyond it is a wrong
#: iris: dlib's pupil found on a corner or a lash line, whose ray misses the eyeball and whose
#: silhouette point then faces ~90° from the lens — on a turned head, into the head (a one-off
#: probe of the near eye in ``benchmarks/bench_gaze_clips.py``'s breakingbad clip with dlib: yaw
#: −95° … +164° on several frames of each segment). It is dropped and the filter holds. Not the
#: physiological 55°: the eyeball model reads large angles larger than they are, and that clip's 20°
#: look on a head turned 41° (61°) is then cut too (the bench run with this set to 60°: dlib's signs
#: right in 10 of the 12 segments, not 12).
MAX_EYE_ROTATION_DEG = 90.0
#: Eye centres with a confidence below this are ignored.
MIN_CONFIDENCE = 0.2
#: :func:`blink_frames`: an eye below this fraction of its take's median aspect ratio is shut
#: (``single_face.mp4``'s blink: 0.30 → 0.09–0.15; looking down narrows the lids to ~0.6 of open)
BLINK_EAR_RATIO = 0.55
#: :func:`blink_frames`: frames this close (seconds) to a shut eye are held too (2 frames at 30 fps)
BLINK_MARGIN_SECONDS = 0.07
#: :func:`blinks`: the longest run of narrowed lids (seconds) that counts as a blink. Spontaneous
#: blinks last 0.1–0.4 s (bench_real's true blinks: 1–13 frames at 30 fps); a longer narrowing is
#: a look down (the upper lid follows the eye: the james scan moved by ICT's eyeLookDown at 0.8
#: leaves 0.45–0.47 of its resting aspect ratio), a smile's squint (MediaPipe's james tracks: runs
#: of 18–37 frames) or eyes held shut, which :data:`SURELY_SHUT_RATIO` still catches.
BLINK_MAX_SECONDS = 0.5
#: :func:`blinks`: lids narrowed below this fraction of the take's median are shut however long
#: they stay so (a look down leaves more: ICT's own lids at full eyeLookDown 0.47, the james scan
#: moved by it at 0.8 0.45, a real look down ~0.6).
SURELY_SHUT_RATIO = 0.3
#: :func:`blinks`: a run of narrowed lids longer than a blink whose median is below this fraction
#: of the open level is eyes held shut, every frame of it (one-off reads of ``single_face.mp4``'s
#: blink held shut for 4 s with 0.5 px of noise: its median 0.29 / 0.40 of open with dlib, 0.25 /
#: 0.36 at its fullest frame with MediaPipe; a look down leaves 0.45 or more, above).
HELD_SHUT_RATIO = 0.4
#: :func:`narrowed_runs`: lids that do not come back above this fraction of open between two runs
#: of shut frames never reopened (a blink reopens to the open level, ±10 %).
REOPEN_RATIO = 0.7
EYELOOK_SHAPES = ("eyeLookUpRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight",
                  "eyeLookUpLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft")


@dataclass
class EyeModel:
    """Both eyeballs in the rig's frame: ``centres`` (2, 3), ``radius`` (2,) of the iris's path,
    ``corners`` (2, 2, 3) each eye's two corner landmarks (anchored to the detected ones each frame)."""

    centres: np.ndarray
    radius: np.ndarray
    corners: np.ndarray

    @classmethod
    def from_rig(cls, rig, forward=(0.0, 0.0, 1.0), landmark_offsets=None) -> "EyeModel":
        """The model from the rig's neutral eye-corner landmark vertices (moved by
        ``landmark_offsets`` (68, 3) when the solve was neutral-calibrated: the performer's eye
        corners); ``forward`` is the face's outward axis in rig space (+z for ICT-FaceKit and ARKit)."""
        L = np.asarray(rig.neutral, np.float64)[np.asarray(rig.landmark_vertices)]
        if landmark_offsets is not None:
            L = L + np.asarray(landmark_offsets, np.float64).reshape(68, 3)
        return cls.from_corners(L, forward)

    @classmethod
    def from_corners(cls, landmarks3d: np.ndarray, forward=(0.0, 0.0, 1.0)) -> "EyeModel":
        """The model from 68 3D landmarks (rig units)."""
        f = np.asarray(forward, np.float64) / np.linalg.norm(forward)
        corners, centres, radius = [], [], []
        for a, b in CORNERS:
            mid = 0.5 * (landmarks3d[a] + landmarks3d[b])
            width = float(np.linalg.norm(landmarks3d[a] - landmarks3d[b]))
            corners.append(landmarks3d[[a, b]])
            centres.append(mid - CENTRE_DEPTH * width * f)
            radius.append(IRIS_RADIUS * width)
        return cls(np.array(centres), np.array(radius), np.array(corners, np.float64))


def ypr_direction(yaw: float, pitch: float) -> np.ndarray:
    """Unit gaze direction ``Ry(yaw)·Rx(pitch)·(0, 0, 1)`` in the rig's frame."""
    cp = math.cos(pitch)
    return np.array([cp * math.sin(yaw), -math.sin(pitch), cp * math.cos(yaw)])


def direction_ypr(g: np.ndarray) -> tuple[float, float]:
    """(yaw, pitch) of a direction in the rig's frame (inverse of :func:`ypr_direction`)."""
    g = np.asarray(g, np.float64) / np.linalg.norm(g)
    return math.atan2(g[0], g[2]), math.asin(float(np.clip(-g[1], -1.0, 1.0)))


def _rotations(rvecs: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices of (T, 3) rotation vectors (Rodrigues' formula, vectorised)."""
    r = np.asarray(rvecs, np.float64).reshape(-1, 3)
    theta = np.linalg.norm(r, axis=1)
    k = r / np.where(theta > 1e-12, theta, 1.0)[:, None]
    Kx = np.zeros((len(r), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx -= Kx.transpose(0, 2, 1)
    s, c = np.sin(theta)[:, None, None], (1 - np.cos(theta))[:, None, None]
    return np.eye(3) + s * Kx + c * (Kx @ Kx)


def _ypr(g: np.ndarray) -> np.ndarray:
    """(…, 2) yaw, pitch of (…, 3) unit directions (:func:`direction_ypr`, vectorised)."""
    return np.stack([np.arctan2(g[..., 0], g[..., 2]), np.arcsin(np.clip(-g[..., 1], -1.0, 1.0))], axis=-1)


def raw_gaze(model: EyeModel, eyes: np.ndarray, landmarks: np.ndarray | None, rvecs: np.ndarray,
             tvecs: np.ndarray, K: np.ndarray, lost: np.ndarray | None = None,
             head_rotation: np.ndarray | None = None) -> np.ndarray:
    """Per-eye raw gaze of every frame: (T, 2, 4) ``[yaw, pitch, lens_yaw, lens_pitch]`` radians in
    the head's frame, NaN where an eye has no centre (or a confidence below :data:`MIN_CONFIDENCE`)
    or the head is ``lost`` / its pose NaN; ``lens_*`` is the direction from that eyeball to the
    camera, the reference of :func:`calibration_offset`. Vectorised over frames (module docstring
    for the geometry).

    Parameters
    ----------
    model : the eyeballs (:class:`EyeModel`).
    eyes : (T, 2, 3) iris centres ``x, y, confidence`` in pixels (:mod:`solver.landmarks.eyes`).
    landmarks : (T, 68, 2) detected landmarks whose eye corners anchor the eyeballs, or None (pose only).
    rvecs, tvecs : (T, 3) head poses (OpenCV camera-from-rig, as the tracker solves them).
    K : (3, 3) camera matrix.
    head_rotation : (3, 3) from the rig's frame into the performer's head frame, the frame the angles
        are measured in (:func:`solver.fitting.neutral.rest_head_rotation`; None: the rig's own).
    """
    eyes = np.asarray(eyes, np.float64).reshape(-1, 2, 3)
    M = np.eye(3) if head_rotation is None else np.asarray(head_rotation, np.float64).reshape(3, 3)
    T = len(eyes)
    R = _rotations(np.nan_to_num(rvecs))
    t = np.asarray(tvecs, np.float64).reshape(T, 3)
    bad = ~np.isfinite(np.asarray(rvecs, np.float64).reshape(T, 3)).all(axis=1) | ~np.isfinite(t).all(axis=1)
    if lost is not None:
        bad |= np.asarray(lost, bool)
    t = np.nan_to_num(t)
    Kinv = np.linalg.inv(K)
    out = np.full((T, 2, 4), np.nan)
    for e in range(2):
        centre = R @ model.centres[e] + t                                   # (T, 3) camera frame
        if landmarks is not None:
            ends = np.einsum("tij,cj->tci", R, model.corners[e]) + t[:, None, :]   # (T, 2, 3)
            uv = ends @ K.T
            with np.errstate(divide="ignore", invalid="ignore"):
                # the midpoint of the projected corners, like the detected one (not the projected
                # 3D midpoint: perspective puts those ~1 % of the eye's width apart on a turned head)
                proj = 0.5 * (uv[:, 0, :2] / uv[:, 0, 2:] + uv[:, 1, :2] / uv[:, 1, 2:])
                seen = 0.5 * (landmarks[:, CORNERS[e][0]] + landmarks[:, CORNERS[e][1]])
                shift = (seen - proj) * centre[:, 2:3] / np.array([K[0, 0], K[1, 1]])
            ok = np.isfinite(shift).all(axis=1) & (ends[:, :, 2] > 0).all(axis=1)
            centre[ok, :2] += shift[ok]                 # move the centre in its depth plane
        d = np.c_[eyes[:, e, :2], np.ones(T)] @ Kinv.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        b = np.einsum("ti,ti->t", d, centre)
        disc = b * b - np.einsum("ti,ti->t", centre, centre) + model.radius[e] ** 2
        # nearer hit of the ray with the sphere, or its closest approach when it misses
        s = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0.0)), b)
        g = d * s[:, None] - centre
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        lens = -centre / np.linalg.norm(centre, axis=1, keepdims=True)
        head = (np.einsum("tji,tj->ti", R, g) @ M.T, np.einsum("tji,tj->ti", R, lens) @ M.T)   # M·Rᵀ·v
        use = (~bad & np.isfinite(eyes[:, e]).all(axis=1) & (eyes[:, e, 2] >= MIN_CONFIDENCE)
               & (centre[:, 2] > 0) & (head[0][:, 2] >= math.cos(math.radians(MAX_EYE_ROTATION_DEG))))
        out[use, e, :2] = _ypr(head[0][use])
        out[use, e, 2:] = _ypr(head[1][use])
    return out


def solve_gaze(model: EyeModel, eyes: np.ndarray, landmarks: np.ndarray | None, rvec, tvec,
               K: np.ndarray) -> np.ndarray:
    """One frame of :func:`raw_gaze`: (2, 4) from eyes (2, 3), landmarks (68, 2) or None and one pose."""
    lm = None if landmarks is None else np.asarray(landmarks, np.float64)[None]
    return raw_gaze(model, np.asarray(eyes)[None], lm, np.asarray(rvec).reshape(1, 3),
                    np.asarray(tvec).reshape(1, 3), K)[0]


class ConstantVelocityKalman:
    """:class:`~solver.tracking.kalman.PolyKalman` with ``order=1`` for a few coordinates, in plain
    Python floats: the same filter (a test checks it), but ~10× cheaper per step for 1–2 numbers,
    where NumPy's per-call overhead is the whole cost (the gaze filter runs once per frame)."""

    def __init__(self, dim: int, process_noise: float, measurement_noise: float, dt: float) -> None:
        self.dim, self.q, self.r2, self.dt = int(dim), float(process_noise), float(measurement_noise) ** 2, float(dt)
        self.reset()

    def reset(self) -> None:
        self.x = [0.0] * self.dim
        self.v = [0.0] * self.dim
        self.p00 = self.p01 = self.p11 = 0.0
        self.initialized = False
        self.last_time: float | None = None

    def _dt(self, time: float | None) -> float:
        dt = self.dt
        if time is not None and self.last_time is not None and time - self.last_time > 0:
            dt = time - self.last_time
        self.last_time = time if time is not None else (None if self.last_time is None else self.last_time + dt)
        return dt

    def predict(self, time: float | None = None) -> list[float]:
        dt = self._dt(time)
        if self.initialized:
            self.x = [x + dt * v for x, v in zip(self.x, self.v)]
            q = self.q
            p00 = self.p00 + 2 * dt * self.p01 + dt * dt * self.p11 + q * dt ** 3 / 3
            p01 = self.p01 + dt * self.p11 + q * dt * dt / 2
            self.p00, self.p01, self.p11 = p00, p01, self.p11 + q * dt
        return list(self.x)

    def hold(self, time: float | None = None) -> list[float]:
        """Predict with the velocity set to 0: a coast through frames with no measurement that keeps
        the last position (gaze holds still between saccades) instead of extrapolating a velocity
        estimated from noise; the uncertainty still grows, so the next measurement is taken at once."""
        self.v = [0.0] * self.dim
        self.p01 = 0.0
        return self.predict(time)

    def update(self, z, time: float | None = None, trust: float = 1.0) -> list[float]:
        """Filter in the measurement ``z``, whose variance is ``measurement_noise² / trust``."""
        if not self.initialized:
            self._dt(time)
            self.x, self.v = [float(c) for c in z], [0.0] * self.dim
            # the derivative spread PolyKalman assumes at a start: 10 · σ / dt
            self.p00, self.p01, self.p11 = self.r2, 0.0, 100.0 * self.r2 / self.dt ** 2
            self.initialized = True
            return list(self.x)
        self.predict(time)
        s = self.p00 + self.r2 / max(float(trust), 1e-3)
        k0, k1 = self.p00 / s, self.p01 / s
        innov = [float(c) - x for c, x in zip(z, self.x)]
        self.x = [x + k0 * i for x, i in zip(self.x, innov)]
        self.v = [v + k1 * i for v, i in zip(self.v, innov)]
        self.p00, self.p01, self.p11 = (1 - k0) * self.p00, (1 - k0) * self.p01, self.p11 - k1 * self.p01
        return list(self.x)


class GazeFilter:
    """Kalman smoothing of both eyes' raw angles, coupled (module docstring).

    ``step(raw (2, 2) yaw/pitch with NaN rows, confidence (2,), time) -> (2, 2)`` smoothed angles
    (NaN before the first seen eye and after ``max_lost`` frames without one). Constant velocity:
    gaze holds still between saccades; ``process_noise`` (rad²/s³) and ``measurement_noise`` (rad)
    were chosen on ``benchmarks/bench_online.py``'s gaze scene (iris σ = 1 px ≈ 4°): 100 and 0.06
    lower the mean error from 3.3° raw to 2.6°.
    """

    def __init__(self, fps: float = 30.0, process_noise: float = 100.0, measurement_noise: float = 0.06,
                 max_lost: int = 10, vergence_limits_deg=VERGENCE_LIMITS_DEG) -> None:
        dt = 1.0 / fps if fps and fps > 0 else 1 / 30
        self.conj = ConstantVelocityKalman(2, process_noise, measurement_noise, dt)
        # vergence changes slowly (a new target distance), and is the difference of two noisy eyes
        self.verg = ConstantVelocityKalman(1, process_noise / 4, measurement_noise * 2, dt)
        self.limits = tuple(math.radians(v) for v in vergence_limits_deg)
        self.max_lost = int(max_lost)
        self.disagreement = math.radians(DISAGREEMENT_DEG)
        self.lost = 0

    def reset(self) -> None:
        """Forget the gaze (a face lost for longer than ``max_lost``), but not the vergence: how far
        the performer's eyes converge is their distance to what they look at, which losing the
        face does not change (a reset to 0 then read one eye's look as both eyes')."""
        self.conj.reset()
        self.lost = 0

    def _vergence(self, time) -> float:
        """The vergence through a frame without both eyes: held at its last value, within the limits.

        Why held: predicted with its velocity, a vergence that had started to move (a detector's
        iris drifting as the lids narrow in a smile) kept moving while the eyes were unseen:
        ``benchmarks/bench_real.py``'s MediaPipe james clip went from 15° to 25° over 35 frames of
        one or no iris (eyeLookIn 0.26 and 0.47, the eyes crossed), then to 0 when the face's
        reset came."""
        if not self.verg.initialized:
            return 0.0
        return min(max(self.verg.hold(time)[0], self.limits[0]), self.limits[1])

    def step(self, raw: np.ndarray, confidence: np.ndarray, time: float | None = None) -> np.ndarray:
        (ry, rp), (ly, lp) = raw.tolist()
        seen = (not (math.isnan(ry) or math.isnan(rp)), not (math.isnan(ly) or math.isnan(lp)))
        time = None if time is None else float(time)
        if not any(seen):
            self.lost += 1
            if self.lost > self.max_lost or not self.conj.initialized:
                self.reset()
                self.lost = self.max_lost + 1
                return np.full((2, 2), np.nan)
            return self._eyes(self.conj.hold(time), self._vergence(time))
        self.lost = 0
        if all(seen) and self.conj.initialized:
            seen = self._plausible(ry, rp, ly, lp)
        w0, w1 = (min(max(float(c), 1e-3), 1.0) for c in confidence)
        if all(seen):
            conj = ((w0 * ry + w1 * ly) / (w0 + w1), (w0 * rp + w1 * lp) / (w0 + w1))
            v = self.verg.update([min(max(ry - ly, self.limits[0]), self.limits[1])], time)[0]
            v = min(max(v, self.limits[0]), self.limits[1])
            trust = 0.5 * (w0 + w1)
        else:
            v = self._vergence(time)
            # one eye: the conjugate gaze it implies with the last vergence (right = conj + v/2)
            conj = (ry - 0.5 * v, rp) if seen[0] else (ly + 0.5 * v, lp)
            trust = 0.5 * (w0 if seen[0] else w1)
        return self._eyes(self.conj.update(conj, time, trust), v)

    def _plausible(self, ry: float, rp: float, ly: float, lp: float) -> tuple[bool, bool]:
        """Which eyes to use when both are seen: both, unless they disagree by more than
        :data:`DISAGREEMENT_DEG` beyond the vergence limits — then only the eye whose conjugate gaze
        lies nearer the filter's last estimate, when it is at most half as far as the other's (a
        wrong iris, e.g. the pupil found at a corner, against a consistent one); an even split
        keeps both, so a persistent disagreement is still averaged and held to the vergence limits."""
        diff = ry - ly
        gap = max(abs(diff - min(max(diff, self.limits[0]), self.limits[1])), abs(rp - lp))
        if gap <= self.disagreement:
            return True, True
        v = min(max(self.verg.x[0], self.limits[0]), self.limits[1]) if self.verg.initialized else 0.0
        cy, cp = self.conj.x
        far_r = math.hypot(ry - 0.5 * v - cy, rp - cp)
        far_l = math.hypot(ly + 0.5 * v - cy, lp - cp)
        if far_r <= 0.5 * far_l:
            return True, False
        if far_l <= 0.5 * far_r:
            return False, True
        return True, True

    @staticmethod
    def _eyes(c, v: float) -> np.ndarray:
        return np.array([[c[0] + 0.5 * v, c[1]], [c[0] - 0.5 * v, c[1]]])


def vergence_on_lens(raw: np.ndarray) -> float | None:
    """The eyes' vergence on the lens over a take (radians, ``yaw_right − yaw_left``): the median
    of :func:`raw_gaze`'s (T, 2, 4) lens directions, which the head pose alone sets; None when no
    frame has them."""
    on_lens = np.asarray(raw, np.float64)[:, 0, 2] - np.asarray(raw, np.float64)[:, 1, 2]
    return float(np.nanmedian(on_lens)) if np.isfinite(on_lens).any() else None


def take_vergence_limits(lens_vergence: float | None) -> tuple[float, float]:
    """The vergence a take's eyes may have (degrees, ``yaw_right − yaw_left``), from the eyes'
    vergence on the lens (radians, :func:`vergence_on_lens`): from parallel
    (a far target) to the lens, each :data:`LENS_VERGENCE_MARGIN_DEG` wider, within
    :data:`VERGENCE_LIMITS_DEG`; those limits alone without a lens vergence.

    >>> take_vergence_limits(math.radians(5.0))
    (-1.0, 6.0)
    """
    lo, hi = VERGENCE_LIMITS_DEG
    if lens_vergence is None or not math.isfinite(lens_vergence):
        return lo, hi
    near = min(max(math.degrees(lens_vergence), 0.0) + LENS_VERGENCE_MARGIN_DEG, hi)
    return max(lo, -LENS_VERGENCE_MARGIN_DEG), near


def smooth_gaze(angles: np.ndarray, confidence: np.ndarray, times: np.ndarray, fps: float = 30.0,
                lens_vergence: float | None = None) -> np.ndarray:
    """(T, 2, 2) :class:`GazeFilter` output for (T, 2, 2) yaw/pitch (NaN rows: eye unseen), its
    vergence held between a far target and the lens (:func:`take_vergence_limits`; radians
    ``lens_vergence``, None: :data:`VERGENCE_LIMITS_DEG`)."""
    filt = GazeFilter(fps, vergence_limits_deg=take_vergence_limits(lens_vergence))
    conf = np.nan_to_num(confidence, nan=0.0)
    return np.array([filt.step(angles[k], conf[k], float(times[k])) for k in range(len(angles))]
                    ).reshape(-1, 2, 2)


def calibration_offset(raw: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(2, 2) per-eye yaw/pitch offset that makes the chosen frames look into the lens.

    ``raw`` is (T, 2, 4) from :func:`raw_gaze`; ``frames`` a boolean mask or positions of the frames
    where the performer looks into the lens (None: every frame, i.e. the take's median). An eye
    seen in none of them gets the other eye's offset, or 0.
    """
    rows = raw if frames is None else raw[np.asarray(frames)]
    diff = rows[:, :, :2] - rows[:, :, 2:]
    off = np.zeros((2, 2))
    have = [np.isfinite(diff[:, e, 0]).any() for e in range(2)]
    for e in range(2):
        if have[e]:
            off[e] = np.nanmedian(diff[:, e], axis=0)
    if have[0] != have[1]:
        off[1 - have.index(True)] = off[have.index(True)]
    # pitch is shared by both eyes (no vertical vergence): one offset
    if all(have):
        off[:, 1] = off[:, 1].mean()
    return off


def calibrate_model(model: EyeModel, raw: np.ndarray, frames, solve) -> tuple[EyeModel, np.ndarray]:
    """The eyeball model moved to the performer's eyes, and ``solve(model)`` with it.

    A performer's eyes sit some millimetres from the rig's (the iris centre lies above the corner
    line, the corners' fit leaves a residual): seen as an angle that is a large constant (33–35° of
    pitch on ``single_face.mp4``, ``benchmarks/bench_gaze.py``), and angles far from the eyeball's
    front are compressed. So each eyeball centre is first moved, in the head's frame, by
    ``r·(g_seen − g_lens)`` of the lens frames' median directions, which puts the iris seen there
    where the eye looks into the lens; the small angle offset left is :func:`calibration_offset`'s.
    ``solve(model)`` returns :func:`raw_gaze` for a model; ``frames`` as in :func:`calibration_offset`.
    """
    off = calibration_offset(raw, frames)
    rows = raw if frames is None else raw[np.asarray(frames)]
    lens = np.zeros((2, 2))
    for e in range(2):   # an eye never seen keeps its place (no all-NaN median)
        if np.isfinite(rows[:, e, 2]).any():
            lens[e] = np.nanmedian(rows[:, e, 2:], axis=0)
    centres = model.centres.copy()
    for e in range(2):
        if not np.isfinite(rows[:, e, 2]).any():
            continue
        seen = ypr_direction(*(lens[e] + off[e]))
        centres[e] = centres[e] + model.radius[e] * (seen - ypr_direction(*lens[e]))
    moved = EyeModel(centres, model.radius.copy(), model.corners.copy())
    return moved, solve(moved)


def eyelook_weights(angles: np.ndarray, full_deg=EYELOOK_FULL_DEG) -> np.ndarray:
    """The eight eyeLook weights (T, 8) in :data:`EYELOOK_SHAPES` order from (T, 2, 2) yaw/pitch.

    Right eye: looking toward the performer's left (yaw > 0) is *In* (toward the nose); left eye:
    *Out*. Looking down (pitch > 0) is *Down*. Linear, weight 1 at ``full_deg``, clipped to 0..1;
    NaN angles give NaN weights.
    """
    a = np.asarray(angles, np.float64).reshape(-1, 2, 2)
    h = a[:, :, 0] / math.radians(full_deg[0])
    p = a[:, :, 1] / math.radians(full_deg[1])
    pos = lambda x: np.clip(x, 0.0, 1.0)  # noqa: E731
    neg = lambda x: np.clip(-x, 0.0, 1.0)  # noqa: E731
    return np.stack([neg(p[:, 0]), pos(p[:, 0]), pos(h[:, 0]), neg(h[:, 0]),
                     neg(p[:, 1]), pos(p[:, 1]), neg(h[:, 1]), pos(h[:, 1])], axis=1)


def eyelook_columns(names: list[str]) -> dict[int, int]:
    """Rig shape position → position in :data:`EYELOOK_SHAPES` for the rig's eyeLook shapes (any
    naming: ``eyeLookUp_L``, ``eyeLookUpLeft``, ``EyeLookUpLeft``)."""
    want = {shape_key(n): k for k, n in enumerate(EYELOOK_SHAPES)}
    return {i: want[shape_key(n)] for i, n in enumerate(names) if shape_key(n) in want}


def livelink_eye_ypr(angles: np.ndarray) -> np.ndarray:
    """(T, 6) Live Link Face ``LeftEyeYaw, LeftEyePitch, LeftEyeRoll, RightEyeYaw, RightEyePitch,
    RightEyeRoll`` from (T, 2, 2) facecap yaw/pitch (row 0 right eye, row 1 left); roll is 0."""
    a = np.asarray(angles, np.float64).reshape(-1, 2, 2)
    z = np.zeros(len(a))
    return np.stack([-a[:, 1, 0], a[:, 1, 1], z, -a[:, 0, 0], a[:, 0, 1], z], axis=1)


def gaze_from_livelink(eye_ypr: np.ndarray) -> np.ndarray:
    """(T, 2, 2) facecap yaw/pitch from Live Link Face's (T, 6) eye columns (inverse of
    :func:`livelink_eye_ypr`; roll dropped)."""
    e = np.asarray(eye_ypr, np.float64).reshape(-1, 6)
    return np.stack([np.stack([-e[:, 3], e[:, 4]], axis=1), np.stack([-e[:, 0], e[:, 1]], axis=1)], axis=1)


def _tracked_points(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """(T, 68, 2) a copy of ``landmarks`` with lost frames NaN (a rejected frame's points may be
    absurd, ±1e300 px, and would overflow any measurement); None without landmarks."""
    if landmarks is None or len(landmarks) == 0:
        return None
    pts = np.array(landmarks, np.float64).reshape(-1, 68, 2)
    pts[np.asarray(lost, bool)] = np.nan
    return pts


def eye_openness(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """(T, 2) eye aspect ratio of each eye (rows as in :mod:`solver.landmarks.eyes`), NaN on lost
    frames or incomplete landmarks; None when the take has no landmarks."""
    from ..landmarks.eyes import EYE_POINTS

    pts = _tracked_points(landmarks, lost)
    if pts is None:
        return None
    ear = np.full((len(pts), 2), np.nan)
    for e, idx in enumerate(EYE_POINTS):
        p = pts[:, idx]
        width = np.linalg.norm(p[:, 0] - p[:, 3], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ear[:, e] = (np.linalg.norm(p[:, 1] - p[:, 5], axis=1)
                         + np.linalg.norm(p[:, 2] - p[:, 4], axis=1)) / (2.0 * width)
    ear[np.asarray(lost, bool)] = np.nan
    return ear


def eye_visibility(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """(T, 2) how much each eye's iris is trusted against the other's in the conjugate gaze: the
    square of its visible corner-to-corner width over the wider eye's (1 for the wider eye; NaN on
    lost frames or incomplete landmarks; None without landmarks).

    Why: on a turned head the far eye's opening is foreshortened and cut by the nose, and both the
    detector's iris and its lid points there degrade. Weighting each eye's angle as an inverse
    variance whose error grows like 1 / width keeps the near eye in charge: on
    ``benchmarks/bench_gaze_clips.py``'s breakingbad clip (head turned 41°) a one-off per-eye probe
    found the far eye 0.44 of the near eye's width with MediaPipe, and reading a right-look as +10°
    of yaw (left) where the near eye read −22°; with this weight the clip's signs are right in every
    segment. Equal-sized eyes keep equal weights."""
    from ..landmarks.eyes import EYE_POINTS

    pts = _tracked_points(landmarks, lost)
    if pts is None:
        return None
    width = np.stack([np.linalg.norm(pts[:, idx[0]] - pts[:, idx[3]], axis=1) for idx in EYE_POINTS], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (width / width.max(axis=1, keepdims=True)) ** 2


def open_levels(ear: np.ndarray, rest: np.ndarray | None = None) -> np.ndarray:
    """(2,) each eye's open aspect ratio, the level a blink is a drop from: its median over the
    ``rest`` frames (a (T,) mask: the performer's calibrated rest, :mod:`solver.fitting.neutral`)
    where that eye is seen there, else over the whole take (NaN for an eye never seen).

    Why the rest: a take whose eyes are shut for most of its frames (a performer crying with her
    eyes shut) has a shut median, and against it the shut eyes were no blink. ``single_face.mp4``'s
    blink held shut for 4 s of 6.4 s read eyeBlink 0.85 / 0.82 (MediaPipe; dlib 0.84 / 0.79), the
    brief blink 0.92 / 0.96 (a one-off probe, ``tests/solver/fitting/test_neutral.py``'s held take;
    with this, :func:`blinks`' held runs and :func:`solver.tracking.lids.closed_levels`' median of
    them: 0.91 / 0.96, dlib 0.90 / 0.93).

    >>> ear = np.array([[0.1, 0.1]] * 6 + [[0.3, 0.28]] * 4)
    >>> open_levels(ear).round(2).tolist(), open_levels(ear, np.arange(10) >= 6).round(2).tolist()
    ([0.1, 0.1], [0.3, 0.28])
    """
    ear = np.asarray(ear, np.float64)
    out = np.full(ear.shape[1], np.nan)
    for e in range(ear.shape[1]):
        col = ear[:, e]
        at_rest = col[np.asarray(rest, bool)] if rest is not None else col[:0]
        for values in (at_rest, col):
            if np.isfinite(values).any():
                out[e] = float(np.nanmedian(values))
                break
    return out


def shut_eyes(ear: np.ndarray, open_level: np.ndarray | None = None) -> np.ndarray:
    """(T, 2) True where an eye is shut, from its aspect ratios ``ear`` (T, 2) (:func:`eye_openness`):
    below :data:`~solver.landmarks.eyes.CLOSED_EAR` or below :data:`BLINK_EAR_RATIO` of its open
    level (``open_level`` (2,), :func:`open_levels`; None: its take's median; a blink is a relative
    drop: eyes differ)."""
    from ..landmarks.eyes import CLOSED_EAR

    ear = np.asarray(ear, np.float64)
    level = open_levels(ear) if open_level is None else np.asarray(open_level, np.float64)
    shut = np.zeros(ear.shape, bool)
    for e in range(ear.shape[1]):
        col = ear[:, e]
        if not np.isfinite(level[e]):
            continue
        limit = max(CLOSED_EAR, BLINK_EAR_RATIO * float(level[e]))
        shut[:, e] = np.isfinite(col) & (col < limit)
    return shut


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), …]`` of the runs of True in a 1-D ``mask`` (``mask[start:stop]`` all True).

    >>> runs(np.array([0, 1, 1, 0, 1], bool))
    [(1, 3), (4, 5)]
    """
    edges = np.diff(np.r_[0, np.asarray(mask, bool).astype(np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def run_seconds(times: np.ndarray):
    """``lasts(start, stop)``: how long frames ``start:stop`` of a take at ``times`` last, from the
    first one's time to a frame step (the take's median) past the last one's.

    >>> round(run_seconds(np.arange(10) / 30.0)(2, 5), 6)
    0.1
    """
    t = np.asarray(times, np.float64)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return lambda a, b: float(t[b - 1] - t[a] + step)


def brief_run(times: np.ndarray, max_seconds: float = BLINK_MAX_SECONDS):
    """``brief(start, stop)``: whether frames ``start:stop`` of a take at ``times`` last no longer
    than ``max_seconds`` (:func:`run_seconds`; a run of just that length counts, however its times
    round): a blink, not lids held narrowed.

    >>> brief = brief_run(np.arange(30) / 30.0)
    >>> brief(0, 15), brief(0, 16)
    (True, False)
    """
    lasts = run_seconds(times)
    return lambda a, b: lasts(a, b) <= max_seconds + 1e-9


def narrowed_runs(shut: np.ndarray, ear: np.ndarray, level: float) -> list[tuple[int, int]]:
    """:func:`runs` of one eye's ``shut`` frames, joined across gaps in which its aspect ratio
    ``ear`` never comes back above :data:`REOPEN_RATIO` of its open ``level``: lids held narrowed
    (a look down, eyes held shut) whose noise crosses the shut line now and then are one run, not
    many brief blinks.

    Why: a look down held at 0.47 of open with detector-like noise (σ 0.015 on 0.33, as
    ``single_face.mp4``'s held frame with 0.5 px of noise) crossed :data:`BLINK_EAR_RATIO` every
    few frames, and its pieces counted as blinks (``tests/solver/tracking/test_gaze.py``).

    >>> shut = np.array([0, 1, 1, 0, 1, 1, 0, 0, 1, 0], bool)
    >>> ear = np.array([.3, .1, .1, .2, .1, .1, .3, .3, .1, .3])
    >>> narrowed_runs(shut, ear, 0.3)
    [(1, 6), (8, 9)]
    >>> ear[3] = np.nan                        # the face lost between them: two runs
    >>> narrowed_runs(shut, ear, 0.3)
    [(1, 3), (4, 6), (8, 9)]
    """
    found = runs(shut)
    out: list[tuple[int, int]] = []
    for a, b in found:
        gap = ear[out[-1][1]:a] if out else ear[:0]
        # a gap with a lost frame (NaN) joins nothing: what the lids did there is not known
        if out and np.isfinite(gap).all() and (gap < REOPEN_RATIO * level).all():
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def blinks(ear: np.ndarray, times: np.ndarray | None, max_seconds: float = BLINK_MAX_SECONDS,
           open_level: np.ndarray | None = None) -> np.ndarray:
    """(T, 2) True where an eye blinks or is surely shut: the frames of :func:`shut_eyes` whose run
    of narrowed lids (:func:`narrowed_runs`) lasts at most ``max_seconds``, a longer run held below
    :data:`HELD_SHUT_RATIO` of its open level (its median) and any frame below
    :data:`SURELY_SHUT_RATIO` of it (``open_level``, :func:`open_levels`; None: its take's median
    aspect ratio); where one eye is so shut, the other's shut frames too (the eyes shut together).
    ``times`` None: every shut frame (no durations known).

    Why: a blink and a look down both narrow the lids, but only a blink is brief. A one-off probe:
    the rig's own lid points at eyeLookDown 0.8 and 0.5 for 40 frames each (the james scan moved by
    ICT, its true landmarks) with irises placed at that gaze, solved by ``solve --landmarks``.
    Counted as blinks, those looks held the gaze (eyeLookDown read 0.51 at 0.8) and set the take's
    shut level (:func:`solver.tracking.lids.closed_levels`), so the lids read eyeBlink 0.91 / 0.64;
    with only brief runs: eyeLookDown 0.98 / 0.68, eyeBlink 0.75 / 0.49 (the lids' share of a look
    down is still read as a blink as well: ICT's eyeLookDown lowers the lid itself). On
    ``benchmarks/bench_real.py``'s cached tracks every score was unchanged (MediaPipe and dlib).
    """
    ear = np.asarray(ear, np.float64)
    level = open_levels(ear) if open_level is None else np.asarray(open_level, np.float64)
    shut = shut_eyes(ear, level)
    if times is None:
        return shut
    brief = brief_run(times, max_seconds)
    out = np.zeros_like(shut)
    with np.errstate(invalid="ignore"):
        surely = ear < SURELY_SHUT_RATIO * level
    for e in range(shut.shape[1]):
        for a, b in narrowed_runs(shut[:, e], ear[:, e], level[e]):
            if brief(a, b):
                out[a:b, e] = True
            elif np.nanmedian(ear[a:b, e]) < HELD_SHUT_RATIO * level[e]:
                surely[a:b, e] = True       # held shut: its noise crosses the line, the run does not
    surely |= surely.any(axis=1, keepdims=True)   # the eyes shut together: one surely shut, both are
    return out | (shut & surely)


def blink_frames(landmarks: np.ndarray | None, lost: np.ndarray, times: np.ndarray,
                 margin_seconds: float = BLINK_MARGIN_SECONDS, rest: np.ndarray | None = None,
                 open_level: np.ndarray | None = None) -> np.ndarray | None:
    """(T, 2) True where an eye's iris centre must not be read as gaze: the eye is closing, shut or
    reopening. A lid coming down covers the top of the iris, so the detected centre sinks (on
    ``single_face.mp4`` one half-open frame after a blink read as eyeLookDown 0.54 before this
    hold); the detector's own confidence does not see it (MediaPipe's iris is always 1).

    An eye counts as shut below :data:`~solver.landmarks.eyes.CLOSED_EAR` or below
    :data:`BLINK_EAR_RATIO` of its take's median aspect ratio (a blink is a relative drop, eyes
    differ) for no longer than a blink lasts, or when surely shut (:func:`blinks`: a held look
    down narrows the lids as much, and its iris must be read), and every frame within
    ``margin_seconds`` of a shut frame, both ways, is held too (the lids take 2–3 frames at 30 fps
    to close and to open). Gaze is solved for whole takes
    (:func:`apply_gaze`), so both sides are known. ``rest``: a (T,) mask of the performer's rest
    frames, whose eyes are the open level (:func:`open_levels`); ``open_level`` (2,) that level
    when it was measured on another take (a rest take, :meth:`solver.session.CaptureSession.steps`).
    None without landmarks.
    """
    ear = eye_openness(landmarks, lost)
    if ear is None:
        return None
    shut = blinks(ear, times, open_level=open_levels(ear, rest) if open_level is None else open_level)
    t = np.asarray(times, np.float64)
    held = shut.copy()
    for e in range(2):
        for k in np.flatnonzero(shut[:, e]):
            held[np.abs(t - t[k]) <= margin_seconds + 1e-9, e] = True
    return held


def narrower_eye(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """(T,) the aspect ratio of each frame's narrower eye (:func:`eye_openness`; NaN on lost
    frames); None without landmarks or when no eye is ever seen."""
    both = eye_openness(landmarks, lost)
    if both is None:
        return None
    ear = both.min(axis=1)
    return ear if np.isfinite(ear).any() else None


def open_eyed_frames(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """The frames whose eyes are at least as open as the take's median (both eye aspect ratios),
    the default "looking into the lens" set: a lid that comes down (a blink starting, a squint, a
    frown) covers the top of the iris, so its detected centre, and the gaze read from it, sinks;
    a median over every frame then puts the zero too low and the open-eyed frames read as looking
    up. None when the take has no landmarks to tell (then every frame counts)."""
    ear = narrower_eye(landmarks, lost)
    if ear is None:
        return None
    # ties within round-off count as open: eyes equally open in every frame (drawn landmarks) read
    # 1e-15 apart, and a plain ≥ then kept an arbitrary half of them, whichever the BLAS rounded up
    return np.isfinite(ear) & (ear >= np.nanmedian(ear) * (1.0 - 1e-9))


def apply_gaze(result, eyes: dict[int, np.ndarray] | None, rig, lens_frames=None) -> str | None:
    """Solve the take's gaze into ``result`` (a :class:`~solver.result.TakeResult`): sets
    ``result.gaze`` (T, 2, 2) calibrated, smoothed yaw/pitch and writes the rig's eyeLook shapes
    from it (:func:`eyelook_weights`; held through frames without a gaze, 0 before the first).

    ``eyes`` maps frame indices to iris centres (``TakeSource.eyes``); ``rig`` gives the eyeball
    model (the actor's rig when one was fitted); ``lens_frames`` are frame indices where the
    performer looks into the lens (None: the median of the open-eyed frames, :func:`open_eyed_frames`). Returns a one-line warning when the
    take has no usable iris centre, else None.
    """
    T = result.n_frames
    if not eyes or T == 0:
        return f"{result.label}: gaze is on but the take has no iris centres (landmark file without " \
               "iris columns?); the eyeLook shapes come from the eye landmarks"
    from ..landmarks.io import eyes_rows

    E = eyes_rows(result.frames, eyes)
    held = blink_frames(result.landmarks, result.lost, result.times, rest=result.rest_mask(),
                        open_level=result.rest_open_level)
    if held is not None:
        E[held] = np.nan      # closing, shut or reopening: the filter holds the gaze through it
    # the eyeballs are placed by the solved head pose alone: anchoring them to the two detected
    # corners added their noise (bench_online's gaze scene: 3.3° → 5.6° raw error at σ = 2 px)
    # the angles are against the performer's head, which a calibrated rest may hold turned in the
    # rig's frame (:func:`solver.fitting.neutral.rest_head_rotation`)
    M = np.eye(3) if result.head_rotation is None else np.asarray(result.head_rotation, np.float64)

    def solve(model: EyeModel) -> np.ndarray:
        return raw_gaze(model, E, None, result.rvecs, result.tvecs, result.camera.K, result.lost, M)

    model = EyeModel.from_rig(rig, forward=M.T @ [0.0, 0.0, 1.0],
                              landmark_offsets=result.neutral_offsets)
    raw = solve(model)
    if not np.isfinite(raw[:, :, 0]).any():
        return f"{result.label}: gaze is on but no iris centre was usable (closed eyes or lost face)"
    if lens_frames is None:
        mask = open_eyed_frames(result.landmarks, result.lost)
    else:
        mask = np.isin(result.frames, np.asarray(list(lens_frames), np.int64))
        if not np.isfinite(raw[mask, :, 0]).any():
            shown = ", ".join(map(str, list(lens_frames)[:5]))
            raise FacecapError(f"{result.label}: none of the frames marked as looking into the lens ({shown}) "
                               "has an iris centre; mark frames where the eyes are open and the face is tracked")
    model, raw = calibrate_model(model, raw, mask, solve)
    offset = calibration_offset(raw, mask)
    fps = result.settings.fps if result.settings is not None else 30.0
    trust = E[:, :, 2]
    visible = eye_visibility(result.landmarks, result.lost)
    if visible is not None:
        trust = trust * np.where(np.isfinite(visible), visible, 1.0)
    result.gaze = smooth_gaze(raw[:, :, :2] - offset, trust, result.times, fps, vergence_on_lens(raw))
    result.gaze_offset = offset
    columns = eyelook_columns(result.names)
    if columns:
        w = eyelook_weights(result.gaze)
        held = np.zeros(8)
        for k in range(T):
            if np.isfinite(w[k]).all():
                held = w[k]
            if not result.lost[k]:
                for i, j in columns.items():
                    result.weights[k, i] = held[j]
    return None
