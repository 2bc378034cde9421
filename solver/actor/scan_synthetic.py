"""Known-answer material for scan fitting: a small face-like rig, a smooth deformation field,
and a re-meshed copy of a surface (other vertices, other triangles) that stands in for a scan.

Used by ``tests/solver/actor/test_scan_fit.py`` and ``benchmarks/bench_scan_fit.py``.

>>> import numpy as np
>>> rig, face = synthetic_face_rig()
>>> rig.n_vertices, rig.n_shapes, len(face), rig.landmark_vertices.shape
(1752, 2, 1296, (68,))
>>> v, t = remesh_surface(rig.neutral[face], face_triangles(rig, face), 1500, seed=0)
>>> len(v), bool(len(t) > 2000)
(1500, True)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ..geometry.meshes import triangulate
from ..rig import Rig


def _grid_quads(rows: int, cols: int, start: int = 0) -> list[list[int]]:
    return [[start + r * cols + c, start + r * cols + c + 1, start + (r + 1) * cols + c + 1,
             start + (r + 1) * cols + c] for r in range(rows - 1) for c in range(cols - 1)]


def _sphere(centre, radius, n_lat=8, n_lon=12):
    verts, quads = [], []
    lat = np.linspace(0.15, np.pi - 0.15, n_lat)
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    for a in lat:
        for b in lon:
            verts.append(np.asarray(centre) + radius * np.array([np.sin(a) * np.cos(b), np.cos(a),
                                                                 np.sin(a) * np.sin(b)]))
    for i in range(n_lat - 1):
        for j in range(n_lon):
            k = (j + 1) % n_lon
            quads.append([i * n_lon + j, i * n_lon + k, (i + 1) * n_lon + k, (i + 1) * n_lon + j])
    return np.array(verts), quads


def synthetic_face_rig() -> tuple[Rig, np.ndarray]:
    """A face-like rig in cm (+y up, +z out of the face): a 36×46 quad grid wrapped on a
    cylinder (radius 8 cm, 150° of arc, 18 cm high) with a nose and 14 smaller bumps and dents
    (±8 mm), of which the inner
    36×36 block is the face region; plus a separate eyeball (sphere) behind it, 68 landmark
    vertices on the face region, and two expressions ("jawOpen": the lower half drops,
    "browUp": the upper band rises).  Returns ``(rig, face_region_indices)``."""
    rows, cols = 46, 36
    theta = np.radians(np.linspace(-75, 75, cols))
    y = np.linspace(-9, 9, rows)
    T, Y = np.meshgrid(theta, y)
    R = 8.0 + 1.6 * np.exp(-((T / 0.18) ** 2 + (Y / 2.2) ** 2))          # a nose
    bumps = np.random.default_rng(3)                  # brows, cheeks, chin …: features that
    for _ in range(14):                                # keep closest points from sliding
        t0, y0 = bumps.uniform(-1.1, 1.1), bumps.uniform(-7, 7)
        R += bumps.uniform(-0.8, 0.8) * np.exp(-((T - t0) / 0.2) ** 2 - ((Y - y0) / 1.6) ** 2)
    head = np.stack([R * np.sin(T), Y, R * np.cos(T)], -1).reshape(-1, 3)
    quads = _grid_quads(rows, cols)
    eye, eye_quads = _sphere([2.5, 2.5, 6.0], 1.2)
    verts = np.r_[head, eye]
    quads += [[len(head) + i for i in q] for q in eye_quads]
    fi = np.array([i for q in quads for i in q], np.int32)
    fo = np.arange(0, len(fi) + 1, 4, dtype=np.int32)
    r_idx, c_idx = np.divmod(np.arange(len(head)), cols)
    face = np.where((r_idx >= 5) & (r_idx < 41))[0]
    rng = np.random.default_rng(7)
    lm = rng.choice(np.where((r_idx >= 8) & (r_idx < 38) & (c_idx >= 3) & (c_idx < 33))[0], 68,
                    replace=False)
    low = np.clip((-1.0 - head[:, 1]) / 6.0, 0, 1)[:, None] * np.array([0.0, -1.2, 0.3])
    brow = np.exp(-((head[:, 1] - 4.0) / 1.5) ** 2)[:, None] * np.array([0.0, 0.5, 0.05])
    deltas = np.zeros((2,) + verts.shape)
    deltas[0, :len(head)] = low
    deltas[1, :len(head)] = brow
    rig = Rig(verts, deltas, ["jawOpen", "browUp"], lm, None, fi, fo)
    return rig, face


def face_triangles(rig: Rig, face: np.ndarray) -> np.ndarray:
    """Triangles of ``rig`` with all corners in ``face``, re-indexed into ``face`` order."""
    tris = triangulate(rig.face_indices, rig.face_offsets)
    local = -np.ones(rig.n_vertices, np.int64)
    local[face] = np.arange(len(face))
    keep = (local[tris] >= 0).all(axis=1)
    return local[tris[keep]]


def smooth_field(points: np.ndarray, amplitude: float = 0.4, wavelength: float = 14.0,
                 seed: int = 0) -> np.ndarray:
    """A smooth displacement (N, 3) of size ≈ ``amplitude`` varying over ``wavelength``."""
    rng = np.random.default_rng(seed)
    k = 2 * np.pi / wavelength
    out = np.zeros((len(points), 3))
    for c in range(3):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        out[:, c] = amplitude * np.sin(k * points @ d + rng.uniform(0, 2 * np.pi))
    return out


def remesh_surface(verts: np.ndarray, tris: np.ndarray, n_points: int, seed: int = 0,
                   axis_depth: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A different mesh of (about) the same surface: ``n_points`` points spread over it
    (area-weighted samples thinned to an even spacing), triangulated by Delaunay in a
    cylindrical projection about a vertical axis ``axis_depth`` behind the surface's centre;
    triangles much longer than the typical edge are dropped.  Suits a face-like surface facing
    +z (the projection folds where the surface does, e.g. beside a nose, as real scans have
    defects too)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(verts, np.float64)
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    m = 6 * n_points
    t = rng.choice(len(tris), m, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(m)), rng.random(m)
    pts = (1 - r1)[:, None] * a[t] + (r1 * (1 - r2))[:, None] * b[t] + (r1 * r2)[:, None] * c[t]
    pts = _thin(pts, n_points)
    centre = v.mean(axis=0)
    ang = np.arctan2(pts[:, 0] - centre[0], pts[:, 2] - (centre[2] - axis_depth))
    uv = np.c_[ang * axis_depth, pts[:, 1]]
    tri = Delaunay(uv).simplices
    e = np.linalg.norm(pts[tri] - pts[np.roll(tri, 1, axis=1)], axis=2).max(axis=1)
    return pts, tri[e < 3.0 * np.median(e)]


def _thin(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` of ``points``, greedily spread (farthest-point sampling on a k-d tree seed set)."""
    tree = cKDTree(points)
    spacing = np.sqrt(_bbox_area(points) / n) * 0.8
    taken = np.zeros(len(points), bool)
    blocked = np.zeros(len(points), bool)
    for i in range(len(points)):
        if blocked[i]:
            continue
        taken[i] = True
        blocked[tree.query_ball_point(points[i], spacing)] = True
        if taken.sum() == n:
            break
    chosen = points[taken]
    if len(chosen) < n:                                   # top up from the rest
        rest = points[~taken]
        chosen = np.r_[chosen, rest[: n - len(chosen)]]
    return chosen


def _bbox_area(points: np.ndarray) -> float:
    ext = np.sort(points.max(axis=0) - points.min(axis=0))
    return float(ext[1] * ext[2]) * 1.3
