"""Heat maps: colour scale, z-buffered rasteriser, figures, and that the drawn values are the
per-vertex errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.evaluation.evaluate import evaluate_weights
from solver.evaluation.heatmap import NOT_EVALUATED, Panel, error_colors, gradient, heatmap_figure, nice_vmax, orientation, rasterize, render_mesh
from solver.evaluation.figures import write_png
from solver.geometry.meshes import triangulate

from tests.solver.evaluation.test_evaluate import grid_rig, weights_pair


def test_gradient_goes_green_yellow_red_and_nan_is_grey():
    c = error_colors(np.array([0.0, 1.0, 2.0, 4.0, 9.0, np.nan]), vmax=2.0)
    g, y, r = gradient(0.0), gradient(0.5), gradient(1.0)
    assert g[1] > g[2] and g[1] > g[0]            # BGR: green dominant
    assert y[1] > 0.8 and y[2] > 0.8 and y[0] < 0.2   # yellow = green + red
    assert r[2] > r[1] and r[2] > r[0]            # red dominant
    np.testing.assert_allclose(c[0], g)
    np.testing.assert_allclose(c[1], y)
    np.testing.assert_allclose(c[2], r)
    np.testing.assert_allclose(c[4], r)           # above the scale: clipped to red
    np.testing.assert_allclose(c[5], NOT_EVALUATED)


def test_heatmap_values_are_the_per_vertex_norms():
    rig = grid_rig()
    W, G = weights_pair(T=2)
    ev = evaluate_weights(rig, W, G, {"face": np.arange(rig.n_vertices)})
    values = ev.vertex_values(1, rig.n_vertices)
    norms = np.linalg.norm(rig.shape(W[1]) - rig.shape(G[1]), axis=1)
    np.testing.assert_allclose(values, norms, rtol=1e-5, atol=1e-6)
    vmax = 0.5
    np.testing.assert_allclose(error_colors(values, vmax), gradient(norms / vmax), atol=1e-5)


def test_rasterizer_fills_the_triangle_and_the_nearer_one_wins():
    uv = np.array([[2.0, 2], [17, 2], [2, 17], [2.0, 2], [17, 2], [2, 17]])
    tris = np.array([[0, 1, 2], [3, 4, 5]])
    colors = np.array([[1.0, 0, 0]] * 3 + [[0, 0, 1.0]] * 3)
    for depth in ([0, 0, 0, 1, 1, 1], [1, 1, 1, 0, 0, 0]):
        for order in ([0, 1], [1, 0]):            # the drawing order must not matter
            img = rasterize(uv, np.array(depth, float), tris[order], colors, 20, 20, (1.0, 1.0, 1.0))
            near = colors[3] if depth[3] > depth[0] else colors[0]
            np.testing.assert_allclose(img[5, 5], near)
    img = rasterize(uv[:3], np.zeros(3), tris[:1], colors[:3], 20, 20, (1.0, 1.0, 1.0))
    inside = (img != 1.0).any(2)
    # exactly the pixels of the right triangle x, y ≥ 2, x + y ≤ 19
    yy, xx = np.mgrid[:20, :20]
    np.testing.assert_array_equal(inside, (xx >= 2) & (yy >= 2) & (xx + yy <= 19))


def test_gouraud_interpolates_vertex_colours():
    uv = np.array([[0.0, 0], [10, 0], [0, 10]])
    colors = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    img = rasterize(uv, np.zeros(3), np.array([[0, 1, 2]]), colors, 12, 12)
    np.testing.assert_allclose(img[0, 0], [0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(img[0, 5], [0.5, 0, 0], atol=1e-6)
    np.testing.assert_allclose(img[5, 0], [0, 0.5, 0], atol=1e-6)


def test_orientation_and_render():
    rig = grid_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    o = orientation(rig.neutral, tris)
    assert o in (1, -1) and orientation(rig.neutral, tris[:, ::-1]) == -o
    mixed = tris.copy()
    mixed[::2] = mixed[::2, ::-1]
    assert orientation(rig.neutral, mixed) == 0
    img = render_mesh(rig.neutral, tris, np.tile([0.2, 0.75, 0.1], (rig.n_vertices, 1)), "front", (80, 100))
    assert img.shape == (100, 80, 3) and img.dtype == np.uint8
    face = (img != 255).any(2)
    assert face.mean() > 0.3 and (img[face][:, 1] > img[face][:, 2]).all()   # shaded green, no red


def test_figure_png_with_colour_bar(tmp_path):
    rig = grid_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    W, G = weights_pair(T=2)
    ev = evaluate_weights(rig, W, G, {"face": np.arange(30, rig.n_vertices)})
    panels = [[Panel(rig.shape(W[t]), tris, ev.vertex_values(t, rig.n_vertices), f"take {t}", "x")
               for t in range(2)]]
    img = heatmap_figure(panels, vmax=1.0, panel_size=(120, 150), row_labels=["frame 0"])
    assert img.shape[1] == 26 + 4 * 120 + 96      # 2 panels × 2 views + row label + colour bar
    path = write_png(tmp_path / "h.png", img, max_width=400)
    back = cv2.imread(str(path))
    assert back.shape[1] == 400 and [p.name for p in tmp_path.iterdir()] == ["h.png"]


def test_nice_vmax_rounds_up():
    assert nice_vmax(np.array([0.0, 0.31, np.nan]), 100) == pytest.approx(0.4)
    assert nice_vmax(np.array([2.2]), 100) == pytest.approx(2.5)
