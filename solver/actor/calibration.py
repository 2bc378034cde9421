"""Actor calibration from a take's own 68-point landmarks: the performer's neutral face on the rig.

The solver assumes the performer has the rig's face; another face shows up as spurious, held
expressions (a near-neutral frame of a real take solved as cheekPuff 0.6) and larger 3D error.
:func:`fit_actor_from_landmarks` finds a smooth 3D change of the rig's neutral (an
:class:`~solver.actor.identity.IdentityBasis` field, defined at the landmark vertices and extended
smoothly; eyes and teeth follow rigidly) jointly with every chosen frame's pose and weights, so
the identity's depth is observed through the head's rotation. Rounds of:

1. solve the whole take with the current actor rig (:class:`~solver.tracking.tracker.FaceTracker`, the
   given prior) → per-frame pose, weights, (contour) landmark vertices;
2. choose up to ``max_frames`` well-spread frames (farthest-point sampling in head rotation and
   weights; given neutral frames always included, their weights held at 0);
3. refine identity + those frames' poses and weights jointly (:mod:`solver.actor.joint_fit`).

The expressions are carried over unchanged (``Rig(new_neutral, rig.deltas, …)``) unless an
``expression_transfer(rig, new_neutral) -> deltas`` callable is given (e.g. deformation transfer).

What is and is not identifiable from 2D landmarks (see the README section "Actor calibration"):

* Rigid motion and overall scale of the identity are not: the pose absorbs rotation and
  translation, the distance absorbs scale. That similarity part is pinned to zero (the rig keeps
  its size; :mod:`solver.actor.joint_fit`).
* Image-plane (x, y) offsets at the landmarks are well observed from any frame; depth offsets
  only through head rotation (a 5 mm depth change moves a landmark by ~1 px at 8° of yaw at 55 cm);
  ``report.observability`` gives, per axis, the fraction of the prior's uncertainty left.
* Face shape vs a held expression: a constant offset that lies in the span of the shapes' landmark
  deltas is equally well explained by a neutral change or by weights held over the whole take. The
  weight prior (pulls weights to the training performers' typical values), the bounds (weights
  cannot go below 0, so "less than neutral" must be identity), the identity prior and optional
  neutral frames decide; a performer who holds one expression throughout cannot be told from one
  whose face looks like it, unless neutral frames are given.
* The jaw-line landmarks 0–16 slide on the silhouette in video (``jaw_mode="contour"``): their
  identity is only weakly observed, so they get ``jaw_weight`` and the smooth field ties them to
  the rest of the face.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .joint_fit import FrameSet, JointProblem, solve_joint
from .identity import (DEFAULT_DETAIL_LENGTH_SCALE, DEFAULT_DETAIL_RATIO, DEFAULT_LENGTH_SCALE,
                             DEFAULT_PRIOR_STD, IdentityBasis)
from ..geometry.camera import Camera
from ..errors import FacecapError
from ..progress import ProgressCallback, notify, span
from ..rig import Rig
from ..tracking.tracker import JAW_LANDMARKS, FaceTracker, JawContour, TrackerSettings

#: fewest tracked frames a calibration accepts (1 s at 30 fps); a few seconds with some head
#: rotation are better (benchmarks/bench_actor.py)
MIN_FRAMES = 30
#: regulariser ``identity_weight·F·‖z‖²`` (px² per frame; z ~ N(0, I)); benchmarks/bench_actor.py
#: on alex_rom_3 performers: 0.3–1 equally good (3D error within 2 %), 3 worse; 1 keeps the
#: identity smaller when the head barely turns
DEFAULT_IDENTITY_WEIGHT = 1.0
#: sparsity ``weight_l1·Σα`` on the chosen frames' weights in the joint fit (px² per unit weight):
#: it decides part of the face-shape vs held-expression ambiguity towards "face shape". On
#: alex_rom_3 performers (the rig's own face, ICT fitted to james, two synthetic) the 3D error
#: relative to the generic rig, averaged: 0.64 (0), 0.58 (3), 0.50 (10), 0.51 (30), 0.57 (60);
#: on the rig's own face calibration then costs +14 % (+43 % without it: the identity otherwise
#: takes the take's mean expression minus the prior's mean)
DEFAULT_WEIGHT_L1 = 10.0


@dataclass
class ActorFitReport:
    """What :func:`fit_actor_from_landmarks` did.

    ``frames_used`` (rows of the take), ``neutral_frames`` (rows held neutral), ``n_tracked``,
    ``landmark_offsets`` (68, 3) identity offset at the landmark vertices (rig units),
    ``offset_mean``/``offset_max`` (norm over landmarks, rig units), ``observability`` (3,) per axis
    x, y, z: posterior/prior variance of the landmark offsets (0 = determined by the data,
    1 = only by the prior), ``rotation_range_deg`` (3,) spread (5–95 %) of the tracked head
    rotation, ``iterations`` (one dict per round: the tracker's mean reprojection px with the rig
    of that round, the joint refinement's px at its start, end and every accepted step),
    ``noise_px`` (robust pixel-noise estimate), ``timings`` (s).
    """

    frames_used: np.ndarray
    neutral_frames: np.ndarray
    n_tracked: int
    landmark_offsets: np.ndarray
    offset_mean: float
    offset_max: float
    observability: np.ndarray
    rotation_range_deg: np.ndarray
    iterations: list[dict] = field(default_factory=list)
    noise_px: float = float("nan")
    timings: dict = field(default_factory=dict)
    z: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """Plain JSON-ready values (for a report file next to the actor rig)."""
        return dict(frames_used=self.frames_used.tolist(), neutral_frames=self.neutral_frames.tolist(),
                    n_tracked=self.n_tracked, offset_mean=self.offset_mean, offset_max=self.offset_max,
                    landmark_offsets=np.round(self.landmark_offsets, 5).tolist(),
                    observability=self.observability.tolist(),
                    rotation_range_deg=self.rotation_range_deg.tolist(), iterations=self.iterations,
                    noise_px=self.noise_px, timings=self.timings)

    def summary(self) -> str:
        it = self.iterations
        rep = " → ".join(f"{d['tracker_px']:.2f}" for d in it)
        return (f"actor: {len(self.frames_used)} of {self.n_tracked} tracked frames "
                f"({len(self.neutral_frames)} neutral); landmark offsets mean {self.offset_mean:.3f}, "
                f"max {self.offset_max:.3f}; observability x/y/z "
                + "/".join(f"{v:.2f}" for v in self.observability)
                + f"; tracker reprojection per round {rep} px; {self.timings.get('total', 0):.1f} s")


@dataclass
class TakeTrack:
    """One tracker pass over a take (rows = frames of the take; NaN / lost where no face)."""

    rvecs: np.ndarray
    tvecs: np.ndarray
    weights: np.ndarray
    vertices: np.ndarray
    error_px: np.ndarray
    lost: np.ndarray

    @property
    def mean_error_px(self) -> float:
        e = self.error_px[~self.lost]
        return float(np.nanmean(e)) if e.size else float("nan")


def track_take(rig: Rig, camera: Camera, points: np.ndarray, times: np.ndarray, prior=None,
               settings: TrackerSettings | None = None, *,
               progress: ProgressCallback | None = None) -> TakeTrack:
    """Solve every frame with a fresh :class:`FaceTracker`; keep pose, weights, landmark vertices.
    ``progress(fraction, message)`` is called every 25 frames."""
    tracker = FaceTracker(rig, camera, prior, settings)
    T = len(points)
    out = TakeTrack(np.full((T, 3), np.nan), np.full((T, 3), np.nan), np.zeros((T, rig.n_shapes)),
                    np.tile(np.asarray(rig.landmark_vertices), (T, 1)), np.full(T, np.nan),
                    np.ones(T, bool))
    for k in range(T):
        if k % 25 == 0:
            notify(progress, k / max(T, 1), f"tracking frame {k + 1} of {T}")
        p = points[k]
        res = tracker.step(p if np.isfinite(p).all() else None, float(times[k]))
        out.weights[k] = res.weights
        if not res.lost:
            out.rvecs[k], out.tvecs[k], out.error_px[k] = res.rvec, res.tvec, res.reprojection_error_px
            out.vertices[k] = tracker.landmark_vertices_
            out.lost[k] = False
    return out


def make_actor_rig(rig: Rig, offsets: np.ndarray, expression_transfer=None) -> Rig:
    """``rig`` with its neutral moved by ``offsets`` (V, 3), its stored vertex regions kept; the
    deltas are kept unless ``expression_transfer(rig, new_neutral) -> deltas (N, V, 3)`` is given."""
    neutral = rig.neutral.astype(np.float64) + offsets
    deltas = rig.deltas if expression_transfer is None else expression_transfer(rig, neutral)
    return Rig(neutral, deltas, list(rig.names), rig.landmark_vertices, list(rig.regions),
               rig.face_indices, rig.face_offsets, dict(rig.vertex_regions))


def select_frames(track: TakeTrack, max_frames: int, required: np.ndarray | None = None,
                  max_error_factor: float = 3.0) -> np.ndarray:
    """Up to ``max_frames`` rows spread over head rotation and weights (farthest-point sampling).

    Features: rotation in units of 3° and weights in units of 0.2; frames whose reprojection error
    is above ``max_error_factor`` × the median are left out (tracking failures); ``required`` rows
    come first.
    """
    ok = ~track.lost
    err = track.error_px
    if ok.any():
        ok &= err <= max_error_factor * np.nanmedian(err[ok])
    cand = np.flatnonzero(ok)
    req = np.array([], np.int64) if required is None else np.asarray(required, np.int64)
    req = req[~track.lost[req]]  # a frame the tracker lost has no pose to start from
    cand = np.union1d(cand, req)
    if len(cand) <= max_frames:
        return cand
    rot = np.array([cv2.Rodrigues(r)[0] for r in track.rvecs[cand]])
    ref = rot[len(rot) // 2]
    rel = np.array([cv2.Rodrigues(R @ ref.T)[0].ravel() for R in rot])       # radians
    feat = np.hstack([rel / np.radians(3.0), track.weights[cand] / 0.2])
    chosen = [int(np.searchsorted(cand, r)) for r in req] or [int(np.argmin(np.linalg.norm(rel, axis=1)))]
    d = np.min(np.linalg.norm(feat[:, None] - feat[chosen][None], axis=2), axis=1)
    while len(chosen) < max_frames:
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        d = np.minimum(d, np.linalg.norm(feat - feat[nxt], axis=1))
    return np.sort(cand[chosen])


def _as_points(landmarks, times):
    """(points (T, 68, 2), times (T,), image size or None) from a LandmarkTrack or arrays."""
    if hasattr(landmarks, "points") and hasattr(landmarks, "times"):
        return (np.asarray(landmarks.points, np.float64), np.asarray(landmarks.times, np.float64),
                getattr(landmarks, "image_size", None))
    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (68, 2):
        raise FacecapError(f"landmarks must have shape (frames, 68, 2), got {pts.shape}")
    ts = np.arange(len(pts)) / 30.0 if times is None else np.asarray(times, np.float64)
    if ts.shape != (len(pts),):
        raise FacecapError(f"{len(ts)} times for {len(pts)} landmark frames")
    return pts, ts, None


def _check_neutral_frames(neutral_frames, valid: np.ndarray) -> np.ndarray:
    nf = np.array([], np.int64) if neutral_frames is None else np.unique(np.asarray(neutral_frames, np.int64))
    bad = nf[(nf < 0) | (nf >= len(valid))]
    if bad.size:
        raise FacecapError(f"neutral frames {bad[:5].tolist()} are outside the take (0–{len(valid) - 1})")
    lost = nf[~valid[nf]]
    if lost.size:
        raise FacecapError(f"neutral frames {lost[:5].tolist()} have no landmarks (lost frames); "
                           "pick frames where the face is tracked")
    return nf


def fit_actor_from_landmarks(rig: Rig, landmarks, camera: Camera | None = None, prior=None,
                             neutral_frames=None, settings: TrackerSettings | None = None, *,
                             times=None, max_frames: int = 200, max_tracked: int = 2000, rounds: int = 2,
                             identity_weight: float = DEFAULT_IDENTITY_WEIGHT,
                             length_scale: float = DEFAULT_LENGTH_SCALE,
                             prior_std: float = DEFAULT_PRIOR_STD,
                             detail_length_scale: float | None = DEFAULT_DETAIL_LENGTH_SCALE,
                             detail_ratio: float = DEFAULT_DETAIL_RATIO,
                             jaw_weight: float | None = None,
                             huber: float = 2.5, weight_l1: float = DEFAULT_WEIGHT_L1,
                             neutral_share: float = 0.5,
                             joint_iterations: int = 15,
                             expression_transfer=None, basis: IdentityBasis | None = None,
                             progress: ProgressCallback | None = None,
                             ) -> tuple[Rig, ActorFitReport]:
    """The performer's actor rig from a take's 68-point landmarks (see module docstring).

    Parameters
    ----------
    rig : Rig
        The template rig (its shapes are kept; its neutral is replaced).
    landmarks : LandmarkTrack or ndarray, shape (T, 68, 2)
        The take's landmarks (see below).
    camera, prior, neutral_frames, settings
        See below; everything after ``*`` tunes the fit.

    Returns
    -------
    actor_rig : Rig
    report : ActorFitReport

    Notes
    -----
    ``landmarks`` a :class:`~solver.landmarks.io.LandmarkTrack` or an array
    (T, 68, 2) px (NaN rows = lost; then ``times`` in s, default 30 fps); ``camera`` (default
    :meth:`Camera.guess` from the track's image size); ``prior`` the weight prior used by the
    tracker and the joint fit (None = no prior, not recommended: held expressions and identity
    then trade freely); ``neutral_frames`` optional row indices of frames known to be neutral
    (weights held at 0; never required; together they carry ``neutral_share`` of the landmark
    evidence, so that a few of them are not outvoted by a take's held expressions);
    ``settings`` the tracker's (``jaw_mode="contour"`` for real video, ``"fixed"`` for synthetic
    data that project fixed vertices).

    Regularisation: ``identity_weight`` (px² per frame per unit ‖z‖²), ``length_scale``,
    ``prior_std``, ``detail_length_scale`` (None = none) and ``detail_ratio`` of the identity
    field (rig units; see :mod:`solver.actor.identity`), ``jaw_weight`` (the jaw-line landmarks'
    weight in the identity fit; default 0.5 in contour mode, else 1), ``huber`` (× robust noise
    σ), ``weight_l1`` (sparsity on the weights in the joint fit, px² per unit weight;
    :data:`DEFAULT_WEIGHT_L1`). ``expression_transfer(rig, new_neutral) -> deltas`` replaces the
    default "keep the deltas" for the returned rig (the fit itself uses the rig's deltas).

    Cost: ``rounds`` tracker passes over at most ``max_tracked`` frames (every k-th frame of a
    longer take) and a joint refinement of ``max_frames`` well-spread ones.

    ``progress(fraction, message)`` (optional) is called at step boundaries: every 25 tracked
    frames and every joint iteration of each round (it may raise to stop the fit).

    Returns ``(actor_rig, report)``; raises :class:`FacecapError` when fewer than
    :data:`MIN_FRAMES` frames have landmarks, or for neutral frames outside the take or lost.
    """
    t_start = time.perf_counter()
    pts, ts, size = _as_points(landmarks, times)
    valid = np.isfinite(pts).all(axis=(1, 2))
    if valid.sum() < MIN_FRAMES:
        raise FacecapError(f"actor calibration needs at least {MIN_FRAMES} frames with landmarks "
                           f"(about 1 s at 30 fps; a few seconds with some head rotation are better); "
                           f"this take has {int(valid.sum())} of {len(pts)}")
    nf = _check_neutral_frames(neutral_frames, valid)
    if camera is None:
        if size is None:
            raise FacecapError("actor calibration needs a camera (or a landmark file with the image size)")
        camera = Camera.guess(*size)
    s = settings if settings is not None else TrackerSettings()
    if jaw_weight is None:
        jaw_weight = 0.5 if s.jaw_mode == "contour" else 1.0
    lmw = np.ones(68)
    lmw[JAW_LANDMARKS] = jaw_weight
    timings = {}
    notify(progress, 0.0, "identity basis")
    t0 = time.perf_counter()
    if basis is None:
        basis = IdentityBasis.from_rig(rig, length_scale, prior_std, detail_length_scale, detail_ratio)
    timings["basis"] = time.perf_counter() - t0
    problem = JointProblem(rig, basis, camera.K, lmw, prior, identity_weight, huber, weight_l1)
    contour = JawContour.from_rig(rig) if s.jaw_mode == "contour" else None
    und = np.array([camera.undistort_points(p) if ok else p for p, ok in zip(pts, valid)])
    z = np.zeros((3, basis.n_modes))
    actor, iterations, timings["track"], timings["joint"] = rig, [], 0.0, 0.0
    result = track = sel = None
    # long takes: track every k-th frame (at most max_tracked), always the neutral ones
    rows = np.union1d(np.arange(0, len(pts), max(1, -(-len(pts) // max_tracked))), nf)
    for rnd in range(rounds):
        # each round: tracking 70 %, joint refinement 30 % of its share (after 2 % for the basis)
        lo, hi = 0.02 + 0.98 * rnd / rounds, 0.02 + 0.98 * (rnd + 1) / rounds
        mid = lo + 0.7 * (hi - lo)
        t0 = time.perf_counter()
        track = track_take(actor, camera, pts[rows], ts[rows], prior, s,
                           progress=_round_message(span(progress, lo, mid), rnd, rounds))
        timings["track"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        local = select_frames(track, max_frames, np.searchsorted(rows, nf))
        sel = rows[local]
        fs = FrameSet(und[sel], track.vertices[local].copy(),
                      np.array([cv2.Rodrigues(r)[0] for r in track.rvecs[local]]), track.tvecs[local].copy(),
                      track.weights[local].copy(), np.isin(sel, nf), sel)
        fs.frame_weights = _neutral_frame_weights(fs.neutral_mask, neutral_share)
        repick = None if contour is None else _contour_repick(rig, basis, contour, camera.K)
        result = solve_joint(problem, fs, z, max_iter=joint_iterations, repick=repick,
                             progress=_round_message(span(progress, mid, hi), rnd, rounds))
        z = result.z
        actor = make_actor_rig(rig, basis.field(z))
        timings["joint"] += time.perf_counter() - t0
        iterations.append(dict(round=rnd, tracker_px=track.mean_error_px,
                               joint_px_start=result.reprojection_px[0], joint_px=result.reprojection_px[-1],
                               joint_iterations=len(result.energy) - 1,
                               joint_px_trace=[float(v) for v in result.reprojection_px]))
    if expression_transfer is not None:
        actor = make_actor_rig(rig, basis.field(z), expression_transfer)
    timings["total"] = time.perf_counter() - t_start
    notify(progress, 1.0, "actor fitted")
    return actor, _report(basis, problem, result, track, sel, nf, int(valid.sum()), iterations, timings)


def _round_message(progress: ProgressCallback, rnd: int, rounds: int) -> ProgressCallback:
    """``progress`` with "round r/n: " before each message."""
    return lambda fraction, message="": progress(fraction, f"round {rnd + 1}/{rounds}: {message}")


def _neutral_frame_weights(neutral_mask: np.ndarray, share: float) -> np.ndarray:
    """Frame weights giving the neutral frames ``share`` of the landmark evidence (at least 1 each).

    Without it a few neutral frames among hundreds lose to the rest: a performer who smiles through
    most of a take gets a "smiling" neutral, and the given neutral frames are then solved as frowns.
    """
    w = np.ones(len(neutral_mask))
    n = int(neutral_mask.sum())
    if 0 < n < len(w):
        w[neutral_mask] = max(1.0, share / (1.0 - share) * (len(w) - n) / n)
    return w


def _contour_repick(rig: Rig, basis: IdentityBasis, contour: JawContour, K: np.ndarray):
    """Jaw landmarks → the current actor shape's silhouette vertices (for :func:`solve_joint`)."""
    def repick(z, fs):
        actor = make_actor_rig(rig, basis.field(z))
        v = fs.vertices.copy()
        for f in range(len(v)):
            rvec = cv2.Rodrigues(fs.R[f])[0].ravel()
            v[f, contour.landmark_ids] = contour.select(actor, fs.alpha[f], rvec, fs.t[f], K)
        return v
    return repick


def _report(basis, problem, result, track, sel, nf, n_tracked, iterations, timings) -> ActorFitReport:
    z = result.z
    off = basis.landmark_offsets(z)
    norms = np.linalg.norm(off, axis=1)
    # posterior vs prior-only variance of the landmark offsets, per axis (Laplace approximation)
    k = basis.n_modes
    prior_h = 2.0 * problem.identity_weight * len(sel)
    cov = np.linalg.pinv(result.posterior_hessian)
    G = basis.landmark_modes
    obs = np.empty(3)
    for d in range(3):
        post = np.einsum("li,ij,lj->l", G, cov[d * k:(d + 1) * k, d * k:(d + 1) * k], G)
        pri = (G * G).sum(1) / prior_h
        obs[d] = float(np.mean(post / np.maximum(pri, 1e-300)))
    ok = ~track.lost
    rot = np.array([cv2.Rodrigues(r)[0] for r in track.rvecs[ok]])
    ypr = np.degrees(np.array([_ypr(R) for R in rot])) if len(rot) else np.zeros((1, 3))
    spread = np.percentile(ypr, 95, axis=0) - np.percentile(ypr, 5, axis=0)
    return ActorFitReport(sel, nf, n_tracked, off, float(norms.mean()), float(norms.max()), obs, spread,
                          iterations, result.noise_px, timings, z)


def _ypr(R: np.ndarray) -> np.ndarray:
    from ..geometry.rotations import rvec_to_ypr

    return rvec_to_ypr(cv2.Rodrigues(R)[0].ravel())


class OnlineActorCalibration:
    """Solve a take frame by frame; adapt the actor during the first seconds, then hold it fixed.

    For the first ``calibration_seconds`` (take time) every frame is solved with the rig as given
    and its landmarks are buffered; once that much time has passed and at least ``min_frames``
    frames had a face, :func:`fit_actor_from_landmarks` runs once on the buffer (a one-off pause
    of about a second per 100 buffered frames) and the tracker continues with the actor rig, its
    filters and last pose carried over. Call :meth:`finish` at the end of a take shorter than
    ``calibration_seconds`` to calibrate on what there is; :meth:`resolve_buffer` re-solves the
    buffered frames with the actor rig (offline use: replace the first seconds' results).

    Attributes: ``tracker`` (current :class:`FaceTracker`), ``rig_`` (rig in use),
    ``actor_rig_`` / ``report_`` (None until calibrated), ``calibrated_``, ``error_`` (why a
    calibration did not happen, else None), ``n_buffered_``.

    Example (the solve loop)::

        cal = OnlineActorCalibration(rig, camera, prior, TrackerSettings(jaw_mode="contour"))
        for frame, t, points in frames:
            result = cal.step(points, t)        # FrameResult, as FaceTracker.step
        cal.finish()
    """

    def __init__(self, rig: Rig, camera: Camera, prior=None, settings: TrackerSettings | None = None,
                 calibration_seconds: float = 5.0, min_frames: int = MIN_FRAMES,
                 neutral_frames=None, **fit_options) -> None:
        self.base_rig, self.camera, self.prior = rig, camera, prior
        self.settings = settings if settings is not None else TrackerSettings()
        self.calibration_seconds = float(calibration_seconds)
        self.min_frames = max(int(min_frames), MIN_FRAMES)
        self.neutral_frames = neutral_frames
        self.fit_options = fit_options
        self.tracker = FaceTracker(rig, camera, prior, self.settings)
        self.rig_, self.actor_rig_, self.report_ = rig, None, None
        self.calibrated_, self.error_, self._gave_up = False, None, False
        self._points: list[np.ndarray] = []
        self._times: list[float] = []
        self._n_valid = 0             # buffered frames with a face (counted, not re-scanned per frame)

    @property
    def n_buffered_(self) -> int:
        return len(self._points)

    def step(self, landmarks: np.ndarray | None, time: float | None = None):
        """Solve one frame (as :meth:`FaceTracker.step`); may calibrate first (see class docstring)."""
        if time is None:
            time = (self._times[-1] + 1.0 / self.settings.fps) if self._times else 0.0
        result = self.tracker.step(landmarks, time)
        if not self.calibrated_ and not self._gave_up:
            pts = np.full((68, 2), np.nan) if landmarks is None else np.asarray(landmarks, np.float64)
            self._points.append(pts.reshape(68, 2))
            self._times.append(float(time))
            self._n_valid += bool(np.isfinite(pts).all())
            if (self._times[-1] - self._times[0] >= self.calibration_seconds
                    and self._n_valid >= self.min_frames):
                self.calibrate()
        return result

    def calibrate(self) -> bool:
        """Fit the actor on the buffered frames now and switch to it; False (``error_`` says why)
        when there are too few frames with a face."""
        if self.calibrated_:
            return True
        if self._n_valid < self.min_frames:
            self.error_ = (f"actor calibration skipped: {self._n_valid} buffered frames with a face, "
                           f"need at least {self.min_frames}")
            return False
        try:
            actor, report = fit_actor_from_landmarks(
                self.base_rig, np.array(self._points), self.camera, self.prior, self.neutral_frames,
                self.settings, times=np.array(self._times), **self.fit_options)
        except FacecapError as exc:  # e.g. neutral frames outside the buffer: go on with the rig
            self.error_, self._gave_up = f"actor calibration skipped: {exc}", True
            return False
        old = self.tracker
        new = FaceTracker(actor, self.camera, self.prior, self.settings)
        # carry the state over: filters and last solution are rig-independent
        new.landmark_filter, new.pose_filter = old.landmark_filter, old.pose_filter
        new.rvec_, new.tvec_, new.weights_, new.n_lost_ = old.rvec_, old.tvec_, old.weights_, old.n_lost_
        self.tracker, self.rig_, self.actor_rig_, self.report_ = new, actor, actor, report
        self.calibrated_, self.error_ = True, None
        return True

    def finish(self) -> bool:
        """End of the take: calibrate on the buffer if that has not happened yet."""
        return self.calibrate()

    def resolve_buffer(self) -> list:
        """The buffered frames solved again, from scratch, with the current rig (FrameResults)."""
        tracker = FaceTracker(self.rig_, self.camera, self.prior, self.settings)
        return [tracker.step(p if np.isfinite(p).all() else None, t)
                for p, t in zip(self._points, self._times)]
