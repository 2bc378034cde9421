"""Evaluation against ground truth geometry, as in the paper's "Quantitative Evaluation".

Per frame ``t`` and vertex ``v`` of a region ``R`` the **per-vertex error** is

* ``e_v(t) = ‖x̂_v(t) − x_v(t)‖`` (cm) when the solved mesh ``x̂`` and the ground truth ``x`` share a
  topology (same rig driven by true weights, or ground-truth meshes with the rig's vertex count,
  or ground truth registered onto the rig's topology by a ``registration`` hook), else
* ``e_v(t) = dist(x̂_v(t), S(t))``, the exact distance to the ground-truth surface ``S(t)``
  (:func:`solver.geometry.meshes.surface_distance`; ``on="ground-truth"`` measures the other way, from the
  ground truth's vertices to the solved surface).

Per frame and region the report gives

* **mean error** (cm) ``= 1/|R| · Σ_{v∈R} e_v``;
* **total error** (cm²) ``= Σ_{v∈R} e_v²``. The paper reports a "total error from ground truth
  geometry" in cm² (e.g. 8.19e5 cm² without and 3.48e5 cm² with the prior for a smile) without
  defining it; cm² and the size of the numbers fit the sum of squared per-vertex distances over the
  evaluated vertices, which is what this is. It grows with the vertex count, so it only compares
  results on the same vertices; use the mean (or ``rms = √(total/|R|)``) across meshes.

Regions (:func:`default_regions`): ``face`` = the frontal face (ICT's ``idx_to_fitting_verts`` when
given, else every vertex some shape moves by more than 0.01 cm) without its outer boundary ring
(the paper excludes the vertices around the edges), ``mouth`` = face vertices that some
``jaw*``/``mouth*`` shape moves by ≥ 0.2 cm (as ``python -m solver bench``), ``eyes`` = face
vertices that some ``eyeBlink``/``eyeLook``/``eyeSquint``/``eyeWide`` shape moves by ≥ 0.2 cm.

>>> import numpy as np
>>> from solver.rig import Rig
>>> rig = Rig(np.zeros((2, 3)), np.array([[[1.0, 0, 0], [0, 2.0, 0]]]), ["jawOpen"])
>>> ev = evaluate_weights(rig, np.array([[0.5]]), np.array([[0.0]]), regions={"face": np.arange(2)})
>>> ev.errors.tolist(), ev.mean_cm().tolist(), ev.total_cm2().tolist()
([[0.5, 1.0]], [0.75], [1.25])
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import FacecapError
from .metrics import weight_vertex_errors  # noqa: F401  (part of this module's API)
from ..names import shape_key
from ..geometry.meshes import SurfaceQuery, boundary_edges, polygon_edges, triangulate


# A hook that deforms the rig's template onto a ground-truth mesh of another topology (non-rigid
# ICP; the scan-fitting work provides one): (gt_vertices (V', 3), gt_triangles (F, 3),
# template_vertices (V, 3)) -> the template deformed onto the ground truth (V, 3).
Registration = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


# ================================================================ regions
def _components(n: int, edges: np.ndarray) -> np.ndarray:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _bbox_diagonals(labels: np.ndarray, points: np.ndarray) -> np.ndarray:
    n = labels.max() + 1 if len(labels) else 0
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    np.minimum.at(lo, labels, points)
    np.maximum.at(hi, labels, points)
    return np.linalg.norm(hi - lo, axis=1)


def outer_ring(region: np.ndarray, vertices: np.ndarray, face_indices: np.ndarray,
               face_offsets: np.ndarray) -> np.ndarray:
    """Vertices of ``region`` on its outer edge (one ring), not around inner holes (eyes, mouth).

    The outside is whichever is spatially largest (bounding-box diagonal) of: the connected pieces
    of the mesh outside the region that touch it, and the mesh's own border loops that run through
    it. The ring is the region's vertices adjacent to (or on) that piece.
    """
    region = np.unique(np.asarray(region, np.int64))
    V = len(vertices)
    if len(face_offsets) < 2 or not region.size:
        return region[:0]
    inside = np.zeros(V, bool)
    inside[region] = True
    e = polygon_edges(face_indices, face_offsets)
    e = np.concatenate([e, e[:, ::-1]])
    candidates = []                                    # (diagonal, ring vertices)
    out_e = e[~inside[e[:, 0]] & ~inside[e[:, 1]]]
    lab = _components(V, out_e)
    touch = e[inside[e[:, 0]] & ~inside[e[:, 1]]]      # region vertex → outside vertex
    if len(touch):
        outside = np.flatnonzero(~inside)
        diag = _bbox_diagonals(lab[outside], vertices[outside]) if outside.size else np.zeros(0)
        for c in np.unique(lab[touch[:, 1]]):
            candidates.append((diag[c], np.unique(touch[lab[touch[:, 1]] == c, 0])))
    border = boundary_edges(face_indices, face_offsets)
    border = border[inside[border[:, 0]] & inside[border[:, 1]]]
    if len(border):
        blab = _components(V, border)
        bv = np.unique(border)
        diag = _bbox_diagonals(blab[bv], vertices[bv])
        for c in np.unique(blab[bv]):
            candidates.append((diag[c], bv[blab[bv] == c]))
    if not candidates:
        return region[:0]
    return max(candidates, key=lambda c: c[0])[1]


def default_regions(rig, vertex_indices_json: str | Path | None = None,
                    drop_outer_ring: bool = True) -> dict[str, np.ndarray]:
    """``{"face", "mouth", "eyes"}`` → sorted vertex indices of ``rig``: the rig's own regions
    (:meth:`solver.rig.Rig.vertex_region`), with the face's outer ring dropped as the paper does.

    ``vertex_indices_json``: ICT-FaceKit's ``vertex_indices.json``, whose ``idx_to_fitting_verts``
    becomes the face region (a rig loaded with it already has it).
    """
    if vertex_indices_json is not None:
        from ..rig import load_vertex_regions

        stored = load_vertex_regions(vertex_indices_json)
        if "face" in stored and stored["face"].size and stored["face"].max() >= rig.n_vertices:
            raise FacecapError(f"{vertex_indices_json}: idx_to_fitting_verts has indices outside "
                               f"the rig's {rig.n_vertices} vertices: is it for another mesh?")
        rig = rig.with_vertex_regions(**stored)
    face = np.unique(rig.vertex_region("face"))
    if drop_outer_ring:
        face = np.setdiff1d(face, outer_ring(face, rig.neutral, rig.face_indices, rig.face_offsets))
    return {"face": face, **{name: np.intersect1d(rig.vertex_region(name), face) for name in ("mouth", "eyes")}}


def read_vertex_indices(path: str | Path, key: str) -> np.ndarray:
    """One index list of a ``vertex_indices.json`` (e.g. ``idx_to_rigid_verts``)."""
    from ..fileio import read_input_json

    data = read_input_json(path, "vertex-index JSON")
    if not isinstance(data, dict) or key not in data:
        raise FacecapError(f"{path}: no {key!r} list")
    return np.asarray(data[key], np.int64)


# ================================================================ results
@dataclass
class Evaluation:
    """Per-frame, per-vertex errors of one solved take against ground truth.

    ``errors[t, j]`` (cm, float32) is the error of vertex ``vertices[j]`` (of the mesh named by
    ``on``: ``"rig"`` or ``"ground-truth"``) in frame ``frames[t]``; a row of NaN is a frame the
    solve lost. ``regions`` maps a region name to column positions into ``vertices`` (``"face"``
    is all of them). ``method`` is ``"per-vertex"`` or ``"nearest-surface"``. ``weights`` are the
    solved weights of these frames; for mesh ground truth ``gt_transforms[t]`` is the alignment
    ``(s, R, t)`` applied to ground-truth frame ``t`` (``None`` when not aligned).
    """

    label: str
    frames: np.ndarray
    times: np.ndarray
    vertices: np.ndarray
    errors: np.ndarray
    regions: dict[str, np.ndarray]
    method: str = "per-vertex"
    on: str = "rig"
    expressions: list[str] | None = None
    weights: np.ndarray | None = field(default=None, repr=False)
    gt_transforms: list | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._cache: dict = {}   # per-region statistics; ``errors`` is not modified after creation

    @property
    def lost(self) -> np.ndarray:
        if "lost" not in self._cache:
            self._cache["lost"] = (~np.isfinite(self.errors).all(1) if self.errors.size
                                   else np.zeros(len(self.frames), bool))
        return self._cache["lost"]

    def _stat(self, kind: str, region: str) -> np.ndarray:
        key = (kind, region)
        if key not in self._cache:
            if region not in self.regions:
                raise FacecapError(f"no region {region!r} (have {', '.join(self.regions)})")
            c = self.regions[region]
            if not c.size:
                self._cache[key] = np.full(len(self.frames), np.nan)
            else:
                e = self.errors[:, c].astype(np.float64)
                self._cache[key] = {"mean": lambda: e.mean(1), "total": lambda: np.einsum("ij,ij->i", e, e),
                                    "max": lambda: e.max(1)}[kind]()
        return self._cache[key]

    def mean_cm(self, region: str = "face") -> np.ndarray:
        """Mean per-vertex error (T,) in cm over ``region`` (NaN on lost frames or an empty region)."""
        return self._stat("mean", region)

    def total_cm2(self, region: str = "face") -> np.ndarray:
        """The paper's total error (T,) in cm²: the sum of squared per-vertex errors over ``region``."""
        return self._stat("total", region)

    def max_cm(self, region: str = "face") -> np.ndarray:
        """Largest per-vertex error (T,) in cm over ``region``."""
        return self._stat("max", region)

    def summary(self, rows: np.ndarray | None = None) -> dict[str, dict[str, float]]:
        """Per region: mean error (cm), mean total (cm²), RMS (cm), max (cm) over the solved frames."""
        ok = ~self.lost if rows is None else np.isin(np.arange(len(self.frames)), rows) & ~self.lost
        out = {}
        for r, c in self.regions.items():
            if not ok.any() or not c.size:
                out[r] = dict(mean_cm=np.nan, total_cm2=np.nan, rms_cm=np.nan, max_cm=np.nan, n_vertices=len(c))
                continue
            tot = self.total_cm2(r)[ok]
            out[r] = dict(mean_cm=float(self.mean_cm(r)[ok].mean()), total_cm2=float(tot.mean()),
                          rms_cm=float(np.sqrt(tot.mean() / len(c))), max_cm=float(self.max_cm(r)[ok].max()),
                          n_vertices=len(c))
        return out

    def vertex_values(self, t: int, n_vertices: int) -> np.ndarray:
        """Errors of frame position ``t`` scattered to a (n_vertices,) array (NaN off the region)."""
        out = np.full(n_vertices, np.nan)
        out[self.vertices] = self.errors[t]
        return out


def _columns(regions: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The evaluated vertices (the union, ``face`` first) and each region's column positions."""
    if not regions:
        raise FacecapError("no evaluation regions given")
    allv = np.unique(np.concatenate([np.asarray(v, np.int64) for v in regions.values()]))
    cols = {name: np.searchsorted(allv, np.unique(np.asarray(v, np.int64))) for name, v in regions.items()}
    cols.setdefault("face", np.arange(len(allv)))
    return allv, cols


# ================================================================ weights → errors
def evaluate_weights(rig, weights: np.ndarray, gt_weights: np.ndarray, regions: dict | None = None,
                     gt_rig=None, frames=None, times=None, label: str = "",
                     expressions: list[str] | None = None) -> Evaluation:
    """Evaluate solved ``weights`` (T, N) against true weights (T, N_gt) driving ``gt_rig``
    (default ``rig``; another rig of the same topology, e.g. the full set when ``rig`` is reduced).

    Parameters
    ----------
    rig : Rig
        The rig the weights were solved on.
    weights : ndarray, shape (T, N)
        Solved weights in ``rig.names`` order (NaN rows = lost frames, skipped).
    gt_weights : ndarray, shape (T, N_gt)
        True weights, in ``expressions`` order (default ``gt_rig``'s names).
    regions : dict, optional
        Region name → vertex indices (default :func:`default_regions` of ``rig``).
    gt_rig : Rig, optional
        The rig the truth drives (default ``rig``).
    frames, times : array_like, optional
        Frame numbers and times for the per-frame table.
    label : str
        Names the take in reports.
    expressions : list of str, optional
        Names of the ``gt_weights`` columns.

    Returns
    -------
    Evaluation
        Per-vertex errors per frame and their summaries per region.
    """
    if regions is None:
        regions = default_regions(rig)
    allv, cols = _columns(regions)
    W = np.asarray(weights, np.float64)
    if W.ndim != 2 or W.shape[1] != rig.n_shapes:
        raise FacecapError(f"solved weights have shape {W.shape}, expected (T, {rig.n_shapes}) for the rig")
    G = np.asarray(gt_weights, np.float64)
    n_gt = (gt_rig or rig).n_shapes
    if G.ndim != 2 or G.shape[1] != n_gt:
        raise FacecapError(f"ground-truth weights have shape {G.shape}, expected (T, {n_gt})")
    err = weight_vertex_errors(rig, W, G, allv, gt_rig)
    T = len(W)
    return Evaluation(label, np.arange(T) if frames is None else np.asarray(frames),
                      np.full(T, np.nan) if times is None else np.asarray(times, np.float64),
                      allv, err, cols, "per-vertex", "rig", expressions, W)


# ================================================================ meshes → errors
@dataclass
class Correspondences:
    """Pairs for the rigid alignment: rig vertex ``rig_index[k]`` ↔ ground-truth vertex
    ``gt_index[k]`` or ground-truth point ``gt_points[k]`` ((K, 3), or (T, K, 3) per frame)."""

    rig_index: np.ndarray
    gt_index: np.ndarray | None = None
    gt_points: np.ndarray | None = None

    def gt_side(self, t: int, gt_vertices: np.ndarray) -> np.ndarray:
        if self.gt_index is not None:
            if self.gt_index.max() >= len(gt_vertices):
                raise FacecapError(f"correspondence index {int(self.gt_index.max())} is outside the "
                                   f"ground-truth mesh's {len(gt_vertices)} vertices")
            return gt_vertices[self.gt_index]
        pts = np.asarray(self.gt_points, np.float64)
        return pts[t] if pts.ndim == 3 else pts


def align_to(gt_vertices: np.ndarray, gt_points: np.ndarray, rig_points: np.ndarray,
             with_scale: bool = False) -> tuple[np.ndarray, tuple[float, np.ndarray, np.ndarray]]:
    """``gt_vertices`` moved by the rigid (or similarity) fit ``rig_points ≈ s·R·gt_points + t``."""
    from ..geometry.align import umeyama

    if len(gt_points) < 3:
        raise FacecapError(f"alignment needs at least 3 correspondences, got {len(gt_points)}")
    s, R, t = umeyama(gt_points, rig_points, with_scale=with_scale)
    return s * gt_vertices @ R.T + t, (s, R, t)


def evaluate_meshes(rig, weights: np.ndarray, gt_meshes: Sequence[np.ndarray], gt_triangles: np.ndarray | None = None,
                    regions: dict | None = None, correspondences: Correspondences | None = None,
                    with_scale: bool = False, align: str = "auto", on: str = "rig",
                    registration: Registration | None = None, frames=None, times=None, label: str = "",
                    expressions: list[str] | None = None, method: str = "auto") -> Evaluation:
    """Evaluate solved ``weights`` (T, N) against one ground-truth mesh per frame (any topology).

    ``gt_meshes``: T arrays (V', 3) in any rigid frame (and scale, with ``with_scale``);
    ``correspondences`` align each to the solved mesh (``align="per-frame"``, the default with
    correspondences) or once from the first frame (``"once"``); ``"none"`` (the default without
    them) means the meshes are already in the rig's model space — meshes with another vertex count
    then need ``align="none"`` said explicitly. Same vertex count → per-vertex errors; otherwise ``registration``
    (if given) deforms the rig's template onto the ground truth, else the nearest-surface distance
    to ``gt_triangles`` is used. ``on="ground-truth"`` measures from the ground truth's vertices
    (``regions`` then index the ground-truth mesh) to the solved surface. ``method="nearest-surface"``
    forces surface distances even for the same topology (to compare with other topologies).
    """
    W = np.asarray(weights, np.float64)
    if W.ndim != 2 or W.shape[1] != rig.n_shapes:
        raise FacecapError(f"solved weights have shape {W.shape}, expected (T, {rig.n_shapes}) for the rig")
    if len(gt_meshes) != len(W):
        raise FacecapError(f"{len(W)} solved frames but {len(gt_meshes)} ground-truth meshes")
    if on not in ("rig", "ground-truth"):
        raise FacecapError(f"on must be 'rig' or 'ground-truth', got {on!r}")
    if align not in ("auto", "per-frame", "once", "none"):
        raise FacecapError(f"align must be auto, per-frame, once or none, got {align!r}")
    n_gt = len(gt_meshes[0]) if len(gt_meshes) else 0
    same_topology = n_gt == rig.n_vertices
    if correspondences is None and align in ("per-frame", "once"):
        raise FacecapError(f"align={align!r} needs correspondences")
    if align == "auto":
        align = "per-frame" if correspondences is not None else "none"
        if not same_topology and correspondences is None and registration is None:
            raise FacecapError(f"the ground-truth mesh has {n_gt} vertices and the rig {rig.n_vertices}: give "
                               "correspondences (vertex-index pairs) or landmark correspondences so it can be "
                               "aligned to the rig (or align='none' if it is already in the rig's space)")
    if regions is None:
        if on == "ground-truth" and not same_topology:
            raise FacecapError("on='ground-truth' needs regions given as ground-truth vertex indices")
        regions = default_regions(rig)
    allv, cols = _columns(regions)
    rig_tris = triangulate(rig.face_indices, rig.face_offsets)
    if method not in ("auto", "per-vertex", "nearest-surface"):
        raise FacecapError(f"method must be auto, per-vertex or nearest-surface, got {method!r}")
    if method == "per-vertex" and not same_topology and registration is None:
        raise FacecapError("per-vertex errors need the rig's topology (or a registration hook)")
    if method == "auto":
        method = "per-vertex" if same_topology or registration is not None else "nearest-surface"
    if method == "nearest-surface" and on == "rig" and (gt_triangles is None or not len(gt_triangles)):
        raise FacecapError("the ground-truth mesh has another topology and no faces: nearest-surface "
                           "distances need its triangles (an OBJ with 'f' lines)")
    if on == "ground-truth" and not len(rig_tris) and not same_topology:
        raise FacecapError("the rig has no faces: cannot measure distances to its surface")
    err = np.full((len(W), len(allv)), np.nan, np.float32)
    fixed, transforms = None, [None] * len(W)
    for t in range(len(W)):
        if not np.isfinite(W[t]).all():
            continue
        solved = rig.shape(W[t])
        gt = np.asarray(gt_meshes[t], np.float64)
        if len(gt) != n_gt:
            raise FacecapError(f"ground-truth mesh {t} has {len(gt)} vertices, the first {n_gt}")
        if align != "none":
            c = correspondences
            if fixed is None or align == "per-frame":
                gt, fixed = align_to(gt, c.gt_side(t, gt), solved[c.rig_index], with_scale)
            else:
                s, R, tr = fixed
                gt = s * gt @ R.T + tr
            transforms[t] = fixed
        if method == "per-vertex":
            if not same_topology:
                gt = np.asarray(registration(gt, gt_triangles, solved), np.float64)
            err[t] = np.linalg.norm(solved[allv] - gt[allv], axis=1)
        elif on == "rig":
            err[t] = SurfaceQuery(gt, gt_triangles).distance(solved[allv])
        else:
            err[t] = SurfaceQuery(solved, rig_tris).distance(gt[allv])
    T = len(W)
    return Evaluation(label, np.arange(T) if frames is None else np.asarray(frames),
                      np.full(T, np.nan) if times is None else np.asarray(times, np.float64),
                      allv, err, cols, method, on, expressions, W, transforms)


# ================================================================ grouping and reports
def expression_labels(gt_weights: np.ndarray, names: Sequence[str], threshold: float = 0.5,
                      rest: str = "(none ≥ 0.5)") -> list[str]:
    """A label per frame: the ground truth's dominant shape (sides merged: ``mouthSmile``) if its
    weight reaches ``threshold``, else ``rest``."""
    import re

    G = np.nan_to_num(np.asarray(gt_weights, np.float64))
    side_free = [re.sub(r"([._\- ]?(L|R|Left|Right))$", "", n) if shape_key(n)[1] else n for n in names]
    out = []
    for row in G:
        j = int(np.argmax(row)) if len(row) else 0
        out.append(side_free[j] if len(row) and row[j] >= threshold else rest)
    return out


def group_rows(labels: Sequence[str]) -> dict[str, np.ndarray]:
    """Label → row positions, in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(lab, []).append(i)
    return {k: np.asarray(v) for k, v in groups.items()}
