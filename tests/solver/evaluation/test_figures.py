"""Issue 17: the solve contact sheet draws the face's feature lines (outline + landmark contours)
instead of a wireframe that hides it, and prints the true weights beside the solved ones."""

from __future__ import annotations

import numpy as np
import pytest

from solver.geometry.meshes import polygon_edges
from solver.evaluation.figures import cell_caption, mesh_edges, outline_edges, render_overlay
from solver.geometry.camera import Camera
from solver.rig import Rig


def _grid_rig(n: int = 12) -> Rig:
    """A bumped square grid of quads facing the camera (−z normal towards it), 68 landmark vertices."""
    x, y = np.meshgrid(np.linspace(-5, 5, n), np.linspace(-5, 5, n))
    z = 0.5 * np.cos(x / 4) * np.cos(y / 4)
    verts = np.c_[x.ravel(), y.ravel(), -z.ravel()]
    quads = [[r * n + c, (r + 1) * n + c, (r + 1) * n + c + 1, r * n + c + 1]
             for r in range(n - 1) for c in range(n - 1)]
    fi = np.array(quads, np.int32).ravel()
    fo = np.arange(0, fi.size + 1, 4, dtype=np.int32)
    return Rig(verts, np.zeros((1, len(verts), 3)), ["jawOpen"], np.arange(68),
               face_indices=fi, face_offsets=fo)


def test_outline_is_the_open_border_of_a_facing_sheet():
    rig = _grid_rig()
    cam = rig.neutral + [0, 0, 40.0]
    edges = outline_edges(rig, cam)
    n = 12
    assert len(edges) == 4 * (n - 1)                      # the border only, not the 264 inner edges
    on_border = lambda v: (v // n in (0, n - 1)) or (v % n in (0, n - 1))   # noqa: E731
    assert all(on_border(a) and on_border(b) for a, b in edges)
    assert len(mesh_edges(rig)) > 5 * len(edges)


def test_outline_overlay_leaves_the_face_visible_and_wireframe_does_not():
    rig = _grid_rig()
    camera = Camera.guess(320, 240)
    image = np.full((240, 320, 3), 128, np.uint8)
    rvec, tvec = np.zeros(3), np.array([0, 0, 40.0])
    changed = {}
    for mesh in ("outline", "wireframe"):
        out = render_overlay(image, rig, np.zeros(1), rvec, tvec, camera, mesh=mesh)
        changed[mesh] = (np.abs(out.astype(int) - image).sum(2) > 10).mean()
    assert 0 < changed["outline"] < 0.5 * changed["wireframe"]
    with pytest.raises(ValueError, match="mesh must be one of"):
        render_overlay(image, rig, np.zeros(1), rvec, tvec, camera, mesh="solid")


def test_captions_print_the_true_weights_beside_the_solved_ones():
    names = ["jawOpen", "eyeBlinkLeft", "mouthSmileLeft", "browInnerUp"]
    solved = np.array([0.52, 0.05, 0.31, np.nan])
    truth = np.array([0.55, 0.0, 0.40, 0.1])
    assert cell_caption(12, False, 1.234, names, solved, truth) == [
        "#12  1.2px", "jawOpen .52 (true .55)  mouthSmileLeft .31 (true .40)  eyeBlinkLeft .05 (true .00)"]
    assert cell_caption(12, False, 1.234, names, solved, n_top=2) == ["#12  1.2px  jawOpen .52  mouthSmileLeft .31"]
    assert cell_caption(3, True, np.nan, names, solved, truth) == ["#3  LOST"]


def test_outline_keeps_only_the_part_that_holds_the_landmarks():
    """A second, separate sheet (an eyeball, teeth) draws no border through the face."""
    from solver.rig import Rig

    face = np.array([[0, 0, 50], [1, 0, 50], [1, 1, 50], [0, 1, 50]], float)
    inner = face * [0.2, 0.2, 1] + [0.4, 0.4, 0.5]
    rig = Rig(np.vstack([face, inner]), np.zeros((0, 8, 3)), [],
              face_indices=np.array([0, 3, 2, 1, 4, 7, 6, 5], np.int32), face_offsets=np.array([0, 4, 8], np.int32))
    cam = rig.neutral.copy()
    assert len(outline_edges(rig, cam)) == 8               # no landmarks: both sheets' borders
    rig.landmark_vertices = np.arange(4)                   # the face sheet holds the landmarks
    all_borders = np.unique(np.sort(polygon_edges(rig.face_indices, rig.face_offsets), axis=1), axis=0)
    edges = outline_edges(rig, cam)
    assert 0 < len(edges) < len(all_borders)
    assert edges.max() < 4                                  # only the face sheet's own border
