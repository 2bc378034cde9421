"""Kalman filters: ramp lag, noise reduction, quaternion sign continuity, lost frames."""

import numpy as np

from solver.tracking.kalman import LandmarkKalman, PoseKalman, PolyKalman
from solver.geometry.rotations import quat_to_matrix, quat_to_rvec, rvec_to_quat


def _lag_frames(true: np.ndarray, est: np.ndarray, slope: float, start: int) -> float:
    return float(np.max((true[start:] - est[start:]) / slope))


def test_landmark_kalman_ramp_lag_at_most_one_frame():
    T, start, slope = 120, 30, 4.0
    k = np.arange(T)
    true = np.where(k < start, 0.0, (k - start) * slope)
    kf = LandmarkKalman()
    est = np.array([kf.update(np.full((68, 2), v))[0, 0] for v in true])
    assert _lag_frames(true, est, slope, start) <= 1.0
    assert abs(true[-1] - est[-1]) < 0.05 * slope  # settled: no steady-state lag on a ramp


def test_landmark_kalman_reduces_noise_on_constant():
    rng = np.random.default_rng(0)
    kf = LandmarkKalman()
    z = 100.0 + rng.normal(0, 1.5, (300, 68, 2))
    est = np.array([kf.update(frame) for frame in z])
    assert est[50:].std() < 0.8 * z[50:].std()
    assert abs(est[50:].mean() - 100.0) < 0.1


def test_shared_covariance_matches_scalar_filter():
    rng = np.random.default_rng(1)
    z = rng.normal(0, 1, (40, 3))
    many = PolyKalman(3, 2, 10.0, 0.5)
    singles = [PolyKalman(1, 2, 10.0, 0.5) for _ in range(3)]
    for row in z:
        out = many.update(row)
        ref = [f.update(row[i:i + 1])[0] for i, f in enumerate(singles)]
        np.testing.assert_allclose(out, ref)


def test_lost_frames_predict_along_motion():
    kf = LandmarkKalman()
    for k in range(40):
        kf.update(np.full((68, 2), 2.0 * k))
    pred = [kf.predict()[0, 0] for _ in range(3)]
    np.testing.assert_allclose(pred, [80.0, 82.0, 84.0], atol=0.3)
    # the next observation is fused normally afterwards
    assert abs(kf.update(np.full((68, 2), 86.0))[0, 0] - 86.0) < 0.5


def test_time_stamps_set_the_step():
    kf = PolyKalman(1, 1, 1e-6, 0.01)
    for k in range(20):
        kf.update([3.0 * k * 0.1], time=k * 0.1)
    assert abs(kf.predict(time=2.5)[0] - 7.5) < 0.05  # 0.6 s later at 3 units/s


def test_quaternion_conversions_roundtrip():
    rng = np.random.default_rng(2)
    for _ in range(20):
        r = rng.normal(0, 1, 3)
        r *= min(1.0, 3.0 / np.linalg.norm(r))
        np.testing.assert_allclose(quat_to_rvec(rvec_to_quat(r)), r, atol=1e-9)
        import cv2

        np.testing.assert_allclose(quat_to_matrix(rvec_to_quat(r)), cv2.Rodrigues(r)[0], atol=1e-9)


def test_pose_kalman_quaternion_continuity_across_sign_flip():
    kf = PoseKalman()
    out = []
    for k in range(60):
        q = rvec_to_quat(np.array([0.0, 0.01 * k, 0.0]))
        if k % 2:
            q = -q  # same rotation, other sign
        qf, _ = kf.update(q, np.array([0.0, 0.0, 50.0]))
        out.append(qf)
    out = np.array(out)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0.999)  # no jumps between hemispheres
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_rvec(out[-1]), [0, 0.59, 0], atol=0.01)


def test_pose_kalman_predicts_on_lost_frames():
    kf = PoseKalman()
    for k in range(30):
        kf.update(rvec_to_quat([0, 0.02 * k, 0]), np.array([0.1 * k, 0, 50]))
    q, t = kf.predict()
    assert abs(t[0] - 3.0) < 0.05
    assert abs(quat_to_rvec(q)[1] - 0.6) < 0.01
    assert abs(np.linalg.norm(q) - 1) < 1e-12


# ------------------------------------------------------------------ fixed-interval (RTS) smoothing
def test_rts_matches_a_brute_force_gaussian_posterior():
    """The RTS output is the posterior mean of the same linear-Gaussian model, computed densely."""
    from solver.tracking.kalman import _process_noise, _transition, rts_smooth

    rng = np.random.default_rng(1)
    T, dt, q, r = 25, 1 / 30, 2e3, 0.7
    z = np.cumsum(rng.normal(0, 1, T))[:, None]
    out = rts_smooth(z, np.arange(T) * dt, order=2, process_noise=q, measurement_noise=r, dt=dt)
    # dense information form: the filter's init (mean [z0, 0, 0], covariance P0), the motion
    # model between frames, an observation of the position on every later frame
    n = 3
    F, Q = _transition(2, dt), _process_noise(2, dt, q)
    Qi = np.linalg.inv(Q)
    A = np.zeros((T * n, T * n))
    b = np.zeros(T * n)
    P0i = np.linalg.inv(np.diag([r ** 2, (r / dt * 10) ** 2, (r / dt ** 2 * 10) ** 2]))
    A[:n, :n] += P0i
    b[:n] += P0i @ np.array([z[0, 0], 0.0, 0.0])
    for k in range(1, T):
        A[k * n, k * n] += 1 / r ** 2
        b[k * n] += z[k, 0] / r ** 2
        G = np.hstack([-F, np.eye(n)])
        idx = np.arange((k - 1) * n, (k + 1) * n)
        A[np.ix_(idx, idx)] += G.T @ Qi @ G
    x = np.linalg.solve(A, b)
    np.testing.assert_allclose(out[:, 0], x[::n], atol=1e-6)


def test_rts_has_no_lag_where_the_causal_filter_has():
    from solver.tracking.kalman import rts_smooth

    t = np.arange(60) / 30
    ramp = np.clip((t - 1.0) * 30, 0, 10)[:, None]          # starts at rest, 10 px in 1/3 s
    causal = LandmarkKalman(1)
    c = np.array([causal.update(np.array([[v[0], 0.0]]))[0, 0] for v in ramp])
    s = rts_smooth(np.column_stack([ramp, np.zeros_like(ramp)]), t, process_noise=5e4)[:, 0]
    mid = int(np.argmin(np.abs(ramp[:, 0] - 5)))
    assert abs(s[mid] - 5) < abs(c[mid] - 5)
    assert abs(s[mid] - 5) < 0.6


def test_rts_bridges_lost_rows_and_keeps_leading_nan():
    from solver.tracking.kalman import rts_smooth

    z = np.arange(20, dtype=float)[:, None] * np.ones((1, 4))
    z[:3] = np.nan
    z[10:12] = np.nan
    out = rts_smooth(z, np.arange(20) / 30)
    assert np.isnan(out[:3]).all()
    np.testing.assert_allclose(out[10:12, 0], [10, 11], atol=0.3)


def test_rts_pose_handles_the_quaternion_double_cover():
    from solver.tracking.kalman import rts_smooth_pose

    q = np.tile([1.0, 0.0, 0.0, 0.0], (12, 1))
    q[::2] *= -1                                             # same rotation, alternating sign
    qs, ts = rts_smooth_pose(q, np.zeros((12, 3)), np.arange(12) / 30)
    np.testing.assert_allclose(np.abs(qs[:, 0]), 1.0, atol=1e-9)
    np.testing.assert_allclose(ts, 0.0, atol=1e-12)
