"""Irises moved inside the lids by a known gaze: the dark disc moves by r·sin(angle), the lids don't."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError
from solver.evaluation.gaze_clip import gaze_schedule, iris_offsets, shift_irises

W, H = 240, 120
#: eye centres (x, y) of the performer's right eye (image left) and left eye (image right)
CENTRES = ((70.0, 60.0), (170.0, 60.0))
HALF_W, HALF_H = 25.0, 14.0


def synthetic_eyes():
    """Skin (grey 150) with two almond lid contours, white sclera, a dark iris disc in each, a black
    lid line along each contour; and 68 landmarks with the two contours at iBUG 36–47."""
    img = np.full((H, W, 3), 150, np.uint8)
    pts = np.zeros((68, 2))
    for e, (cx, cy) in enumerate(CENTRES):
        contour = np.array([[cx - HALF_W, cy], [cx - 9, cy - HALF_H], [cx + 9, cy - HALF_H],
                            [cx + HALF_W, cy], [cx + 9, cy + HALF_H], [cx - 9, cy + HALF_H]])
        pts[36 + 6 * e:42 + 6 * e] = contour
        cv2.fillPoly(img, [np.round(contour).astype(np.int32)], (235, 235, 235))
        cv2.circle(img, (int(cx), int(cy)), 7, (30, 30, 30), -1)
    return img, pts


def dark_centroid(img: np.ndarray, cx: float) -> np.ndarray:
    """Centroid (x, y) of the dark (< 80) pixels within 40 px of ``cx``."""
    g = img.mean(axis=2)
    ys, xs = np.nonzero(g < 80)
    keep = np.abs(xs - cx) < 40
    return np.array([xs[keep].mean(), ys[keep].mean()])


def outside_mask(pts: np.ndarray) -> np.ndarray:
    """True away from both lid contours (dilated by 2 px for anti-aliasing)."""
    m = np.zeros((H, W), np.uint8)
    for e in range(2):
        cv2.fillPoly(m, [np.round(pts[36 + 6 * e:42 + 6 * e]).astype(np.int32)], 1)
    return cv2.dilate(m, np.ones((5, 5), np.uint8)) == 0


@pytest.mark.parametrize("yaw_deg, pitch_deg", [(20.0, 0.0), (-20.0, 0.0), (0.0, 15.0), (0.0, -15.0)])
def test_disc_moves_by_r_sin_angle_and_lids_stay(yaw_deg, pitch_deg):
    img, pts = synthetic_eyes()
    yaw, pitch = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    out = shift_irises(img, pts, yaw, pitch)
    r = 0.5 * 2 * HALF_W  # RADIUS_FRACTION × corner-to-corner width
    want = np.array([r * np.sin(yaw), r * np.sin(pitch)])
    for cx, cy in CENTRES:
        moved = dark_centroid(out, cx) - dark_centroid(img, cx)
        # a vertical shift pushes part of the disc under the lids, which pulls the centroid back
        np.testing.assert_allclose(moved, want, atol=1.5 if pitch_deg == 0 else 2.5)
        assert np.sign(moved[0]) == np.sign(want[0]) and np.sign(moved[1]) == np.sign(want[1])
    keep = outside_mask(pts)
    assert np.array_equal(out[keep], img[keep])  # skin and lids untouched


def test_yaw_toward_performers_left_moves_irises_to_image_right():
    _, pts = synthetic_eyes()
    d = iris_offsets(pts, np.deg2rad(20.0), 0.0)
    assert (d[:, 0] > 0).all() and np.allclose(d[:, 1], 0.0)
    d = iris_offsets(pts, 0.0, np.deg2rad(15.0))  # pitch > 0 looks down: image +y
    assert (d[:, 1] > 0).all() and np.allclose(d[:, 0], 0.0)


def test_a_rolled_head_moves_the_irises_along_its_own_eye_line():
    """The breakingbad photo's eye line slopes 27°: a yaw must move the irises along that line (the
    head's frame), and a pitch across it, or the clip's truth mixes yaw into pitch."""
    img, pts = synthetic_eyes()
    roll = np.deg2rad(-27.0)
    centre = np.array([W / 2, H / 2])
    rot = np.array([[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]])
    rolled = (pts - centre) @ rot.T + centre
    u = rot @ np.array([1.0, 0.0])
    n = rot @ np.array([0.0, 1.0])
    r = 0.5 * 2 * HALF_W
    for yaw, pitch in ((20.0, 0.0), (0.0, -15.0)):
        d = iris_offsets(rolled, np.deg2rad(yaw), np.deg2rad(pitch))
        want = r * np.sin(np.deg2rad(yaw)) * u + r * np.sin(np.deg2rad(pitch)) * n
        np.testing.assert_allclose(d, [want, want], atol=1e-9)
    # upright faces keep the image axes
    np.testing.assert_allclose(iris_offsets(pts, np.deg2rad(20.0), 0.0)[:, 1], 0.0, atol=1e-12)


def test_zero_gaze_changes_nothing_and_bad_landmarks_fail():
    img, pts = synthetic_eyes()
    assert np.abs(shift_irises(img, pts, 0.0, 0.0).astype(int) - img).max() <= 1
    with pytest.raises(FacecapError):
        shift_irises(img, pts[:60], 0.1, 0.0)


def test_schedule():
    angles, spans = gaze_schedule(5)
    assert angles.shape == (30, 2) and len(spans) == 6
    _, a, b = spans[1]
    assert (a, b) == (5, 10) and np.allclose(np.rad2deg(angles[a:b]), [20.0, 0.0])
