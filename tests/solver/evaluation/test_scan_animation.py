"""A scan moved in 3D by a rig's expressions: carried deltas, framing and perspective."""

from __future__ import annotations

import numpy as np
import pytest

from solver.evaluation.render_scan import TexturedMesh, project, rotation_ypr, scan_photo
from solver.evaluation.scan_animation import render_scan_frames, scan_expressions, skin_vertices
from tests.conftest import shared_path


def _skin_scan(rig, scale=10.0, yaw=0.3, shift=(5.0, -2.0, 40.0)):
    """The rig's own skin as a 'scan' in other units and another frame, with its landmarks."""
    skin = skin_vertices(rig)
    R = rotation_ypr(yaw, 0.1, -0.05)
    verts = scale * rig.neutral[skin].astype(np.float64) @ R.T + shift
    lm = scale * rig.neutral[rig.landmark_vertices].astype(np.float64) @ R.T + shift
    faces = np.zeros((1, 3), np.int64)   # the carry never looks at the scan's faces
    return TexturedMesh(verts, np.zeros((1, 2)), faces, faces), lm, skin, R


@pytest.mark.shared_data
def test_the_skin_is_the_landmarks_part_of_the_mesh_without_eyeballs_or_teeth(ict_rig):
    skin = skin_vertices(ict_rig)
    assert np.isin(ict_rig.landmark_vertices, skin).all()
    assert np.isin(ict_rig.vertex_region("face"), skin).all()
    assert 0.3 * ict_rig.n_vertices < len(skin) < 0.6 * ict_rig.n_vertices   # ICT: 26,719 in all


@pytest.mark.shared_data
def test_a_scan_of_the_rigs_own_face_gets_the_rigs_deltas_in_its_own_frame(ict_rig):
    mesh, lm, skin, R = _skin_scan(ict_rig)
    expr = scan_expressions(mesh, lm, ict_rig)
    want = 10.0 * np.einsum("nvc,dc->nvd", ict_rig.deltas[:, skin].astype(np.float64), R)
    assert np.abs(expr.deltas - want).max() < 1e-3 * np.abs(want).max()
    want_lm = 10.0 * np.einsum("nvc,dc->nvd", ict_rig.deltas[:, ict_rig.landmark_vertices].astype(np.float64), R)
    np.testing.assert_allclose(expr.landmark_deltas, want_lm, atol=1e-9)
    w = np.zeros(ict_rig.n_shapes)
    w[ict_rig.names.index("jawOpen")] = 0.7
    _, lms = expr.shape(w)
    np.testing.assert_allclose(lms, lm + np.tensordot(w, want_lm, axes=1))


@pytest.mark.shared_data
def test_a_still_neutral_frame_is_the_frontal_scan_photo_and_a_turn_moves_the_eyes(ict_rig):
    import cv2

    from solver.actor.scan_landmarks import read_scan_landmarks
    from solver.evaluation.render_scan import read_textured_obj

    folder = shared_path("scans", "menpo3d_james")
    mesh = read_textured_obj(folder / "james.obj")
    tex = cv2.imread(str(folder / "james.jpg"))
    L = read_scan_landmarks(folder / "james.ljson")
    expr = scan_expressions(mesh, L, ict_rig)
    photo, pts = scan_photo(mesh, tex, L, (640, 480), 110.0)
    W = np.zeros((2, ict_rig.n_shapes))
    head = np.array([[0.0, 0.0, 0.0], [np.deg2rad(15.0), 0.0, 0.0]])
    (still, still_pts), (_, turned_pts) = render_scan_frames(expr, tex, W, head, eyelids=False)
    np.testing.assert_allclose(still_pts, pts, atol=1e-9)
    assert np.abs(still.astype(int) - photo.astype(int)).mean() < 0.5
    eyes, turned_eyes = 0.5 * (pts[36] + pts[45]), 0.5 * (turned_pts[36] + turned_pts[45])
    assert abs(turned_eyes[0] - eyes[0]) > 10            # turned about a point behind the eyes
    assert np.linalg.norm(turned_pts[45] - turned_pts[36]) < 110.0


def test_the_pinhole_magnifies_what_is_nearer_and_keeps_the_centre():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 2.0]])
    ortho = project(pts, np.eye(3), 50.0, np.zeros(3), (101, 101))
    pin = project(pts, np.eye(3), 50.0, np.zeros(3), (101, 101), focal=500.0)   # camera 10 units away
    np.testing.assert_allclose(pin[:2], ortho[:2])        # at the centre's depth: the same scale
    np.testing.assert_allclose(pin[2, 0] - 50.0, 50.0 * 10.0 / 8.0)   # 2 units nearer: × 10 / 8


@pytest.mark.shared_data
def test_frames_need_one_head_pose_per_row_of_weights(ict_rig):
    from solver.errors import FacecapError

    mesh, lm, _, _ = _skin_scan(ict_rig)
    expr = scan_expressions(mesh, lm, ict_rig)
    with pytest.raises(FacecapError, match="head_ypr must be"):
        next(render_scan_frames(expr, np.zeros((4, 4, 3), np.uint8), np.zeros((3, ict_rig.n_shapes)),
                                np.zeros((2, 3))))
    with pytest.raises(FacecapError, match="weights must be"):
        next(render_scan_frames(expr, np.zeros((4, 4, 3), np.uint8), np.zeros((3, 5))))
