"""Deformation transfer (Sumner & Popović, SIGGRAPH 2004) of blendshapes onto a new neutral.

Source and target share the topology (vertex i of the template neutral ↔ vertex i of the
fitted actor neutral).  For every triangle the source deformation gradient is
``S = Ṽ V⁻¹`` with ``V = [v₂−v₁, v₃−v₁, v₄−v₁]``, ``v₄ = v₁ + n/√|n|`` (Sumner's fourth vertex
along the normal), and the target's vertices minimise

    Σ_t area_t ‖∇_t x − P_t Sᵀ_t‖²        (∇_t: the target rest triangle's gradient, P_t: its
                                            tangent-plane projector)

which is the triangle-gradient (Poisson) form of Sumner's least squares: the same minimiser as
the fourth-vertex formulation with the target's fourth vertices free (Botsch et al. 2006).  Its
matrix ``∇ᵀ A ∇`` is the cotangent Laplacian of the target neutral, the same for all shapes and
coordinates, so one sparse factorisation serves every expression.  It is singular by one
translation per connected component: one vertex per component is pinned, then the component is
translated so that its *still* vertices (where the source barely moves) match the source's
displacement — the back of a head stays put in ``jawOpen`` while the lower teeth, which all move,
follow the source teeth's mean motion.

>>> import numpy as np
>>> tris = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])          # a tetrahedron
>>> src = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> delta = np.array([[0., 0, 0], [0.5, 0, 0], [0, 0, 0], [0, 0, 0]])    # stretch one corner
>>> dt = DeformationTransfer(src, src, tris)
>>> bool(np.allclose(dt.transfer(delta), delta, atol=1e-9))              # onto itself: exact
True
>>> big = DeformationTransfer(src, 2 * src, tris).transfer(delta)         # onto a 2× copy
>>> bool(np.allclose(big, 2 * delta, atol=1e-9))
True
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..geometry.meshes import connected_components, triangulate
from ..rig import Rig


def _frames(verts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Sumner's (F, 3, 3) frames ``[v₂−v₁, v₃−v₁, n/√|n|]`` as columns."""
    v1, v2, v3 = (verts[tris[:, k]] for k in range(3))
    e1, e2 = v2 - v1, v3 - v1
    n = np.cross(e1, e2)
    n = n / np.sqrt(np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300))
    return np.stack([e1, e2, n], axis=2)


class DeformationTransfer:
    """Transfers source deformations of ``source_neutral`` onto ``target_neutral``.

    Parameters
    ----------
    source_neutral, target_neutral : (V, 3) rest shapes with the same topology.
    tris : (F, 3) triangles (triangulate polygons first: :func:`solver.geometry.meshes.triangulate`).
    min_area : triangles of the target smaller than this fraction of the mean area are left
        out (degenerate ones have no gradient).
    """

    def __init__(self, source_neutral: np.ndarray, target_neutral: np.ndarray, tris: np.ndarray,
                 min_area: float = 1e-8) -> None:
        src = np.asarray(source_neutral, dtype=np.float64)
        tgt = np.asarray(target_neutral, dtype=np.float64)
        tris = np.asarray(tris, dtype=np.int64)
        if src.shape != tgt.shape:
            raise ValueError("source and target neutrals need the same vertex count")
        n = len(tgt)
        e1 = tgt[tris[:, 1]] - tgt[tris[:, 0]]
        e2 = tgt[tris[:, 2]] - tgt[tris[:, 0]]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        s_frames = _frames(src, tris)
        s_det = np.abs(np.linalg.det(s_frames))
        keep = (area > min_area * area.mean()) & (s_det > 1e-12 * max(s_det.mean(), 1e-300))
        self.tris = tris[keep]
        self.area = area[keep]
        self.source_neutral = src
        self.src_frames_inv = np.linalg.inv(s_frames[keep])
        W = np.stack([e1[keep], e2[keep]], axis=2)                        # (F, 3, 2)
        Wt = np.swapaxes(W, 1, 2)
        Wp = np.linalg.solve(Wt @ W, Wt)                                   # (F, 2, 3)
        self.proj = W @ Wp                                                 # tangent projector
        # gradient operator: g_t = Wp_tᵀ [f₂−f₁, f₃−f₁]
        coeff = np.swapaxes(Wp, 1, 2) @ np.array([[-1.0, 1, 0], [-1, 0, 1]])  # (F, 3, 3)
        F = len(self.tris)
        rows = np.repeat(np.arange(3 * F), 3)
        cols = np.repeat(self.tris, 3, axis=0).ravel()
        self.grad = sp.csr_matrix((coeff.ravel(), (rows, cols)), shape=(3 * F, n))
        self.weights = np.repeat(self.area, 3)
        K = (self.grad.T @ sp.diags(self.weights) @ self.grad).tocsr()
        # gauge: pin one vertex per connected component
        self.labels = connected_components(self.tris, n)
        _, first = np.unique(self.labels, return_index=True)
        self.free = np.setdiff1d(np.arange(n), first)
        self.lu = sla.splu(K[self.free][:, self.free].tocsc(), permc_spec="MMD_AT_PLUS_A",
                           diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        self.n = n

    def source_gradients(self, source_delta: np.ndarray) -> np.ndarray:
        """Source deformation gradients ``S`` (F, 3, 3) of one deformation (V, 3)."""
        deformed = _frames(self.source_neutral + source_delta, self.tris)
        return deformed @ self.src_frames_inv

    def transfer(self, source_deltas: np.ndarray, progress=None) -> np.ndarray:
        """Target deltas for source deltas (V, 3) or (N, V, 3); ``progress(fraction, message)``
        (optional) is called before each one."""
        d = np.asarray(source_deltas, dtype=np.float64)
        single = d.ndim == 2
        d = d[None] if single else d
        out = np.empty_like(d)
        for k, delta in enumerate(d):
            if progress is not None:
                progress(k / len(d), f"deformation transfer, shape {k + 1} of {len(d)}")
            S = self.source_gradients(delta)
            b = self.proj @ np.swapaxes(S - np.eye(3), 1, 2)                 # P (S − I)ᵀ
            rhs = self.grad.T @ (self.weights[:, None] * b.reshape(-1, 3))
            x = np.zeros((self.n, 3))
            x[self.free] = self.lu.solve(rhs[self.free])
            out[k] = x + self._component_shift(delta, x)
        return out[0] if single else out

    def _component_shift(self, src_delta: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Per-vertex translation making each component's still vertices follow the source."""
        mag = np.linalg.norm(src_delta, axis=1)
        shift = np.zeros_like(delta)
        for c in np.unique(self.labels):
            idx = np.where(self.labels == c)[0]
            m = mag[idx]
            sigma = max(np.median(m), 1e-3 * m.max(), 1e-12)
            w = np.exp(-(m / sigma) ** 2)
            shift[idx] = (w @ (src_delta[idx] - delta[idx])) / w.sum()
        return shift


def transfer_rig(rig: Rig, target_neutral: np.ndarray, progress=None) -> Rig:
    """A rig with ``target_neutral`` and every expression of ``rig`` carried over by
    deformation transfer (same names, regions, faces, landmark vertices and stored vertex regions);
    ``progress``: see
    :meth:`DeformationTransfer.transfer`."""
    tris = triangulate(rig.face_indices, rig.face_offsets)
    dt = DeformationTransfer(rig.neutral, target_neutral, tris)
    deltas = dt.transfer(rig.deltas.astype(np.float64), progress)
    return Rig(np.asarray(target_neutral, np.float32), deltas.astype(np.float32), list(rig.names),
               rig.landmark_vertices, list(rig.regions), rig.face_indices, rig.face_offsets,
               dict(rig.vertex_regions))
