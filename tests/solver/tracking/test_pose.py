"""PnP: exact recovery, outlier rejection, warm start, yaw/pitch/roll."""

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera
from solver.tracking.pose import project, solve_pnp
from solver.geometry.rotations import rvec_to_ypr

CAM = Camera(800, 800, 319.5, 239.5, 640, 480)
FRONTAL = np.diag([1.0, -1.0, -1.0])


def face_points(seed=0, n=68):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 1, (n, 3)) * [6.0, 7.0, 3.0] + [0, 0, 8.0]


def head_pose(yaw=0.2, pitch=-0.1, roll=0.05):
    H = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0] @ cv2.Rodrigues(np.array([pitch, 0.0, 0.0]))[0] \
        @ cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
    return cv2.Rodrigues(FRONTAL @ H)[0].ravel()


@pytest.mark.parametrize("ransac", [True, False])
def test_exact_recovery_zero_noise(ransac):
    X = face_points()
    rvec, tvec = head_pose(), np.array([1.5, -2.0, 55.0])
    uv = project(X, rvec, tvec, CAM.K)
    est = solve_pnp(X, uv, CAM, ransac=ransac)
    assert est.ok
    np.testing.assert_allclose(est.rvec, rvec, atol=1e-7)
    np.testing.assert_allclose(est.tvec, tvec, atol=1e-5)


def test_ransac_ignores_gross_outliers():
    X = face_points(1)
    rvec, tvec = head_pose(-0.3, 0.1, 0.0), np.array([0.0, 1.0, 50.0])
    uv = project(X, rvec, tvec, CAM.K)
    uv[:5] += 60.0
    est = solve_pnp(X, uv, CAM, ransac=True, threshold_px=4.0)
    assert est.ok and not np.isin(np.arange(5), est.inliers).any()
    np.testing.assert_allclose(est.tvec, tvec, atol=1e-4)


def test_warm_start_iterative():
    X = face_points(2)
    rvec, tvec = head_pose(0.1, 0.0, 0.0), np.array([0.0, 0.0, 60.0])
    uv = project(X, rvec, tvec, CAM.K)
    est = solve_pnp(X, uv, CAM, rvec + 0.05, tvec + 1.0, ransac=False, refine=False)
    np.testing.assert_allclose(est.rvec, rvec, atol=1e-6)


def test_distortion_is_used():
    cam = Camera(800, 800, 319.5, 239.5, 640, 480, [-0.15, 0.02, 0, 0, 0])
    X = face_points(3)
    rvec, tvec = head_pose(), np.array([2.0, 0.0, 45.0])
    uv, _ = cv2.projectPoints(X, rvec, tvec, cam.K, cam.dist)
    est = solve_pnp(X, uv.reshape(-1, 2), cam)
    np.testing.assert_allclose(est.tvec, tvec, atol=1e-4)


def test_yaw_pitch_roll_of_head_pose():
    np.testing.assert_allclose(rvec_to_ypr(head_pose(0.3, -0.2, 0.1)), [0.3, -0.2, 0.1], atol=1e-9)
    np.testing.assert_allclose(rvec_to_ypr(cv2.Rodrigues(FRONTAL)[0]), [0, 0, 0], atol=1e-9)
