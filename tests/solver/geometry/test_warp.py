"""Piecewise-affine warp: identity, exactness on affine maps, landmarks onto landmarks."""

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.geometry.warp import (PiecewiseAffineWarp, delaunay_triangles, face_ring_points,
                         frame_border_points, warp_image)


def _mesh(seed=0):
    rng = np.random.default_rng(seed)
    inner = rng.uniform(15, 65, size=(20, 2))
    return np.vstack([frame_border_points(80, 80, per_side=3), inner])


def _textured(h=80, w=80):
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return (127 + 60 * np.sin(x / 5.0) * np.cos(y / 7.0) + x).astype(np.float32)


def test_identity_warp_reproduces_image():
    pts = _mesh()
    img = _textured()
    out = warp_image(img, pts, pts)
    np.testing.assert_allclose(out, img, atol=1e-3)


def test_border_points_cover_whole_frame():
    pts = _mesh()
    w = PiecewiseAffineWarp(pts, delaunay_triangles(pts), (80, 80))
    assert (w.tri_index >= 0).all()


def test_affine_map_is_exact():
    pts = _mesh(1)
    A = np.array([[1.1, 0.2], [-0.15, 0.9]])
    t = np.array([3.0, -2.0])
    src = pts @ A.T + t
    w = PiecewiseAffineWarp(pts, delaunay_triangles(pts), (80, 80))
    np.testing.assert_allclose(w.source_coordinates(src), w.pixel_xy @ A.T + t, atol=1e-9)
    mx, my = w.maps(src)
    np.testing.assert_allclose(mx[10, 20], 20 * 1.1 + 10 * 0.2 + 3.0, atol=1e-4)
    np.testing.assert_allclose(my[10, 20], 20 * -0.15 + 10 * 0.9 - 2.0, atol=1e-4)


def test_landmarks_map_to_landmarks():
    # a bright dot at each source point ends up at the matching destination point
    rng = np.random.default_rng(2)
    pts = _mesh(3)
    dst = pts.copy()
    dst[-20:] += rng.uniform(-2, 2, size=(20, 2))
    img = np.zeros((80, 80), np.float32)
    src_pix = np.round(pts[-20:]).astype(int)
    dst[-20:] = src_pix + rng.uniform(-2, 2, size=(20, 2)).round()   # integer targets
    pts[-20:] = src_pix
    img[src_pix[:, 1], src_pix[:, 0]] = 1.0
    w = PiecewiseAffineWarp(dst, delaunay_triangles(pts), (80, 80))
    coords = w.source_coordinates(pts)
    # each destination pixel of a landmark samples exactly its source landmark
    flat = (dst[-20:, 1].astype(int) * 80 + dst[-20:, 0].astype(int))
    lookup = {f: i for i, f in enumerate(w.pixel_flat)}
    got = coords[[lookup[f] for f in flat]]
    np.testing.assert_allclose(got, pts[-20:], atol=1e-6)


def test_extrapolation_defines_every_pixel_and_sample_matches_warp():
    pts = np.array([[20, 20], [60, 20], [40, 60], [40, 35]], float)
    w = PiecewiseAffineWarp(pts, delaunay_triangles(pts), (80, 80), extrapolate=True)
    assert len(w.pixel_flat) == 80 * 80 and 0 < w.inside.sum() < 80 * 80
    img = _textured()
    full = w.warp(img, pts + 1.5)
    np.testing.assert_allclose(w.sample(img, pts + 1.5), full.ravel()[w.pixel_flat], atol=1e-4)


def test_face_ring_surrounds_points():
    pts = _mesh()[-20:]
    ring = face_ring_points(pts, scale=1.5, n=12)
    assert ring.shape == (12, 2)
    assert (ring.min(0) < pts.min(0)).all() and (ring.max(0) > pts.max(0)).all()


def test_bad_input_raises_clear_error():
    with pytest.raises(FacecapError):
        PiecewiseAffineWarp(np.zeros((4, 3)), np.zeros((1, 3), int), (10, 10))
    with pytest.raises(FacecapError):
        PiecewiseAffineWarp(np.zeros((4, 2)), np.array([[0, 1, 9]]), (10, 10))


def test_fast_warp_matches_cached_warp():
    from solver.geometry.warp import warp_fast
    pts = _mesh(4)
    rng = np.random.default_rng(5)
    dst = pts.copy()
    dst[-20:] += rng.uniform(-1.5, 1.5, size=(20, 2))
    tris = delaunay_triangles(pts)
    img = _textured()
    ref = PiecewiseAffineWarp(dst, tris, (80, 80)).warp(img, pts)
    np.testing.assert_allclose(warp_fast(img, pts, dst, tris), ref, atol=1e-2)
