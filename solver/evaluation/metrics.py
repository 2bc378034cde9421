"""3D error metrics of solved blendshape weights against true ones, per vertex and per region.

All metrics are in the rig's model space (cm for ICT-FaceKit), so they do not depend on the
estimated head pose. The error of a frame at vertex ``v`` is the length of the displacement the
weight error causes there: ``‖Σ_i (α̂_i − α_i) B_i(v)‖``. Regions come from the rig
(:meth:`solver.rig.Rig.vertex_region`): ``face`` (the frontal face skin the paper evaluates on),
``mouth`` (jaw/mouth) and ``eyes``.

>>> import numpy as np
>>> from solver.rig import Rig
>>> rig = Rig(np.zeros((2, 3)), np.array([[[0, 0, 1.0], [0, 0, 0]]]), ["jawOpen"])
>>> weight_vertex_errors(rig, np.array([[0.5]]), np.array([[0.0]]), np.arange(2)).tolist()
[[0.5, 0.0]]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from ..errors import FacecapError

#: Frames per block when errors are computed: keeps the (frames × vertices × 3) temporary small.
CHUNK = 128


def _deltas_of(deltas: np.ndarray) -> tuple[np.ndarray, int]:
    """(N, 3V) float64 view of deltas (N, V, 3) and V."""
    deltas = np.asarray(deltas, dtype=np.float64)
    return deltas.reshape(deltas.shape[0], -1), deltas.shape[1]


def displacement_errors(deltas: np.ndarray, w_est: np.ndarray, w_true: np.ndarray,
                        chunk: int = CHUNK) -> Iterator[np.ndarray]:
    """Blocks of per-vertex error vectors (frames, V, 3) of ``(α̂ − α) · deltas``, ``chunk`` frames each."""
    D, V = _deltas_of(deltas)
    w_est, w_true = np.asarray(w_est, dtype=np.float64), np.asarray(w_true, dtype=np.float64)
    for a in range(0, len(w_est), chunk):
        yield ((w_est[a:a + chunk] - w_true[a:a + chunk]) @ D).reshape(-1, V, 3)


def weight_vertex_errors(rig, weights: np.ndarray, gt_weights: np.ndarray, vertices: np.ndarray,
                         gt_rig=None, chunk: int = 256) -> np.ndarray:
    """Per-vertex errors (T, len(vertices)) float32 between ``rig`` at ``weights`` and ``gt_rig``
    (default: the same rig) at ``gt_weights``; rows where ``weights`` has NaN are NaN.

    Both rigs must share the topology. Same rig: ``‖Σ_i (α̂_i − α_i) B_i(v)‖`` in one matrix product
    per chunk of frames (the cost is (T × N) · (N × 3|R|)).
    """
    W = np.asarray(weights, np.float64)
    G = np.asarray(gt_weights, np.float64)
    idx = np.asarray(vertices, np.int64)
    if W.shape[0] != G.shape[0]:
        raise FacecapError(f"{W.shape[0]} solved frames but {G.shape[0]} ground-truth frames")
    same = gt_rig is None or gt_rig is rig
    gt_rig = rig if same else gt_rig
    if gt_rig.n_vertices != rig.n_vertices:
        raise FacecapError(f"the ground-truth rig has {gt_rig.n_vertices} vertices, the rig "
                           f"{rig.n_vertices}: per-vertex errors need the same topology")
    Vr = len(idx)
    if same:
        D = rig.deltas[:, idx].reshape(rig.n_shapes, -1).astype(np.float64)
        offset = None
    else:
        D = np.concatenate([rig.deltas[:, idx], -gt_rig.deltas[:, idx]]).reshape(-1, 3 * Vr).astype(np.float64)
        offset = (rig.neutral[idx].astype(np.float64) - gt_rig.neutral[idx]).ravel()
    out = np.full((len(W), Vr), np.nan, np.float32)
    ok = np.flatnonzero(np.isfinite(W).all(1))
    if not np.isfinite(G[ok]).all():
        raise FacecapError("the ground-truth weights have empty (NaN) cells on frames the solve kept")
    for a in range(0, len(ok), chunk):
        rows = ok[a:a + chunk]
        X = (W[rows] - G[rows]) if same else np.hstack([W[rows], G[rows]])
        diff = X @ D
        if offset is not None:
            diff += offset
        diff = diff.reshape(len(rows), Vr, 3)
        out[rows] = np.sqrt(np.einsum("tvk,tvk->tv", diff, diff))
    return out


def shape_errors(deltas: np.ndarray, w_est: np.ndarray, w_true: np.ndarray,
                 chunk: int = CHUNK) -> tuple[float, float]:
    """(mean 3D error, mean |Δz|) over frames and the vertices of ``deltas`` (N, V, 3)."""
    V = np.asarray(deltas).shape[1]
    tot3 = totz = 0.0
    for diff in displacement_errors(deltas, w_est, w_true, chunk):
        tot3 += np.linalg.norm(diff, axis=2).sum()
        totz += np.abs(diff[:, :, 2]).sum()
    n = len(w_est) * V
    return tot3 / n, totz / n


@dataclass
class Regions:
    """Vertex sets of the metrics and their deltas (N, V_r, 3) as float64 (built once per rig)."""

    face: np.ndarray
    mouth: np.ndarray
    eyes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    face_deltas: np.ndarray = field(repr=False, default=None)
    mouth_deltas: np.ndarray = field(repr=False, default=None)

    @classmethod
    def from_rig(cls, rig) -> "Regions":
        """The rig's ``face``, ``mouth`` and ``eyes`` regions with their deltas."""
        face, mouth, eyes = (rig.vertex_region(n) for n in ("face", "mouth", "eyes"))
        return cls(face, mouth, eyes, rig.deltas[:, face].astype(np.float64),
                   rig.deltas[:, mouth].astype(np.float64))
