"""Streaming face tracker: per frame landmark Kalman → PnP → joint pose+weight refinement →
pose Kalman → bounded weight fit (pose held) → diagnostics.

Usage::

    tracker = FaceTracker(rig, Camera.guess(640, 480), prior=RidgePrior(20.0))
    result = tracker.step(points_68x2, time=0.033)   # or tracker.step(None) for a lost frame

The jaw line (iBUG landmarks 0–16) follows the face's silhouette, not fixed vertices; see
:class:`JawContour` and ``TrackerSettings.jaw_mode``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import cv2
import numpy as np

from ..geometry.camera import Camera
from ..errors import FacecapError
from ..fitting.fit import LandmarkBasis, fit_pose_and_weights, fit_weights
from .kalman import LandmarkKalman, PoseKalman
from .lids import MeasuredTerm, blink_columns, lid_targets, wide_columns
from ..geometry.rotations import quat_to_rvec, rvec_to_quat
from .pose import solve_pnp
from ..rig import Rig
from ..landmarks.screening import MAX_ABS_PX
from ..settings import JAW_MODES, TrackerSettings  # noqa: F401  (TrackerSettings is part of this API)

JAW_LANDMARKS = np.arange(17)  # iBUG 0–16: the jaw line / face silhouette


@dataclass
class FrameResult:
    """One frame's output. On lost frames ``weights`` hold the last solved values and the pose is
    the Kalman prediction (NaN before the first face).

    Quality: ``reprojection_error_px`` / ``reprojection_max_px`` (mean / max distance of the
    solved landmarks to the input ones), ``prior_energy`` (the prior term at the solution, px²),
    ``prior_log_density``, ``recovered`` (the frame was solved afresh: the first face after a
    (re)start, or tracking slipped and a RANSAC PnP gave a better solution).
    """

    lost: bool
    rvec: np.ndarray
    tvec: np.ndarray
    quaternion: np.ndarray
    weights: np.ndarray
    reprojection_error_px: float
    prior_log_density: float
    landmarks_filtered: np.ndarray
    landmarks_projected: np.ndarray = field(default_factory=lambda: np.full((68, 2), np.nan))
    time: float = float("nan")
    n_inliers: int = 0
    reprojection_max_px: float = float("nan")
    prior_energy: float = float("nan")
    recovered: bool = False


# ------------------------------------------------------------------------------ jaw contour
class JawContour:
    """Candidate silhouette vertices for the 17 jaw-line landmarks, and the per-frame choice.

    For each jaw landmark vertex ``v_j`` the candidates are the rig vertices on a thin strip
    through ``v_j`` across the face outline: within ``half_width`` of the line through ``v_j``
    along the outward contour normal in the frontal (x, y) plane, from ``inner`` inside to
    ``outer`` outside, within ``depth`` of ``v_j`` in z (so no ear or back of the head). Each
    frame, with the current shape and pose, the candidate projecting furthest along the outward
    image direction is that strip's point on the silhouette; it becomes the landmark's vertex.
    Model-space assumptions: +y up, +z out of the face (ICT-FaceKit convention).
    """

    def __init__(self, candidates: list[np.ndarray], normals: np.ndarray, landmark_ids: np.ndarray) -> None:
        self.candidates = candidates          # per jaw landmark: vertex indices
        self.normals = normals                # (17, 3) outward model-space directions
        self.landmark_ids = landmark_ids      # which of the 68 landmarks (0–16)
        self.all_ = np.concatenate(candidates)
        width = max(len(c) for c in candidates)
        # (17, width) positions into all_, padded by repeating each strip's first candidate
        self.slots_ = np.zeros((len(candidates), width), np.int64)
        start = 0
        for j, c in enumerate(candidates):
            self.slots_[j] = start
            self.slots_[j, :len(c)] = start + np.arange(len(c))
            start += len(c)

    @classmethod
    def from_rig(cls, rig: Rig, half_width: float = 0.35, inner: float = 2.0, outer: float = 2.5,
                 depth: float = 3.0, vertex_pool: np.ndarray | None = None) -> "JawContour":
        """Build candidate strips from the rig's neutral geometry (units of the rig, cm for ICT)."""
        V = rig.neutral.astype(np.float64)
        lm = rig.landmark_vertices[JAW_LANDMARKS]
        pool = np.arange(rig.n_vertices) if vertex_pool is None else np.asarray(vertex_pool)
        P = V[lm]
        centre = P[:, :2].mean(axis=0)
        cands, normals = [], []
        for j in range(len(lm)):
            tangent = P[min(j + 1, len(lm) - 1), :2] - P[max(j - 1, 0), :2]
            tangent /= np.linalg.norm(tangent)
            normal = np.array([tangent[1], -tangent[0]])
            if normal @ (P[j, :2] - centre) < 0:
                normal = -normal
            rel = V[pool] - P[j]
            along, across = rel[:, :2] @ normal, rel[:, :2] @ tangent
            keep = (np.abs(across) <= half_width) & (along >= -inner) & (along <= outer) & (np.abs(rel[:, 2]) <= depth)
            idx = pool[keep]
            cands.append(np.union1d(idx, [lm[j]]).astype(np.int64))
            normals.append([normal[0], normal[1], 0.0])
        return cls(cands, np.array(normals), JAW_LANDMARKS.copy())

    def _cache(self, rig: Rig) -> None:
        if getattr(self, "_rig_id", None) != id(rig):
            self._rig_id = id(rig)
            self.neutral_ = rig.neutral[self.all_].astype(np.float64)                  # (C, 3)
            self.deltas_ = rig.deltas[:, self.all_].astype(np.float64)                 # (N, C, 3)
            self._flat = self.deltas_.reshape(rig.n_shapes, -1)

    def select_slots(self, rig: Rig, alpha: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
                     K: np.ndarray) -> np.ndarray:
        """Positions into ``all_`` of each strip's silhouette point for this shape and pose."""
        self._cache(rig)
        X = self.neutral_ + (alpha @ self._flat).reshape(-1, 3)
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
        C = X @ R.T + np.asarray(tvec, dtype=np.float64)
        uv = C[:, :2] / C[:, 2:3] * [K[0, 0], K[1, 1]]
        # outward image direction per strip: the model normal rotated into the image plane
        d = (self.normals @ R.T)[:, :2]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        score = np.einsum("jwk,jk->jw", uv[self.slots_], d)
        return self.slots_[np.arange(len(self.slots_)), np.argmax(score, axis=1)]

    def select(self, rig: Rig, alpha: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, K: np.ndarray
               ) -> np.ndarray:
        """Vertex index per jaw landmark: its strip's silhouette point for this shape and pose."""
        return self.all_[self.select_slots(rig, alpha, rvec, tvec, K)]


class _ScaledPrior:
    """A prior term with its energy multiplied by ``scale`` (the tracker's λ knob)."""

    def __init__(self, prior, scale: float) -> None:
        self.prior, self.scale = prior, float(scale)

    def value_grad_hess(self, alpha):
        E, g, H = self.prior.value_grad_hess(alpha)
        return self.scale * E, self.scale * g, self.scale * H


# ------------------------------------------------------------------------------ tracker
class FaceTracker:
    """Online solver: feed one frame of 68 landmarks at a time with :meth:`step`.

    Parameters
    ----------
    rig : Rig
        The face rig, with landmark vertices.
    camera : Camera
        Intrinsics of the frames.
    prior : prior term, optional
        Any object with ``value_grad_hess``; optional ``begin_frame`` (called once per solved frame
        with the previous frame's weights, or None on the first frame after a (re)start) and
        ``log_density`` for the diagnostics.
    settings : TrackerSettings, optional
        The filters' and the fit's settings.
    landmark_offsets : ndarray, shape (68, 3), optional
        Added (rig frame, rig units) to the neutral position of whichever vertex each landmark uses,
        the jaw-line silhouette vertices included: neutral calibration
        (:mod:`solver.fitting.neutral`). Zero by default. Given, the lids' blink measurement
        (``settings.lid_weight``, :mod:`solver.tracking.lids`) joins the fit.
    lid_closed : ndarray, shape (2,), optional
        Each eye's aspect ratio at the take's fullest blinks (:func:`solver.tracking.lids.closed_levels`),
        read as a shut eye by the lids' term; None or NaN: the rig's own shut lid.

    Notes
    -----
    State: ``weights_`` (last solved α), ``rvec_``/``tvec_`` (last pose), ``landmark_filter``,
    ``pose_filter``, ``n_lost_`` (consecutive lost frames), ``landmark_vertices_`` (current 68
    vertex indices; the jaw ones change each frame in "contour" mode).
    """

    def __init__(self, rig: Rig, camera: Camera, prior=None, settings: TrackerSettings | None = None,
                 landmark_offsets: np.ndarray | None = None, lid_closed: np.ndarray | None = None) -> None:
        if rig.landmark_vertices is None:
            raise FacecapError("the rig has no landmark vertices: pass --landmark-vertices FILE")
        self.rig, self.camera, self.prior = rig, camera, prior
        self.landmark_offsets = (np.zeros((68, 3)) if landmark_offsets is None
                                 else np.asarray(landmark_offsets, np.float64).reshape(68, 3))
        self.lid_closed = None if lid_closed is None else np.asarray(lid_closed, np.float64).reshape(2)
        # the lids' blink term reads closure against the performer's rest: only once it is calibrated
        self._blink_columns = (blink_columns(rig.names) if landmark_offsets is not None
                               and settings is not None and getattr(settings, "lid_weight", 0.0) > 0 else None)
        self._wide_columns = wide_columns(rig.names) if self._blink_columns is not None else None
        self.settings = s = settings if settings is not None else TrackerSettings()
        dt = 1.0 / s.fps
        self.landmark_filter = LandmarkKalman(68, s.landmark_process_noise, s.landmark_measurement_noise, dt)
        self.pose_filter = PoseKalman(s.translation_process_noise, s.translation_measurement_noise,
                                      s.rotation_process_noise, s.rotation_measurement_noise, dt)
        self.contour = JawContour.from_rig(rig) if s.jaw_mode == "contour" else None
        self.base_weights = np.ones(68)
        if s.jaw_mode != "fixed":
            self.base_weights[JAW_LANDMARKS] = s.jaw_weight
        self._pnp_mask = np.ones(68, bool)
        if s.jaw_mode == "downweight":
            self._pnp_mask[JAW_LANDMARKS] = False
        self._measured: list[tuple[int, float, float]] | None = None   # this frame's (step's ``measured``)
        self.reset()

    def reset(self) -> None:
        """Forget everything learned from past frames (filters, pose, weights)."""
        self.landmark_filter.reset()
        self.pose_filter.reset()
        self.weights_ = np.zeros(self.rig.n_shapes)
        self.rvec_: np.ndarray | None = None
        self.tvec_: np.ndarray | None = None
        self.n_lost_ = 0
        self.landmark_vertices_ = np.array(self.rig.landmark_vertices)
        self.noise_estimate_ = float("nan")
        self.landmark_filter.measurement_noise = self.settings.landmark_measurement_noise
        self._basis_cache: tuple | None = None
        self._last_prior_energy = float("nan")

    def _basis(self) -> tuple[np.ndarray, np.ndarray, LandmarkBasis]:
        """(neutral (68, 3), deltas (N, 68, 3)) float64 of the current landmark vertices + planar basis."""
        idx = self.landmark_vertices_
        if self._basis_cache is None or not np.array_equal(self._basis_cache[0], idx):
            neutral = self.rig.neutral[idx].astype(np.float64) + self.landmark_offsets
            deltas = self.rig.deltas[:, idx].astype(np.float64)
            self._basis_cache = (idx.copy(), neutral, deltas, LandmarkBasis(neutral, deltas))
        return self._basis_cache[1:]

    # ------------------------------------------------------------------ per frame
    def step(self, landmarks: np.ndarray | None, time: float | None = None,
             measured: list[tuple[int, float, float]] | None = None) -> FrameResult:
        """Solve one frame. ``landmarks`` (68, 2) pixels, or None / containing NaN for a lost frame;
        ``measured``: ``[(shape column, weight, scale)]`` measured by other means for this frame
        (the detector's own scores, :func:`solver.tracking.network.network_targets`), added to the
        fit with scale × ``settings.network_weight``."""
        self._measured = measured
        pts = None if landmarks is None else np.asarray(landmarks, dtype=np.float64)
        if pts is not None and pts.shape != (68, 2):
            raise FacecapError(f"landmarks must have shape (68, 2), got {pts.shape}")
        if pts is None or not np.abs(pts).max() <= MAX_ABS_PX:  # NaN, inf or absurd: no face
            return self._lost(time)
        if self.n_lost_ > self.settings.max_lost_frames:
            self.reset()
        self.n_lost_ = 0
        self._began = False  # the prior's begin_frame is called once per frame, before the first fit
        s = self.settings
        pts = self.camera.undistort_points(pts)
        filtered = self.landmark_filter.update(pts, time) if s.smooth_landmarks else pts
        if not (np.isfinite(pts).all() and np.isfinite(filtered).all()):
            self.landmark_filter.reset()  # pose and fit never see NaN/inf: the frame is lost
            return self._lost(time, consume=False)
        recovered = self.rvec_ is None
        solved = self._solve_frame(filtered, acquire=recovered)
        if solved is None:
            return self._lost(time, consume=False)
        if self.rvec_ is not None and not solved[4] <= s.recover_threshold_px:
            prior_energy = self._last_prior_energy
            retry = self._solve_frame(filtered, acquire=True)  # tracking slipped: RANSAC PnP again
            if retry is not None and (retry[4] < solved[4] or not np.isfinite(solved[4])):
                solved, recovered = retry, True
            else:
                self._last_prior_energy = prior_energy
        if not np.isfinite(solved[4]):
            return self._lost(time, consume=False)
        rvec, tvec, alpha, n_inl, _err, weights, self._last_projected = solved
        q = rvec_to_quat(rvec)
        if s.smooth_pose:
            q, tvec = self.pose_filter.update(q, tvec, time)
            rvec = quat_to_rvec(q)
        if s.smooth_pose and (not s.joint_refine or s.refit_after_smoothing):
            alpha = self._fit(filtered, rvec, tvec, alpha, weights)
        self.rvec_, self.tvec_, self.weights_ = rvec, np.asarray(tvec, dtype=np.float64), alpha
        result = self._result(pts, filtered, q, time, n_inl, weights)
        result.recovered = recovered
        return result

    def _frame_error(self, pts: np.ndarray) -> float:
        return float(np.linalg.norm(self._last_projected - pts, axis=1).mean())

    def _solve_frame(self, filtered: np.ndarray, acquire: bool):
        """Pose and weights for one frame before pose smoothing → (rvec, tvec, α, n_inliers, error,
        landmark weights, projected landmarks), or None when PnP fails on acquisition."""
        s = self.settings
        alpha, rvec, tvec = self.weights_, self.rvec_, self.tvec_
        if acquire:
            alpha = np.zeros(self.rig.n_shapes) if rvec is None else alpha
        weights, n_inl = self.base_weights, 0
        passes = s.first_frame_passes if self.rvec_ is None else 1
        for k in range(passes):
            self._update_contour(filtered, alpha, rvec, tvec)
            if not acquire and not s.pnp_ransac and not s.warm_pnp and s.joint_refine:
                break  # the joint refinement starts from the previous pose
            pose = self._pnp(filtered, alpha, None if acquire and k == 0 else rvec,
                             None if acquire and k == 0 else tvec, ransac=acquire or s.pnp_ransac)
            if pose is None:
                if rvec is None:
                    return None
            else:
                rvec, tvec, inliers = pose
                n_inl = int(inliers.sum())
                if s.reject_outliers and n_inl >= s.min_inlier_fraction * 68:
                    weights = np.where(inliers, self.base_weights, 0.0)
            if k < passes - 1:  # alternate on acquisition: a better shape gives a better pose
                alpha = self._fit(filtered, rvec, tvec, alpha, weights)
        if s.joint_refine:
            rvec, tvec, alpha = self._fit_joint(filtered, rvec, tvec, alpha, weights)
            for _ in range(s.contour_passes - 1 if self.contour is not None else 0):
                self._update_contour(filtered, alpha, rvec, tvec)  # silhouette of the new solution
                rvec, tvec, alpha = self._fit_joint(filtered, rvec, tvec, alpha, weights)
        else:
            alpha = self._fit(filtered, rvec, tvec, alpha, weights)
        return rvec, tvec, alpha, n_inl, self._frame_error(filtered), weights, self._last_projected

    def _update_contour(self, pts, alpha, rvec, tvec) -> None:
        """Jaw "contour" mode: move the jaw landmarks to the current silhouette vertices."""
        if self.contour is None or rvec is None:
            return
        c = self.contour
        slots = c.select_slots(self.rig, alpha, rvec, tvec, self.camera.K)
        new_idx = c.all_[slots]
        jaw = c.landmark_ids
        if np.array_equal(new_idx, self.landmark_vertices_[jaw]):
            return
        neutral, deltas, _ = self._basis()
        neutral, deltas = neutral.copy(), deltas.copy()
        neutral[jaw], deltas[:, jaw] = c.neutral_[slots] + self.landmark_offsets[jaw], c.deltas_[:, slots]
        self.landmark_vertices_ = self.landmark_vertices_.copy()
        self.landmark_vertices_[jaw] = new_idx
        self._basis_cache = (self.landmark_vertices_.copy(), neutral, deltas, LandmarkBasis(neutral, deltas))

    def _pnp(self, pts, alpha, rvec0, tvec0, ransac: bool):
        """PnP against the current shape's landmark vertices → (rvec, tvec, inlier mask (68,)) or None."""
        s = self.settings
        neutral, deltas, _ = self._basis()
        obj = neutral + np.tensordot(alpha, deltas, axes=1)
        use = np.flatnonzero(self._pnp_mask)
        pose = solve_pnp(obj[use], pts[use], self.camera, rvec0, tvec0, ransac=ransac,
                         threshold_px=s.ransac_threshold_px, iterations=s.ransac_iterations,
                         refine=not s.joint_refine, dist=np.zeros(0))
        if not pose.ok and ransac:  # too few inliers (e.g. a strong expression vs the neutral): plain LM
            pose = solve_pnp(obj[use], pts[use], self.camera, rvec0, tvec0, ransac=False, dist=np.zeros(0))
        elif ransac and not s.joint_refine and not s.reject_outliers:
            # The fits use every landmark, so refine on every landmark too: an LM refinement on
            # RANSAC's inlier set alone changes pose (weights up to 0.02) whenever a landmark near
            # the threshold flips in or out, even for inputs 1e-4 px apart.
            inliers = pose.inliers
            pose = solve_pnp(obj[use], pts[use], self.camera, pose.rvec, pose.tvec, ransac=False,
                             dist=np.zeros(0))
            pose.inliers = inliers
        if not pose.ok:
            return None
        inliers = np.zeros(68, bool)
        inliers[use[pose.inliers]] = True
        inliers[~self._pnp_mask] = True  # not tested by PnP: keep
        return pose.rvec, pose.tvec, inliers

    def _frame_prior(self, pts=None, rvec=None, tvec=None):
        """The frame's prior term: the prior (its temporal term told the previous weights, scaled by
        ``prior_scale``), plus, as one :class:`~solver.tracking.lids.MeasuredTerm`, the frame's
        measured shapes (:meth:`step`'s ``measured``) when ``network_weight`` > 0 and the lids'
        blink measurement (:mod:`solver.tracking.lids`) when the rest is calibrated and
        ``lid_weight`` > 0."""
        s = self.settings
        targets = ([(c, t, k * s.network_weight) for c, t, k in self._measured]
                   if self._measured and s.network_weight > 0 else [])
        if self._blink_columns is not None and pts is not None and rvec is not None:
            neutral, deltas, _ = self._basis()
            targets += [(c, t, s.lid_weight) for c, t in
                        lid_targets(neutral, deltas, self._blink_columns, pts, rvec, tvec, self.camera.K,
                                    self.lid_closed, self._wide_columns)]
        prior = self._prior_term()
        return MeasuredTerm(targets, 1.0, prior) if targets else prior

    def _prior_term(self):
        prior = self.prior
        if prior is not None:
            if hasattr(prior, "begin_frame") and not self._began:
                # the previous frame's weights; None on the first frame after a (re)start
                # (None also when the temporal term is off: the term then adds nothing)
                prior.begin_frame(None if self.rvec_ is None or not self.settings.temporal_term
                                  else self.weights_.copy())
                self._began = True
            if self.settings.prior_scale != 1.0:
                prior = _ScaledPrior(prior, self.settings.prior_scale)
        return prior

    @staticmethod
    def _fit_weights_arg(weights: np.ndarray):
        """None when every landmark has weight 1 (the fits then skip the weighting)."""
        return None if weights.min() == 1.0 and weights.max() == 1.0 else weights

    def _fit(self, pts, rvec, tvec, alpha0, weights) -> np.ndarray:
        s = self.settings
        weights = self._fit_weights_arg(weights)
        _, _, basis = self._basis()
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
        res = fit_weights(None, None, pts, R, tvec, self.camera.K, alpha0, self._frame_prior(pts, rvec, tvec),
                          weights, max_iter=s.fit_iterations, tol=s.fit_tol, damping=s.damping, basis=basis)
        self._last_projected = res.projected
        self._last_prior_energy = res.prior_energy
        return res.alpha

    def _fit_joint(self, pts, rvec, tvec, alpha0, weights):
        s = self.settings
        weights = self._fit_weights_arg(weights)
        _, _, basis = self._basis()
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
        res, R, t = fit_pose_and_weights(None, None, pts, R, tvec, self.camera.K, alpha0,
                                         self._frame_prior(pts, rvec, tvec), weights, max_iter=s.fit_iterations,
                                         tol=s.fit_tol, damping=s.damping, basis=basis)
        self._last_projected = res.projected
        self._last_prior_energy = res.prior_energy
        return cv2.Rodrigues(R)[0].ravel(), t, res.alpha

    def _adapt_noise(self, err: np.ndarray) -> None:
        """``adaptive_landmark_noise``: the landmark filter's measurement noise follows the measured one.

        For 2D Gaussian noise of σ per coordinate the mean landmark distance is σ·√(π/2); a running
        median-like average (exponential, robust to outlier frames by clipping) of the per-frame
        mean reprojection error of the raw landmarks therefore estimates σ.
        """
        s = self.settings
        sigma = float(np.mean(err)) / np.sqrt(np.pi / 2)
        est = self.noise_estimate_
        est = sigma if not np.isfinite(est) else est + s.noise_adapt_rate * (min(sigma, 2 * est) - est)
        self.noise_estimate_ = est
        self.landmark_filter.measurement_noise = float(np.clip(est, s.noise_min_px, s.noise_max_px))

    def _result(self, pts, filtered, q, time, n_inl, weights) -> FrameResult:
        proj = self._last_projected
        err = np.linalg.norm(proj - pts, axis=1)[weights > 0]
        if self.settings.adaptive_landmark_noise and len(err):
            self._adapt_noise(err)
        logp = float("nan")
        if self.prior is not None and hasattr(self.prior, "log_density"):
            logp = float(self.prior.log_density(self.weights_))
        return FrameResult(False, self.rvec_.copy(), self.tvec_.copy(), np.asarray(q, dtype=np.float64),
                           self.weights_.copy(), float(err.mean()), logp, filtered.copy(), proj.copy(),
                           float("nan") if time is None else float(time), n_inl,
                           float(err.max()) if len(err) else float("nan"),
                           float(self._last_prior_energy))

    def _lost(self, time: float | None, consume: bool = True) -> FrameResult:
        """A frame without a face: filters predict, weights hold; reset after a long loss."""
        if consume:
            self.n_lost_ += 1
        nan3 = np.full(3, np.nan)
        pred = self.landmark_filter.predict(time) if self.landmark_filter.initialized else np.full((68, 2), np.nan)
        if self.pose_filter.initialized:
            q, t = self.pose_filter.predict(time)
            rvec = quat_to_rvec(q)
        elif self.rvec_ is not None:
            rvec, t, q = self.rvec_, self.tvec_, rvec_to_quat(self.rvec_)
        else:
            rvec, t, q = nan3, nan3, np.full(4, np.nan)
        return FrameResult(True, np.array(rvec, dtype=np.float64), np.array(t, dtype=np.float64),
                           np.array(q, dtype=np.float64), self.weights_.copy(), float("nan"), float("nan"),
                           pred, np.full((68, 2), np.nan), float("nan") if time is None else float(time), 0)


def solve_sequence(rig: Rig, camera: Camera, landmark_frames: Iterable, prior=None,
                   settings: TrackerSettings | None = None, times: Iterable[float] | None = None
                   ) -> list[FrameResult]:
    """Run a fresh :class:`FaceTracker` over frames of landmarks ((68, 2) arrays; None or NaN = lost)."""
    tracker = FaceTracker(rig, camera, prior, settings)
    frames = list(landmark_frames)
    ts = [None] * len(frames) if times is None else list(times)
    if len(ts) != len(frames):
        raise FacecapError(f"{len(ts)} times for {len(frames)} landmark frames")
    return [tracker.step(f, t) for f, t in zip(frames, ts)]
