"""Camera intrinsics: JSON round trip, guess, checkerboard calibration on rendered boards."""

import json

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera, calibrate_checkerboard, load_camera
from solver.errors import FacecapError, InputFileError

K_TRUE = np.array([[700.0, 0, 322.0], [0, 700.0, 236.0], [0, 0, 1]])


def render_board(rvec, tvec, pattern=(9, 6), square=2.5, size=(640, 480), K=K_TRUE) -> np.ndarray:
    """A grey image of a checkerboard (pattern = inner corners) seen through the pinhole K."""
    cols, rows = pattern
    img = np.full((size[1], size[0]), 90, np.uint8)
    # white card with a one-square margin, then the black squares
    card = np.array([[-1, -1, 0], [cols + 1, -1, 0], [cols + 1, rows + 1, 0], [-1, rows + 1, 0]], float) * square
    pts, _ = cv2.projectPoints(card, rvec, tvec, K, None)
    cv2.fillConvexPoly(img, np.round(pts.reshape(-1, 2) * 16).astype(np.int32), 255, cv2.LINE_AA, 4)
    for i in range(cols + 1):
        for j in range(rows + 1):
            if (i + j) % 2:
                continue
            sq = np.array([[i, j, 0], [i + 1, j, 0], [i + 1, j + 1, 0], [i, j + 1, 0]], float) - [1, 1, 0]
            p, _ = cv2.projectPoints(sq * square, rvec, tvec, K, None)
            cv2.fillConvexPoly(img, np.round(p.reshape(-1, 2) * 16).astype(np.int32), 0, cv2.LINE_AA, 4)
    return cv2.GaussianBlur(img, (3, 3), 0.7)


def board_views(n=8, seed=0):
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)])
        tvec = np.array([-10.0 + rng.uniform(-3, 3), -6.0 + rng.uniform(-2, 2), rng.uniform(45, 60)])
        views.append(render_board(rvec, tvec))
    return views


def test_guess_is_centred_with_documented_focal():
    cam = Camera.guess(640, 360)
    assert cam.fx == cam.fy == pytest.approx(1.2 * 640)
    assert (cam.cx, cam.cy) == (319.5, 179.5)
    with pytest.raises(FacecapError):
        Camera.guess(0, 10)


def test_json_roundtrip_with_distortion(tmp_path):
    cam = Camera(800, 810, 320, 240, 640, 480, [0.1, -0.01, 0, 0, 0])
    cam.save(tmp_path / "cam.json")
    back = load_camera(tmp_path / "cam.json")
    assert back.to_dict() == cam.to_dict()
    np.testing.assert_allclose(back.K, cam.K)


def test_load_camera_errors(tmp_path):
    with pytest.raises(InputFileError, match="camera file not found"):
        load_camera(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text('{"fx": 800}')
    with pytest.raises(InputFileError, match="lacks"):
        load_camera(tmp_path / "bad.json")
    (tmp_path / "neg.json").write_text(json.dumps(dict(fx=-1, fy=1, cx=0, cy=0, width=2, height=2)))
    with pytest.raises(InputFileError, match="positive"):
        load_camera(tmp_path / "neg.json")


def test_undistort_points_inverts_distortion():
    cam = Camera(700, 700, 320, 240, 640, 480, [-0.2, 0.05, 0, 0, 0])
    ideal = np.array([[100.0, 80.0], [500.0, 400.0], [320.0, 240.0]])
    norm = (ideal - [320, 240]) / 700
    dist_pts, _ = cv2.projectPoints(np.hstack([norm, np.ones((3, 1))]), np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(cam.undistort_points(dist_pts.reshape(-1, 2)), ideal, atol=0.05)


def test_checkerboard_calibration_recovers_focal(tmp_path):
    views = board_views()
    for k, img in enumerate(views):
        cv2.imwrite(str(tmp_path / f"view{k:02d}.png"), img)
    res = calibrate_checkerboard(tmp_path, pattern=(9, 6), square=2.5)
    assert res.n_views == len(views)
    assert res.camera.fx == pytest.approx(700.0, rel=0.01)
    assert res.camera.fy == pytest.approx(700.0, rel=0.01)
    assert res.camera.cx == pytest.approx(322.0, abs=6)
    assert res.rms_px < 0.5
    assert (res.camera.width, res.camera.height) == (640, 480)


def test_checkerboard_calibration_from_video(tmp_path):
    path = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    assert writer.isOpened()
    for img in board_views(6, seed=3):
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()
    res = calibrate_checkerboard(path, pattern=(9, 6), square=2.5)
    assert res.camera.fx == pytest.approx(700.0, rel=0.02)


def test_calibration_without_boards_is_a_clear_error(tmp_path):
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"blank{k}.png"), np.full((100, 100), 128, np.uint8))
    with pytest.raises(FacecapError, match="found the 9x6 checkerboard in only 0 of 3"):
        calibrate_checkerboard(tmp_path)
    with pytest.raises(InputFileError, match="not found"):
        calibrate_checkerboard(tmp_path / "nope")


def test_views_of_the_board_at_one_angle_are_refused():
    """8 copies of one view (or one tilt moved about) leave the focal length unmeasured: it came
    out as anything, with exit 0 (fx 1707 where the truth was about 310)."""
    one = render_board(np.array([0.3, -0.2, 0.1]), np.array([-10.0, -6.0, 50.0]))
    with pytest.raises(FacecapError, match=r"all show the board at one angle \(its tilt varies by 0.0°\)"):
        calibrate_checkerboard([one] * 8, pattern=(9, 6), square=2.5)
    moved = [render_board(np.array([0.3, -0.2, 0.1]), np.array([-10.0 + 3 * k, -6.0 + k, 50.0 + 2 * k]))
             for k in range(5)]
    with pytest.raises(FacecapError, match="take the board at different tilts"):
        calibrate_checkerboard(moved, pattern=(9, 6), square=2.5)


def test_checkerboard_calibration_from_array_list():
    res = calibrate_checkerboard(board_views(7, seed=11), pattern=(9, 6), square=2.5)
    assert res.n_views == res.n_images == 7
    assert res.camera.fx == pytest.approx(700.0, rel=0.01)
