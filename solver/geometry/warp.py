"""Piecewise-affine warps over a triangulation of landmark points.

A piecewise-affine (PWA) warp maps each triangle of a mesh of points affinely onto the same triangle of
another configuration of the points. It is the warp used by Active Appearance Models (the model frame is
the mean shape) and by :mod:`solver.evaluation.synth_video` (a photo warped to new landmark configurations).

OpenCV and scikit-image have no reusable *inverse* PWA map with cached barycentric coordinates
(``skimage.transform.PiecewiseAffineTransform`` re-searches the triangle of every pixel on each call,
which is far too slow per frame), so this module rasterises the triangles once and keeps, for every
output pixel, its triangle's vertex ids and barycentric coordinates. Warping a new configuration is then
a weighted sum of three vertices per pixel followed by ``cv2.remap``.

>>> import numpy as np
>>> pts = np.array([[0, 0], [20, 0], [0, 20], [20, 20]], float)
>>> w = PiecewiseAffineWarp(pts, delaunay_triangles(pts), (21, 21))
>>> src = w.source_coordinates(pts * 2 + 1)     # an affine map is reproduced exactly
>>> bool(np.allclose(src, w.pixel_xy * 2 + 1))
True
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import Delaunay

from ..errors import FacecapError

_SHIFT = 4  # fixed-point bits for sub-pixel triangle rasterisation


def delaunay_triangles(points: np.ndarray) -> np.ndarray:
    """Delaunay triangles ``(M, 3)`` int32 of 2-D points ``(P, 2)``."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise FacecapError(f"triangulation needs at least 3 points of shape (P, 2), got {pts.shape}")
    return Delaunay(pts).simplices.astype(np.int32)


def frame_border_points(width: int, height: int, per_side: int = 4) -> np.ndarray:
    """Points evenly spaced along the border of a ``width``×``height`` frame (corners included).

    Keeping these fixed while face points move makes the whole frame warp smoothly.
    """
    t = np.linspace(0.0, 1.0, per_side + 1)[:-1]
    w, h = width - 1.0, height - 1.0
    top = np.c_[t * w, np.zeros_like(t)]
    right = np.c_[np.full_like(t, w), t * h]
    bottom = np.c_[w - t * w, np.full_like(t, h)]
    left = np.c_[np.zeros_like(t), h - t * h]
    return np.vstack([top, right, bottom, left])


def face_ring_points(landmarks: np.ndarray, scale: float = 1.6, n: int = 16) -> np.ndarray:
    """``n`` points on an ellipse around the landmarks (``scale`` × their half-extent).

    The ring moves rigidly with the head while the landmarks inside it move with the expression, so
    the deformation stays local to the face.
    """
    pts = np.asarray(landmarks, dtype=np.float64)
    centre = 0.5 * (pts.min(0) + pts.max(0))
    half = 0.5 * (pts.max(0) - pts.min(0)) * scale
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return centre + np.c_[np.cos(a) * half[0], np.sin(a) * half[1]]


class PiecewiseAffineWarp:
    """Inverse piecewise-affine map from an output frame to a source image.

    ``dst_points`` (P, 2) are where the mesh vertices sit in the *output* frame of shape ``out_shape``
    (height, width); ``triangles`` (M, 3) index them. For every covered output pixel the constructor
    stores its triangle's vertex ids and barycentric coordinates, so that for any source configuration
    of the same vertices the source position of each output pixel is ``Σ_k bary_k · src[vertex_k]``.

    With ``extrapolate=True`` pixels outside the mesh use the affine map of the triangle of their
    nearest covered pixel, so the whole rectangle is defined (useful for image gradients near the edge).

    Attributes: ``tri_index`` (H, W) int32 triangle per pixel (-1 = not covered), ``pixel_flat`` (N,)
    flat indices of defined pixels, ``pixel_xy`` (N, 2) their coordinates, ``vertex_ids`` (N, 3),
    ``bary`` (N, 3), ``inside`` (N,) bool (pixel truly inside the mesh, not extrapolated).
    """

    def __init__(self, dst_points: np.ndarray, triangles: np.ndarray, out_shape: tuple[int, int],
                 extrapolate: bool = False) -> None:
        dst = np.asarray(dst_points, dtype=np.float64)
        tris = np.asarray(triangles, dtype=np.int64)
        h, w = int(out_shape[0]), int(out_shape[1])
        if dst.ndim != 2 or dst.shape[1] != 2:
            raise FacecapError(f"warp points must have shape (P, 2), got {dst.shape}")
        if tris.ndim != 2 or tris.shape[1] != 3 or tris.min(initial=0) < 0 or tris.max(initial=0) >= len(dst):
            raise FacecapError("warp triangles must be (M, 3) indices into the points")
        self.shape = (h, w)
        self.triangles = tris.astype(np.int32)
        a, b, c = dst[tris[:, 0]], dst[tris[:, 1]], dst[tris[:, 2]]
        edges = np.stack([b - a, c - a], axis=2)  # (M, 2, 2): columns are edge vectors
        det = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
        ok = np.abs(det) > 1e-9
        inv = np.zeros_like(edges)
        inv[ok] = np.linalg.inv(edges[ok])

        tri_index = np.full((h, w), -1, dtype=np.int32)
        # Rasterise with cv2 (fast, sub-pixel via fixed point); each triangle paints its id + 1 into
        # an int32 image. Overlaps (fold-overs) resolve to the last triangle, which is harmless.
        canvas = np.zeros((h, w), dtype=np.int32)
        fixed = np.round(dst * (1 << _SHIFT)).astype(np.int32)
        for t in np.flatnonzero(ok):
            cv2.fillConvexPoly(canvas, fixed[tris[t]], int(t) + 1, lineType=cv2.LINE_8, shift=_SHIFT)
        tri_index[:] = canvas - 1
        inside_img = tri_index >= 0
        if extrapolate:
            if not inside_img.any():
                raise FacecapError("warp mesh covers no pixel of the output frame")
            _, (iy, ix) = ndimage.distance_transform_edt(~inside_img, return_indices=True)
            tri_index = tri_index[iy, ix]
        self.tri_index = tri_index
        flat = np.flatnonzero(tri_index.ravel() >= 0)
        self.pixel_flat = flat
        ys, xs = np.divmod(flat, w)
        self.pixel_xy = np.c_[xs, ys].astype(np.float64)
        self.inside = inside_img.ravel()[flat]
        t = tri_index.ravel()[flat]
        rel = self.pixel_xy - a[t]
        l12 = np.einsum("nij,nj->ni", inv[t], rel)
        self.bary = np.c_[1.0 - l12.sum(1), l12]
        self.vertex_ids = tris[t].astype(np.int32)

    def source_coordinates(self, src_points: np.ndarray) -> np.ndarray:
        """Source-image coordinates ``(N, 2)`` of the defined output pixels for vertices ``src_points``."""
        src = np.asarray(src_points, dtype=np.float64)
        return np.einsum("nk,nkd->nd", self.bary, src[self.vertex_ids])

    def maps(self, src_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``cv2.remap`` maps (H, W) float32; undefined pixels map to -1 (outside → border value)."""
        coords = self.source_coordinates(src_points)
        h, w = self.shape
        mx = np.full(h * w, -1.0, dtype=np.float32)
        my = np.full(h * w, -1.0, dtype=np.float32)
        mx[self.pixel_flat] = coords[:, 0]
        my[self.pixel_flat] = coords[:, 1]
        return mx.reshape(h, w), my.reshape(h, w)

    def warp(self, image: np.ndarray, src_points: np.ndarray, interpolation: int = cv2.INTER_LINEAR,
             border_mode: int = cv2.BORDER_REPLICATE) -> np.ndarray:
        """The output frame: ``image`` sampled where each output pixel comes from."""
        mx, my = self.maps(src_points)
        return cv2.remap(image, mx, my, interpolation, borderMode=border_mode)

    def sample(self, image: np.ndarray, src_points: np.ndarray,
               interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """Values of ``image`` at the defined output pixels only, ``(N,)`` or ``(N, C)``.

        Cheaper than :meth:`warp` when only the pixels inside the mesh are needed (AAM fitting).
        """
        coords = self.source_coordinates(src_points).astype(np.float32)
        out = cv2.remap(image, coords[None, :, 0], coords[None, :, 1], interpolation,
                        borderMode=cv2.BORDER_REPLICATE)
        return out[0]


def warp_image(image: np.ndarray, src_points: np.ndarray, dst_points: np.ndarray,
               triangles: np.ndarray | None = None, out_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Warp ``image`` so that the points at ``src_points`` move to ``dst_points``.

    ``triangles`` default to the Delaunay triangles of ``src_points``; ``out_shape`` to the image's.
    """
    if triangles is None:
        triangles = delaunay_triangles(src_points)
    if out_shape is None:
        out_shape = image.shape[:2]
    return PiecewiseAffineWarp(dst_points, triangles, out_shape).warp(image, src_points)


def rasterise_triangles(points: np.ndarray, triangles: np.ndarray, out_shape: tuple[int, int]) -> np.ndarray:
    """Triangle index per pixel ``(H, W)`` int32 (-1 = not covered) for triangles at ``points``."""
    pts = np.asarray(points, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64)
    canvas = np.zeros((int(out_shape[0]), int(out_shape[1])), dtype=np.int32)
    fixed = np.round(pts * (1 << _SHIFT)).astype(np.int32)
    for t in range(len(tris)):
        cv2.fillConvexPoly(canvas, fixed[tris[t]], int(t) + 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return canvas - 1


def triangle_affines(src_points: np.ndarray, dst_points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per-triangle affine maps ``(M, 2, 3)`` taking ``dst`` triangle coordinates to ``src``."""
    src = np.asarray(src_points, dtype=np.float64)[triangles]  # (M, 3, 2)
    dst = np.asarray(dst_points, dtype=np.float64)[triangles]
    D = np.concatenate([dst, np.ones(dst.shape[:2] + (1,))], axis=2)  # (M, 3, 3) rows [x y 1]
    det = np.linalg.det(D)
    D[np.abs(det) < 1e-9] = np.eye(3)  # degenerate triangle: any map (it covers no pixel)
    return np.transpose(np.linalg.solve(D, src), (0, 2, 1))


def warp_fast(image: np.ndarray, src_points: np.ndarray, dst_points: np.ndarray, triangles: np.ndarray,
              out_shape: tuple[int, int] | None = None, border_mode: int = cv2.BORDER_REPLICATE) -> np.ndarray:
    """One-off warp moving ``src_points`` to ``dst_points`` (per-triangle affine maps, no cached
    barycentrics): cheaper than building a :class:`PiecewiseAffineWarp` when the destination changes
    every frame, as in :mod:`solver.evaluation.synth_video`."""
    if out_shape is None:
        out_shape = image.shape[:2]
    h, w = int(out_shape[0]), int(out_shape[1])
    tri = rasterise_triangles(dst_points, triangles, (h, w))
    A = triangle_affines(src_points, dst_points, triangles).astype(np.float32)
    covered = tri >= 0
    t = np.where(covered, tri, 0)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    a = A[t]  # (H, W, 2, 3)
    mx = a[..., 0, 0] * xs + a[..., 0, 1] * ys + a[..., 0, 2]
    my = a[..., 1, 0] * xs + a[..., 1, 1] * ys + a[..., 1, 2]
    mx[~covered] = -1.0
    my[~covered] = -1.0
    return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=border_mode)
