"""The textured scan render: OBJ with UVs, texture sampling, landmark projection; james on real data."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.evaluation.render_scan import (project, read_textured_obj, render_textured,
                                           rotation_ypr, scan_photo)
from tests.conftest import shared_path


def quad(tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n")
    return obj


def test_read_textured_obj_fan_triangulates(tmp_path):
    mesh = read_textured_obj(quad(tmp_path))
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]] and mesh.face_uvs.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_read_textured_obj_errors(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(FacecapError, match="texture coordinates"):
        read_textured_obj(bad)
    bad.write_text("v 0 0 0\n")
    with pytest.raises(FacecapError, match="no faces"):
        read_textured_obj(bad)


def test_render_samples_the_texture_the_right_way_up(tmp_path):
    mesh = read_textured_obj(quad(tmp_path))
    tex = np.zeros((20, 20, 3), np.uint8)
    tex[:10] = (0, 0, 255)        # top half of the texture red (v = 1 is the top in OBJ)
    tex[10:] = (255, 0, 0)        # bottom half blue
    img = render_textured(mesh, tex, np.eye(3), 40.0, np.zeros(3), (100, 100), background=(0, 255, 0),
                          ambient=1.0)
    assert img[30, 50, 2] > 200 and img[30, 50, 0] < 50     # upper part of the image: red
    assert img[70, 50, 0] > 200 and img[70, 50, 2] < 50     # lower part: blue
    assert tuple(img[2, 2]) == (0, 255, 0)                  # outside the quad: background
    # the projection puts the quad's corners where the render draws them
    corners = project(mesh.vertices, np.eye(3), 40.0, np.zeros(3), (100, 100))
    np.testing.assert_allclose(corners[2], [89.5, 9.5])


def test_rotation_ypr_turns_about_y_then_x_then_z():
    # any product of axis rotations is orthonormal; what can be wrong is the order and the signs,
    # so check against SciPy's extrinsic y-x-z Euler angles and one direction by hand
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(rotation_ypr(0.3, -0.2, 0.1),
                               Rotation.from_euler("yxz", [0.3, -0.2, 0.1]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotation_ypr(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-12)   # yaw > 0: +z → +x


@pytest.mark.shared_data
def test_james_photo_is_found_by_the_detector_where_its_landmarks_are():
    import cv2

    from solver.actor.scan_landmarks import read_scan_landmarks
    from solver.landmarks.detectors import landmarks_from_image

    folder = shared_path("scans", "menpo3d_james")
    mesh = read_textured_obj(folder / "james.obj")
    img, pts = scan_photo(mesh, cv2.imread(str(folder / "james.jpg")),
                          read_scan_landmarks(folder / "james.ljson"), (640, 480), iod=110.0)
    assert img.shape == (480, 640, 3)
    assert np.linalg.norm(pts[45] - pts[36]) == pytest.approx(110.0, rel=1e-6)
    np.testing.assert_allclose(0.5 * (pts[36] + pts[45]), [319.5, 0.42 * 480 - 0.5], atol=1.0)
    found = landmarks_from_image(img, "dlib")
    assert found is not None
    assert np.abs(found - pts).mean() < 0.06 * 110             # the annotated face is where dlib sees it
