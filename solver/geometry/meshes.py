"""Triangle-mesh helpers (scan fitting, evaluation, rendering): triangulation, edges, components,
normals, and the closest point on / exact distance to a mesh *surface* (not just the nearest vertex).

Hand-written where no installed library does it: SciPy has the k-d tree (``cKDTree``) and the
sparse graph tools used here, but no point-to-triangle projection; the projection follows
Ericson, *Real-Time Collision Detection* (2005), §5.1.5, vectorised over all query points.

:meth:`SurfaceQuery.closest` (the non-rigid ICP's hot loop) tests the ``k`` triangles nearest by
centroid. :meth:`SurfaceQuery.distance` (evaluation) is exact: the nearest vertex gives an upper
bound ``d``; centroid trees per triangle-size class propose candidates in order; a triangle's
bounding sphere bounds its distance from below, so only candidates that could beat ``d`` get the
exact test, and the candidate list widens until its k-th centroid is provably too far to matter.

>>> import numpy as np
>>> tris = triangulate(np.array([0, 1, 2, 3]), np.array([0, 4]))
>>> tris.tolist()
[[0, 1, 2], [0, 2, 3]]
>>> square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
>>> surf = SurfaceQuery(square, tris)
>>> hit = surf.closest([[0.25, 0.5, 2.0], [2.0, 0.5, 0.0]])
>>> hit.points.round(3).tolist(), hit.distances.round(3).tolist(), hit.on_boundary.tolist()
([[0.25, 0.5, 0.0], [1.0, 0.5, 0.0]], [2.0, 1.0], [False, True])
>>> surface_distance(np.array([[0.2, 0.2, 0.5], [2.0, 0.0, 0.0]]), square, tris).round(6).tolist()
[0.5, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc
from scipy.spatial import cKDTree


def triangulate(face_indices: np.ndarray, face_offsets: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons (tris, quads, n-gons) given as flat indices + offsets → (F, 3)."""
    fi = np.asarray(face_indices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    sizes = np.diff(fo)
    if np.any(sizes < 3):
        raise ValueError("every polygon needs at least 3 corners")
    n_tris = sizes - 2
    poly = np.repeat(np.arange(len(sizes)), n_tris)
    # k-th triangle of a polygon: corners (0, k+1, k+2) of that polygon
    k = np.arange(n_tris.sum()) - np.repeat(np.cumsum(n_tris) - n_tris, n_tris)
    start = fo[:-1][poly]
    return np.stack([fi[start], fi[start + k + 1], fi[start + k + 2]], axis=1)


def unique_edges(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (E, 2) sorted pairs, use count (E,))`` of a triangle list."""
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.sort(e, axis=1)
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


def vertex_adjacency(tris: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency (no diagonal)."""
    edges, _ = unique_edges(tris)
    a = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices,) * 2)
    return (a + a.T).tocsr()


def connected_components(tris: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component label (V,) of every vertex (isolated vertices get their own label)."""
    return _cc(vertex_adjacency(tris, n_vertices), directed=False)[1]


def components_holding(tris: np.ndarray, n_vertices: int, vertices) -> np.ndarray:
    """Mask (V,) of the vertices in the connected parts of the mesh that hold any of ``vertices``
    (for a rig's landmark vertices: its skin, not separate eyeballs, teeth or mouth socket)."""
    label = connected_components(tris, n_vertices)
    return np.isin(label, label[np.asarray(vertices)])


def boundary_vertex_mask(tris: np.ndarray, n_vertices: int) -> np.ndarray:
    """True for vertices on an edge used by one triangle only (the rim of an open surface)."""
    edges, counts = unique_edges(tris)
    mask = np.zeros(n_vertices, dtype=bool)
    mask[edges[counts == 1].ravel()] = True
    return mask


def face_normals(verts: np.ndarray, tris: np.ndarray, unit: bool = True) -> np.ndarray:
    """Per-triangle normals (right-hand rule); area-weighted (length = 2·area) unless ``unit``."""
    v = np.asarray(verts, dtype=np.float64)
    n = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    if unit:
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n


def vertex_normals(verts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Unit vertex normals: area-weighted mean of the incident triangle normals; vertices on no
    triangle get (0, 0, 1)."""
    fn = face_normals(verts, np.asarray(tris, np.int64), unit=False)
    vn = np.zeros((len(verts), 3))
    for k in range(3):
        np.add.at(vn, np.asarray(tris, np.int64)[:, k], fn)
    length = np.linalg.norm(vn, axis=1)
    vn[length == 0] = (0.0, 0.0, 1.0)
    length[length == 0] = 1.0
    return vn / length[:, None]


def polygon_edges(face_indices: np.ndarray, face_offsets: np.ndarray) -> np.ndarray:
    """Directed edges (E, 2) of every polygon, each corner to the next (wrapping)."""
    fi = np.asarray(face_indices, np.int64)
    fo = np.asarray(face_offsets, np.int64)
    n = np.diff(fo)
    pos = np.arange(len(fi))
    start = np.repeat(fo[:-1], n)
    nxt = pos + 1
    last = nxt == start + np.repeat(n, n)
    nxt[last] = start[last]
    return np.stack([fi[pos], fi[nxt]], 1)


def boundary_edges(face_indices: np.ndarray, face_offsets: np.ndarray) -> np.ndarray:
    """Undirected edges (B, 2) used by exactly one polygon (the mesh's open borders)."""
    e = np.sort(polygon_edges(face_indices, face_offsets), axis=1)
    if not len(e):
        return e
    n = int(e.max()) + 1
    uniq, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    once = uniq[counts == 1]
    return np.stack([once // n, once % n], 1)


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of the closest point to each ``p`` on triangle (a, b, c).

    Ericson's region tests, vectorised; coordinates of points on an edge or vertex are exact
    zeros, which :class:`SurfaceQuery` uses to tell boundary hits.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        bary = np.stack([va, vb, vc], axis=1) / np.where(denom == 0, 1.0, denom)[:, None]
        # later assignments win: the region tests are applied from last to first
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bary = _set(bary, (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 0, 1 - t_bc, t_bc)
        t_ac = d2 / (d2 - d6)
        bary = _set(bary, (vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t_ac, 0, t_ac)
        bary = _set(bary, (d6 >= 0) & (d5 <= d6), 0, 0, 1)
        t_ab = d1 / (d1 - d3)
        bary = _set(bary, (vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t_ab, t_ab, 0)
        bary = _set(bary, (d3 >= 0) & (d4 <= d3), 0, 1, 0)
        bary = _set(bary, (d1 <= 0) & (d2 <= 0), 1, 0, 0)
    return np.nan_to_num(bary, nan=1.0 / 3.0)


def closest_points_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point (N, 3) to each ``p`` on triangle (a, b, c).

    >>> z = np.zeros((1, 3)); x = np.array([[1., 0, 0]]); y = np.array([[0., 1, 0]])
    >>> closest_points_on_triangles(np.array([[-1., -1, 3]]), z, x, y).tolist()
    [[0.0, 0.0, 0.0]]
    """
    bary = closest_on_triangles(p, a, b, c)
    return bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def _set(bary: np.ndarray, mask: np.ndarray, u, v, w) -> np.ndarray:
    if not mask.any():
        return bary
    vals = [np.broadcast_to(np.asarray(x, dtype=np.float64), mask.shape)[mask] for x in (u, v, w)]
    bary[mask] = np.stack(vals, axis=1)
    return bary


@dataclass
class SurfaceHit:
    """Closest points on a surface: ``points`` (N, 3), ``distances`` (N,), ``triangles`` (N,),
    ``normals`` (N, 3) unit normals of the hit triangles, ``on_boundary`` (N,) hit on the rim."""

    points: np.ndarray
    distances: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    on_boundary: np.ndarray


class _Bucket:
    """Triangles of similar size: a centroid KD-tree, their radii and the largest radius."""

    def __init__(self, index: np.ndarray, centroids: np.ndarray, radii: np.ndarray, k: int) -> None:
        from scipy.spatial import cKDTree

        self.index, self.radii = index, radii
        self.radius = float(radii.max())
        self.tree = cKDTree(centroids)
        self.k = int(min(k, len(index)))


class SurfaceQuery:
    """Closest points on a triangle mesh surface.

    Candidate triangles are the ``k`` nearest by centroid (``cKDTree``), each projected exactly;
    ``k`` = 12 finds the true closest triangle on scan-like meshes (regular triangles) — the
    unit test against brute force checks it.
    """

    def __init__(self, verts: np.ndarray, tris: np.ndarray, k: int = 12) -> None:
        self.verts = np.asarray(verts, dtype=np.float64)
        self.tris = np.asarray(tris, dtype=np.int64)
        if self.tris.ndim != 2 or self.tris.shape[1] != 3 or not len(self.tris):
            raise ValueError("a surface query needs at least one triangle (F, 3)")
        self._buckets = self._vertex_tree = None          # built by the first distance() call
        self.k = int(min(k, len(self.tris)))
        self.tree = cKDTree(self.verts[self.tris].mean(axis=1))
        self.normals = face_normals(self.verts, self.tris)
        edges, counts = unique_edges(self.tris)
        n = len(self.verts)
        rim_keys = edges[counts == 1, 0] * n + edges[counts == 1, 1]
        bvert = boundary_vertex_mask(self.tris, n)
        # boundary flag of the edge opposite each corner, and of each corner itself
        opp = np.zeros((len(self.tris), 3), dtype=bool)
        for k, (i, j) in enumerate([(1, 2), (2, 0), (0, 1)]):
            pairs = np.sort(self.tris[:, [i, j]], axis=1)
            opp[:, k] = np.isin(pairs[:, 0] * n + pairs[:, 1], rim_keys)
        self._edge_opposite_on_rim = opp
        self._corner_on_rim = bvert[self.tris]

    def closest(self, points) -> SurfaceHit:
        """The closest surface point to each query point."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        _, cand = self.tree.query(p, k=self.k)
        cand = np.asarray(cand).reshape(len(p), self.k)
        pk = np.repeat(p, self.k, axis=0)
        t = cand.ravel()
        corners = self.verts[self.tris[t]]
        bary = closest_on_triangles(pk, corners[:, 0], corners[:, 1], corners[:, 2])
        q = np.einsum("ij,ijk->ik", bary, corners)
        d = np.linalg.norm(q - pk, axis=1).reshape(len(p), self.k)
        best = np.argmin(d, axis=1)
        rows = np.arange(len(p)) * self.k + best
        tri = t[rows]
        b = bary[rows]
        rim = ((b == 0) & self._edge_opposite_on_rim[tri]).any(axis=1)
        rim |= ((b == 1) & self._corner_on_rim[tri]).any(axis=1)
        return SurfaceHit(q[rows], d[np.arange(len(p)), best], tri, self.normals[tri], rim)

    def _size_classes(self, n_buckets: int = 4, k: int = 16):
        """Triangles grouped into up to four size classes (radius halving each time), so a few
        large triangles elsewhere on the mesh do not widen the search for every point."""
        corners = self.verts[self.tris]                             # (F, 3, 3)
        centroids = corners.mean(1)
        radius = np.linalg.norm(corners - centroids[:, None], axis=2).max(1)
        r_max = max(float(radius.max()), 1e-12)
        level = np.clip(np.floor(np.log2(r_max / np.maximum(radius, 1e-300))), 0, n_buckets - 1).astype(int)
        buckets = []
        for j in reversed(range(n_buckets)):  # smallest triangles first: they give a tight bound early
            idx = np.flatnonzero(level == j)
            if idx.size:
                buckets.append(_Bucket(idx, centroids[idx], radius[idx], k))
        return buckets, cKDTree(self.verts[np.unique(self.tris)])

    def _dist(self, points: np.ndarray, tri: np.ndarray) -> np.ndarray:
        t = self.tris[tri]
        v = self.verts
        q = closest_points_on_triangles(points, v[t[:, 0]], v[t[:, 1]], v[t[:, 2]])
        return np.linalg.norm(points - q, axis=1)

    def _refine(self, d: np.ndarray, p: np.ndarray, rows: np.ndarray, cand: np.ndarray,
                bound: np.ndarray, b: _Bucket) -> None:
        """Lower ``d[rows]`` by the candidates (bucket-local ids) whose lower ``bound`` beats it."""
        live = bound < d[rows]
        if live.any():
            dd = self._dist(p[rows[live]], b.index[cand[live]])
            np.minimum.at(d, rows[live], dd)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Exact distance (P,) from each point to the surface (see the module docstring)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if self._buckets is None:
            self._buckets, self._vertex_tree = self._size_classes()
        d, _ = self._vertex_tree.query(p, k=1)   # a vertex lies on the surface: an upper bound
        for b in self._buckets:
            # only points this size class could improve: its nearest centroid within d + radius
            near, _ = b.tree.query(p, k=1)
            rows = np.flatnonzero(near - b.radius < d)
            k, done = b.k, 0
            while rows.size:
                cd, ci = b.tree.query(p[rows], k=k)
                cd, ci = cd.reshape(len(rows), -1), ci.reshape(len(rows), -1)
                self._refine(d, p, np.repeat(rows, k - done), ci[:, done:].ravel(),
                             (cd[:, done:] - b.radii[ci[:, done:]]).ravel(), b)
                if k == len(b.index):
                    break
                # a triangle beyond the k-th centroid is at least cd_k − radius away: widen the
                # search where that could still beat d
                rows = rows[cd[:, -1] - b.radius < d[rows]]
                done, k = k, min(4 * k, len(b.index))
        return d


def surface_distance(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray, k: int = 16) -> np.ndarray:
    """Exact distance (P,) from ``points`` (P, 3) to the triangle mesh ``(vertices, triangles)``."""
    return SurfaceQuery(vertices, triangles).distance(points)
