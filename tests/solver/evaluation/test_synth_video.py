"""Synthetic expression videos: frame count, exact landmarks, determinism, rig offsets, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError, InputFileError
from solver.evaluation.synth_video import (expression_frames, frame_face, interocular, make_expression_video,
                                procedural_expression_offsets, rig_expression_offsets)


def toy_face(width: int = 200, height: int = 160, iod: float = 60.0, seed: int = 0):
    """A data-free face: 68 iBUG-ordered points built from arcs and ellipses, and a textured image."""
    cx, cy = width / 2, height / 2 + 5
    u = iod / 2
    cy -= 0.3 * u
    a = np.linspace(np.pi, 0, 17)  # jaw 0–16, ear to ear under the face
    jaw = np.c_[cx + 1.3 * u * np.cos(a), cy - 0.3 * u + 1.8 * u * np.sin(a) ** 0.8]
    brow_r = np.c_[np.linspace(cx - 1.05 * u, cx - 0.2 * u, 5), cy - 0.95 * u - 0.12 * u * np.sin(np.linspace(0, np.pi, 5))]
    brow_l = brow_r.copy()
    brow_l[:, 0] = 2 * cx - brow_r[::-1, 0]
    brow_l[:, 1] = brow_r[::-1, 1]
    nose = np.c_[np.full(4, cx), np.linspace(cy - 0.6 * u, cy + 0.1 * u, 4)]
    nostrils = np.c_[np.linspace(cx - 0.3 * u, cx + 0.3 * u, 5), cy + 0.25 * u - 0.05 * u * np.sin(np.linspace(0, np.pi, 5))]

    def eye(ex):
        t = np.array([np.pi, 2 * np.pi / 3, np.pi / 3, 0, -np.pi / 3, -2 * np.pi / 3])
        return np.c_[ex + 0.35 * u * np.cos(t), cy - 0.55 * u - 0.14 * u * np.sin(t)]

    eye_r, eye_l = eye(cx - 0.65 * u), eye(cx + 0.65 * u)
    t12 = np.pi - np.arange(12) * np.pi / 6
    mouth_o = np.c_[cx + 0.55 * u * np.cos(t12), cy + 0.8 * u - 0.2 * u * np.sin(t12)]
    t8 = np.pi - np.arange(8) * np.pi / 4
    mouth_i = np.c_[cx + 0.42 * u * np.cos(t8), cy + 0.8 * u - 0.06 * u * np.sin(t8)]
    pts = np.vstack([jaw, brow_r, brow_l, nose, nostrils, eye_r, eye_l, mouth_o, mouth_i])
    # correct iod exactly: scale about the eye midpoint
    mid = 0.5 * (pts[36] + pts[45])
    pts = mid + (pts - mid) * (iod / interocular(pts))
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (height, width)).astype(np.float32), (0, 0), 3)
    img = 90 + 0.6 * (noise - noise.mean())
    cv2.fillPoly(img, [np.round(pts[:17]).astype(np.int32)], 170)
    for grp, val in ((slice(36, 42), 40), (slice(42, 48), 40), (slice(48, 60), 110), (slice(17, 22), 60),
                     (slice(22, 27), 60)):
        cv2.fillPoly(img, [np.round(pts[grp]).astype(np.int32)], val)
    img = img + 0.25 * (noise - noise.mean())
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    return bgr, pts


def test_video_has_frames_and_landmark_csv(tmp_path):
    from solver.landmarks.io import read_landmarks
    img, pts = toy_face()
    out = tmp_path / "synth.mp4"
    true, times = make_expression_video(img, pts, out, 12, seed=1, fps=25.0,
                                        landmarks_csv=tmp_path / "truth.csv")
    assert true.shape == (12, 68, 2) and times.shape == (12,)
    np.testing.assert_allclose(times, np.arange(12) / 25.0)
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 12
    track = read_landmarks(tmp_path / "truth.csv")
    np.testing.assert_allclose(track.points, true, atol=1e-3)
    assert not list(tmp_path.glob(".synth*"))  # no temporary file left behind
    assert true.std(axis=0).max() > 1.0  # the face actually moves


@pytest.mark.parametrize("warp", ["pwa", "smooth"])
def test_frames_follow_their_landmarks(warp):
    # a texture with a bright dot on every landmark: in each frame the dots sit on the true landmarks
    _, pts = toy_face()
    img = np.zeros((160, 200), np.uint8)
    for x, y in np.round(pts).astype(int):
        img[y - 1:y + 2, x - 1:x + 2] = 255
    pts = np.round(pts)
    offsets = np.zeros((8, 68, 2))
    offsets[:, 8, 1] = np.linspace(0, 6, 8)      # chin drops 6 px
    offsets[:, 19:25, 1] = -np.linspace(0, 4, 8)[:, None]  # brows rise 4 px
    moved = []
    for frame, true in expression_frames(img, pts, 8, seed=2, offsets=offsets, head_amount=2.0, warp=warp):
        moved.append(np.abs(true - pts).max())
        gray = frame[..., 0].astype(float)
        for i in (0, 8, 16, 19, 24, 27, 36, 45):  # points well apart from each other
            x, y = true[i]
            x0, y0 = int(round(x)) - 2, int(round(y)) - 2
            win = gray[y0:y0 + 5, x0:x0 + 5]
            yy, xx = np.mgrid[0:5, 0:5]
            centroid = np.array([(win * xx).sum(), (win * yy).sum()]) / win.sum() + [x0, y0]
            assert np.linalg.norm(centroid - true[i]) < 0.8, i
    assert max(moved) > 6


def test_seed_determines_sequence():
    _, pts = toy_face()
    a = procedural_expression_offsets(pts, 60, seed=3)
    b = procedural_expression_offsets(pts, 60, seed=3)
    c = procedural_expression_offsets(pts, 60, seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1.0


def test_offsets_scale_with_face_size():
    _, pts = toy_face()
    a = procedural_expression_offsets(pts, 40, seed=5)
    b = procedural_expression_offsets(pts * 2.0, 40, seed=5)
    np.testing.assert_allclose(b, 2.0 * a, atol=1e-9)
    assert np.abs(a).max() > 0.1 * interocular(pts)  # expressions are not negligible


class _FakeRig:
    """A rig-like object: two shapes, one moving every landmark +1 cm in x, one lowering the chin."""

    def __init__(self, neutral68):
        self.neutral = np.c_[neutral68[:, 0], -neutral68[:, 1], np.zeros(68)] / 10.0
        d = np.zeros((2, 68, 3))
        d[0, :, 0] = 1.0
        d[1, 8, 1] = -1.0
        self.deltas = d

    def landmark_basis(self):
        return self.neutral, self.deltas


def test_rig_offsets_transfer_by_similarity():
    _, pts = toy_face()
    rig = _FakeRig(pts)  # the projected neutral is the photo shape scaled by 1/10
    off = rig_expression_offsets(rig, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.5]]), pts)
    np.testing.assert_allclose(off[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(off[1], np.tile([10.0, 0.0], (68, 1)), atol=1e-6)
    assert off[2, 8, 1] == pytest.approx(5.0) and np.abs(np.delete(off[2], 8, 0)).max() < 1e-9
    with pytest.raises(FacecapError):
        rig_expression_offsets(rig, np.zeros((3, 5)), pts)


def test_frame_face_sets_size_and_iod():
    img, pts = toy_face(400, 300, iod=120)
    out, p = frame_face(img, pts, (160, 120), iod=40)
    assert out.shape == (120, 160, 3)
    assert interocular(p) == pytest.approx(40, rel=1e-6)


def test_bad_input_errors(tmp_path):
    img, pts = toy_face()
    with pytest.raises(FacecapError, match="68"):
        list(expression_frames(img, pts[:60], 3))
    with pytest.raises(FacecapError, match="n_frames"):
        list(expression_frames(img, pts, 0))
    with pytest.raises(InputFileError, match="does not exist"):
        make_expression_video(img, pts, tmp_path / "nope" / "v.mp4", 3)
    with pytest.raises(FacecapError, match="offsets"):
        list(expression_frames(img, pts, 3, offsets=np.zeros((2, 68, 2))))


@pytest.mark.slow
def test_livelink_take_drives_ict_offsets(ict_rig):
    from tests.conftest import shared_path
    from solver.evaluation.synth_video import livelink_rig_offsets
    take = shared_path("captures", "livelinkface", "alexdjulin_rom", "alex_rom_3.csv")
    _, pts = toy_face()
    off = livelink_rig_offsets(ict_rig, take, pts, 40)
    assert off.shape == (40, 68, 2) and np.isfinite(off).all()
    # a range-of-motion take opens the jaw: the chin moves down by a good fraction of the IOD
    assert off[:, 8, 1].max() > 0.15 * interocular(pts)
    with pytest.raises(FacecapError, match="only"):
        livelink_rig_offsets(ict_rig, take, pts, 10, step=1000)


def test_smooth_warp_handles_coincident_points_and_stays_close_to_pwa():
    img, pts = toy_face()
    pts[67] = pts[61]  # a closed mouth: coincident inner-lip points that will move apart
    offsets = np.zeros((3, 68, 2))
    offsets[:, 61, 1] = [0, -2, -4]
    offsets[:, 67, 1] = [0, 2, 4]
    a = [f for f, _ in expression_frames(img, pts, 3, offsets=offsets, head_amount=0.0, warp="pwa")]
    b = [f for f, _ in expression_frames(img, pts, 3, offsets=offsets, head_amount=0.0, warp="smooth")]
    for fa, fb in zip(a, b):
        assert np.abs(fa.astype(float) - fb.astype(float)).mean() < 3.0
    with pytest.raises(FacecapError, match="warp"):
        list(expression_frames(img, pts, 2, warp="tps"))


def test_eyelids_cover_a_shut_eye_and_leave_open_eyes_alone():
    from solver.evaluation.synth_video import eye_gaps, eyelid_closure, lid_colours, shade_closed_eyelids

    img, pts = toy_face()
    shut = pts.copy()
    shut[[37, 38]] = pts[[41, 40]] - [0, 0.5]                # right eye shut, left eye open
    closure = eyelid_closure(shut, eye_gaps(pts))
    assert closure[0] > 0.9 and closure[1] == 0
    skin = lid_colours(img, pts)
    frame = img.astype(np.float32)
    alpha = shade_closed_eyelids(frame, shut, eye_gaps(pts), skin)
    assert alpha[0] == pytest.approx(1.0) and alpha[1] == 0
    right = (slice(int(pts[36:42, 1].min()) - 1, int(pts[36:42, 1].max()) + 2),
             slice(int(pts[36, 0]) + 2, int(pts[39, 0]) - 1))
    left = (slice(int(pts[42:48, 1].min()), int(pts[42:48, 1].max()) + 1), slice(int(pts[42, 0]), int(pts[45, 0])))
    # the dark toy eye (grey 40) becomes lid skin, apart from the lash line
    assert np.median(frame[right]) > np.median(img[right].astype(np.float32)) + 15
    np.testing.assert_array_equal(frame[left], img[left].astype(np.float32))


def test_eyelids_option_changes_only_blinking_frames():
    img, pts = toy_face()
    offsets = np.zeros((3, 68, 2))
    offsets[1, [37, 38]] = pts[[41, 40]] - pts[[37, 38]]     # frame 1: both lids down
    plain = [f for f, _ in expression_frames(img, pts, 3, offsets=offsets, head_amount=0.0)]
    lids = [f for f, _ in expression_frames(img, pts, 3, offsets=offsets, head_amount=0.0, eyelids=True)]
    np.testing.assert_array_equal(plain[0], lids[0])
    np.testing.assert_array_equal(plain[2], lids[2])
    assert np.abs(plain[1].astype(int) - lids[1].astype(int)).max() > 20


def test_rig_offsets_of_a_turned_face_are_foreshortened():
    from solver.rig import Rig

    rng = np.random.default_rng(3)
    neutral = np.c_[rng.uniform(-5, 5, (68, 2)), rng.uniform(-1, 1, 68)]
    deltas = np.zeros((1, 68, 3))
    deltas[0, :, 0] = 1.0                                     # every landmark 1 unit sideways
    rig = Rig(neutral, deltas, ["mouthLeft"], landmark_vertices=np.arange(68))
    landmarks = neutral[:, :2] * [10.0, -10.0] + 100           # the frontal projection, 10 px per unit
    front = rig_expression_offsets(rig, np.ones((1, 1)), landmarks)
    np.testing.assert_allclose(front[0], np.tile([10.0, 0.0], (68, 1)), atol=1e-5)
    yaw = np.deg2rad(30.0)
    R = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    seen_turned = (neutral @ R.T)[:, :2] * [10.0, -10.0] + 100
    turned = rig_expression_offsets(rig, np.ones((1, 1)), seen_turned, rotation=R)
    # a sideways move of a face turned by 30° is foreshortened to cos 30° of its frontal length
    np.testing.assert_allclose(turned[0], np.tile([10.0 * np.cos(yaw), 0.0], (68, 1)), atol=1e-5)


def test_photo_head_rotation_recovers_a_turn():
    from solver.evaluation.render_scan import rotation_ypr
    from solver.evaluation.synth_video import photo_head_rotation
    from solver.geometry.camera import Camera
    from solver.rig import Rig

    rng = np.random.default_rng(5)
    neutral = np.c_[rng.uniform(-6, 6, (68, 2)), rng.uniform(0, 4, 68)]
    rig = Rig(neutral, np.zeros((1, 68, 3)), ["jawOpen"], landmark_vertices=np.arange(68))
    cam = Camera.guess(640, 480)
    R = rotation_ypr(np.deg2rad(25.0), np.deg2rad(-8.0), np.deg2rad(4.0))
    p = (neutral - neutral[17:].mean(0)) @ R.T + [0, 0, -60.0]     # y up, z towards the viewer
    image = np.c_[cam.fx * p[:, 0] / -p[:, 2] + cam.cx, -cam.fy * p[:, 1] / -p[:, 2] + cam.cy]
    np.testing.assert_allclose(photo_head_rotation(rig, image, (640, 480)), R, atol=1e-4)
