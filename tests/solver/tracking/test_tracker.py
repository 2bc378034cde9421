"""FaceTracker: exact tracking, lost frames, prior hooks, jaw-line handling."""

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera
from solver.errors import FacecapError
from solver.prior.terms import RidgePrior
from solver.tracking.pose import project
from solver.rig import Rig
from solver.tracking.tracker import FaceTracker, JawContour, TrackerSettings, solve_sequence

CAM = Camera(800, 800, 319.5, 239.5, 640, 480)
FRONTAL = np.diag([1.0, -1.0, -1.0])
EXACT = TrackerSettings(smooth_landmarks=False, smooth_pose=False, fit_tol=0, fit_iterations=20)


def synthetic_rig(n_shapes=8, n_vertices=120, seed=0) -> Rig:
    rng = np.random.default_rng(seed)
    neutral = rng.normal(0, 1, (n_vertices, 3)) * [6, 7, 3] + [0, 0, 8]
    deltas = rng.normal(0, 0.7, (n_shapes, n_vertices, 3))
    return Rig(neutral, deltas, [f"shape{i}" for i in range(n_shapes)], np.arange(68) * 1 + 10)


def sequence(rig, T=40, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    W = np.clip(0.5 + 0.5 * np.sin(t[:, None] * rng.uniform(1, 4, rig.n_shapes) + rng.uniform(0, 6, rig.n_shapes)), 0, 1)
    poses, frames = [], []
    for k in range(T):
        rvec = cv2.Rodrigues(cv2.Rodrigues(np.array([0.1 * np.sin(t[k]), 0.3 * np.sin(2 * t[k]), 0.05]))[0] @ FRONTAL)[0].ravel()
        tvec = np.array([2 * np.sin(t[k]), 1.0, 55.0 + 3 * np.sin(0.5 * t[k])])
        X = rig.shape(W[k])[rig.landmark_vertices]
        frames.append(project(X, rvec, tvec, CAM.K))
        poses.append((rvec, tvec))
    return W, poses, frames, t


def test_exact_tracking_zero_noise():
    rig = synthetic_rig()
    W, poses, frames, t = sequence(rig)
    results = solve_sequence(rig, CAM, frames, settings=EXACT, times=t)
    for res, w, (rvec, tvec) in zip(results, W, poses):
        assert not res.lost
        np.testing.assert_allclose(res.weights, w, atol=1e-5)
        np.testing.assert_allclose(res.tvec, tvec, atol=1e-4)
        np.testing.assert_allclose(res.rvec, rvec, atol=1e-6)
        assert res.reprojection_error_px < 1e-4
        assert abs(np.linalg.norm(res.quaternion) - 1) < 1e-12


def test_default_settings_track_noisy_landmarks():
    rig = synthetic_rig(seed=2)
    W, poses, frames, t = sequence(rig, T=60, seed=3)
    rng = np.random.default_rng(4)
    noisy = [f + rng.normal(0, 1.0, f.shape) for f in frames]
    results = solve_sequence(rig, CAM, noisy, prior=RidgePrior(5.0), times=t)
    werr = np.array([np.abs(r.weights - w).mean() for r, w in zip(results, W)])
    terr = np.array([np.linalg.norm(r.tvec - p[1]) for r, p in zip(results, poses)])
    assert werr[10:].mean() < 0.1
    assert terr[10:].mean() < 1.0
    assert all(0.3 < r.reprojection_error_px < 3.0 for r in results[10:])
    assert np.all([(r.weights >= 0).all() and (r.weights <= 1).all() for r in results])


def test_lost_frames_are_flagged_and_tracking_resumes():
    rig = synthetic_rig()
    W, poses, frames, t = sequence(rig)
    tracker = FaceTracker(rig, CAM, settings=TrackerSettings(max_lost_frames=5))
    lost0 = tracker.step(None)  # before any face
    assert lost0.lost and np.isnan(lost0.tvec).all()
    for k in range(10):
        tracker.step(frames[k], t[k])
    nan_frame = frames[10].copy()
    nan_frame[3, 0] = np.nan
    r1 = tracker.step(nan_frame, t[10])
    r2 = tracker.step(None, t[11])
    assert r1.lost and r2.lost and np.isnan(r2.reprojection_error_px)
    assert np.isfinite(r2.tvec).all() and abs(r2.tvec[2] - poses[11][1][2]) < 2.0  # predicted pose
    np.testing.assert_allclose(r2.weights, tracker.weights_)  # weights held
    back = tracker.step(frames[12], t[12])
    assert not back.lost and back.reprojection_error_px < 1.0
    for k in range(13, 20):  # a long loss resets the filters
        tracker.step(None, t[k])
    assert tracker.n_lost_ == 7
    res = tracker.step(frames[20], t[20])
    assert not res.lost and tracker.n_lost_ == 0
    np.testing.assert_allclose(res.tvec, poses[20][1], atol=0.5)


def test_bad_landmark_shape_is_an_error():
    tracker = FaceTracker(synthetic_rig(), CAM)
    with pytest.raises(FacecapError, match="68, 2"):
        tracker.step(np.zeros((67, 2)))


class RecordingPrior(RidgePrior):
    def __init__(self):
        super().__init__(1.0)
        self.calls = []

    def begin_frame(self, previous_alpha):
        self.calls.append(None if previous_alpha is None else previous_alpha.copy())


def test_prior_hooks_called_once_per_frame_with_previous_weights():
    rig = synthetic_rig()
    W, poses, frames, t = sequence(rig, T=5)
    prior = RecordingPrior()
    tracker = FaceTracker(rig, CAM, prior)
    out = []
    for f in frames:
        out.append(tracker.step(f).weights)
    assert len(prior.calls) == 5
    assert prior.calls[0] is None  # no previous frame
    for k in range(1, 5):
        np.testing.assert_allclose(prior.calls[k], out[k - 1])
    assert np.isfinite(tracker.step(frames[0]).prior_log_density)


def test_prior_scale_strengthens_the_prior():
    rig = synthetic_rig()
    W, poses, frames, t = sequence(rig, T=3)
    weak = solve_sequence(rig, CAM, frames, RidgePrior(1.0), TrackerSettings())[-1].weights
    strong = solve_sequence(rig, CAM, frames, RidgePrior(1.0), TrackerSettings(prior_scale=1e6))[-1].weights
    assert np.abs(strong).sum() < 0.1 * np.abs(weak).sum()


def test_invalid_jaw_mode():
    with pytest.raises(FacecapError, match="jaw_mode"):
        TrackerSettings(jaw_mode="nope")


@pytest.mark.slow
def test_ict_tracking_and_jaw_contour(ict_rig):
    rig = ict_rig
    contour = JawContour.from_rig(rig)
    assert len(contour.candidates) == 17 and all(len(c) >= 5 for c in contour.candidates)
    # frontal neutral: the silhouette vertices are close to the annotated jaw vertices
    rvec, tvec = cv2.Rodrigues(FRONTAL)[0].ravel(), np.array([0.0, 0.0, 55.0])
    sel = contour.select(rig, np.zeros(rig.n_shapes), rvec, tvec, CAM.K)
    d = np.linalg.norm(rig.neutral[sel] - rig.neutral[rig.landmark_vertices[:17]], axis=1)
    assert np.median(d) < 1.0
    # turning the head moves the silhouette points on the cheek: different vertices are picked
    yawed = cv2.Rodrigues(cv2.Rodrigues(np.array([0.0, 0.5, 0.0]))[0] @ FRONTAL)[0].ravel()
    sel2 = contour.select(rig, np.zeros(rig.n_shapes), yawed, tvec, CAM.K)
    assert (sel2[:8] != sel[:8]).sum() >= 4
    # the tracker runs in every jaw mode on ICT landmarks and fixed mode is exact
    W = np.zeros(rig.n_shapes)
    W[rig.names.index("jawOpen")] = 0.4
    uv = project(rig.shape(W)[rig.landmark_vertices], rvec, tvec, CAM.K)
    res = solve_sequence(rig, CAM, [uv] * 3, settings=EXACT)[-1]
    assert res.reprojection_error_px < 1e-3
    for mode in ("downweight", "contour"):
        res = solve_sequence(rig, CAM, [uv] * 3, settings=TrackerSettings(jaw_mode=mode))[-1]
        assert not res.lost and res.reprojection_error_px < 2.0


@pytest.mark.parametrize("options", [dict(pnp_ransac=True), dict(warm_pnp=True), dict(joint_refine=False)])
def test_pnp_variants_track(options):
    rig = synthetic_rig(seed=5)
    W, poses, frames, t = sequence(rig, T=20, seed=6)
    settings = TrackerSettings(smooth_landmarks=False, smooth_pose=False, **options)
    results = solve_sequence(rig, CAM, frames, settings=settings, times=t)
    tol = 1e-3 if options.get("joint_refine", True) else 0.5  # without joint refinement: 1-frame lag
    assert max(np.abs(r.tvec - p[1]).max() for r, p in zip(results[1:], poses[1:])) < tol * 10
    assert max(r.reprojection_error_px for r in results[1:]) < tol * 5


def _jump_result(recover_threshold_px: float):
    rig = synthetic_rig(seed=7)
    W, poses, frames, t = sequence(rig, T=10, seed=8)
    tracker = FaceTracker(rig, CAM, settings=TrackerSettings(smooth_landmarks=False, smooth_pose=False,
                                                             recover_threshold_px=recover_threshold_px))
    for f in frames:
        tracker.step(f)
    # the head rolls by ~170° between two frames: the warm start is far off
    rvec = cv2.Rodrigues(cv2.Rodrigues(np.array([0.0, 0.0, 3.0]))[0] @ FRONTAL)[0].ravel()
    tvec = np.array([10.0, 5.0, 40.0])
    uv = project(rig.shape(W[-1])[rig.landmark_vertices], rvec, tvec, CAM.K)
    return tracker.step(uv), tvec


def test_recovers_from_a_sudden_pose_jump():
    res, tvec = _jump_result(12.0)
    assert not res.lost and res.reprojection_error_px < 0.01
    np.testing.assert_allclose(res.tvec, tvec, atol=0.01)
    stuck, _ = _jump_result(np.inf)  # without the RANSAC recovery the warm start stays stuck
    assert stuck.reprojection_error_px > 5.0


def test_strong_expression_on_first_frame():
    """RANSAC against the neutral finds too few inliers: plain LM PnP + alternation still converge."""
    rig = synthetic_rig(seed=7)
    W, poses, frames, t = sequence(rig, T=3, seed=8)
    res = solve_sequence(rig, CAM, frames[:1], settings=TrackerSettings(smooth_landmarks=False, smooth_pose=False))[0]
    assert not res.lost and res.reprojection_error_px < 1e-3


def test_adaptive_landmark_noise_estimates_sigma():
    rig = synthetic_rig(seed=9)
    W, poses, frames, t = sequence(rig, T=80, seed=10)
    rng = np.random.default_rng(11)
    tracker = FaceTracker(rig, CAM, RidgePrior(1.0), TrackerSettings(adaptive_landmark_noise=True))
    for f, tk in zip(frames, t):
        tracker.step(f + rng.normal(0, 3.0, f.shape), tk)
    assert 2.0 < tracker.noise_estimate_ < 3.6
    assert tracker.landmark_filter.measurement_noise == pytest.approx(tracker.noise_estimate_)
    tracker.reset()
    assert tracker.landmark_filter.measurement_noise == TrackerSettings().landmark_measurement_noise


@pytest.mark.parametrize("options", [{}, dict(joint_refine=False), dict(pnp_ransac=True)])
def test_weights_are_continuous_in_the_landmarks(options):
    """A 1e-4 px change of the landmarks must not make the solve take a different path.

    Before: the fits' relative-energy stop made the weights jump by up to 6.7e-4 here (default
    settings), and without joint refinement the acquisition's LM refinement on RANSAC's inlier
    set jumped by 0.02 whenever a landmark crossed the threshold. Converging on the step size
    bounds the jump by about twice ``fit_tol`` (1e-4)."""
    settings = TrackerSettings(**options)
    worst = 0.0
    for seed in range(8):
        rig = synthetic_rig(n_shapes=6, seed=seed)
        W, poses, frames, t = sequence(rig, T=12, seed=seed + 1)
        rng = np.random.default_rng(seed)
        noisy = [f + rng.normal(0, 3.0, f.shape) for f in frames]
        moved = [f + rng.uniform(-1e-4, 1e-4, f.shape) for f in noisy]
        a = solve_sequence(rig, CAM, noisy, RidgePrior(1.0), settings, times=t)
        b = solve_sequence(rig, CAM, moved, RidgePrior(1.0), settings, times=t)
        worst = max(worst, max(np.abs(x.weights - y.weights).max() for x, y in zip(a, b)))
    assert worst < 2e-4

