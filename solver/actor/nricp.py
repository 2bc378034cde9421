"""Optimal-step non-rigid ICP (Amberg, Romdhani & Vetter, CVPR 2007) of a template onto a surface.

Every template vertex ``i`` gets an affine transform ``X_i`` (4×3); the deformed vertex is
``[x_i, 1] X_i``.  For a decreasing stiffness ``α`` (and landmark weight ``β``) the energy

    α² Σ_edges ‖(X_i − X_j) G‖²  +  Σ_i w_i ‖[x_i,1] X_i − u_i‖²  +  β² Σ_l ‖[x_l,1] X_l − p_l‖²

is minimised exactly for fixed closest-surface-point correspondences ``u_i`` (weights ``w_i``:
0 for rejected pairs — normal angle, distance, hit on the target's rim), and correspondences are
re-found until the transforms stop changing; then ``α`` drops.  ``G = diag(1, 1, 1, γ)``.

Only ``fit_vertices`` get a data term.  The unknowns are solved on the region they span (plus
the landmark vertices, grown by ``ring`` edge rings); the transforms of the rest of each
connected template component are then the minimiser of the same stiffness energy with the
region's transforms held (a harmonic extension, one sparse solve), so the back of a head, the
mouth bag or the eye sockets follow the face smoothly and are never pulled onto the target.
(The difference to solving everything at once is that the rest does not stiffen the region's
rim during the fit; the rim has data terms, so it is small.)

The linear solves: the normal equations are SPD (a tiny pull ``ε`` towards the identity keeps
them so).  SciPy has no sparse Cholesky, so each stiffness step factors them once with SuperLU
(symmetric mode, minimum-degree ordering; 2–4 s for ICT's face region, ~8,500 vertices with
the rings = 34k unknowns, on a loaded 2-core machine) and keeps the factor as the
preconditioner of CG for the step's following iterations, whose matrices differ only where
correspondences were accepted or rejected (≈ 3–10 CG iterations per coordinate); it is
refactored when CG gets slow (``refactor_after``).  A direct LU of the whole
14,062-vertex ICT head instead took 5–15 s per iteration, and CG preconditioned by the four
coordinate blocks alone did not converge at low stiffness (the per-vertex data blocks couple
the coordinates).

>>> import numpy as np
>>> from solver.geometry.meshes import SurfaceQuery
>>> g = np.stack(np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9)), -1).reshape(-1, 2)
>>> verts = np.c_[g, np.zeros(len(g))]
>>> tris = np.array([[r * 9 + c, r * 9 + c + 1, r * 9 + c + 10] for r in range(8) for c in range(8)]
...                 + [[r * 9 + c, r * 9 + c + 10, r * 9 + c + 9] for r in range(8) for c in range(8)])
>>> target = SurfaceQuery(verts * 1.5 + [0, 0, 0.2], tris)   # a bigger, shifted plane
>>> fit = NonRigidICP().fit(verts, tris, target, landmark_vertices=[0, 8, 72, 80],
...                         landmark_points=verts[[0, 8, 72, 80]] * 1.5 + [0, 0, 0.2])
>>> bool(np.abs(fit.vertices_ - (verts * 1.5 + [0, 0, 0.2])).max() < 1e-3)
True
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..geometry.meshes import SurfaceQuery, unique_edges, vertex_adjacency, vertex_normals


@dataclass
class NricpStep:
    """What one stiffness step did: ``stiffness``, ``landmark_weight``, ``iterations``, the
    fraction of data vertices with an accepted correspondence, their median distance (template
    units), and the CG iterations spent after the step's factorisation."""

    stiffness: float
    landmark_weight: float
    iterations: int
    accepted_fraction: float
    median_distance: float
    cg_iterations: int
    seconds: float


class NonRigidICP:
    """Optimal-step non-rigid ICP; see the module docstring for the energy.

    Parameters
    ----------
    stiffness, landmark_weight : sequences of equal length, one pair per step, high → low.
        Dimensionless: the template is centred and scaled to unit RMS radius of its data
        vertices before fitting, the data term is normalised by the number of data vertices,
        the landmark term by the number of landmarks and the stiffness term by the number of
        edges.  Defaults set by hand (not swept) on the synthetic and ICT → james fits of
        ``benchmarks/bench_scan_fit.py``; ending the landmark weight at 0.5 instead of 0.1 cut
        the synthetic known answer's vertex error median from 1.7 to 1.3 mm.
    gamma : weight of the translation column in the stiffness term (Amberg's γ).
    max_iterations : correspondence updates per step at most.
    tol : a step ends when no vertex moved more than ``tol`` (fraction of the RMS radius).
    max_normal_angle_deg, max_distance : rejection of correspondences; ``max_distance`` is a
        fraction of the RMS radius (≈ 5 cm for a face → 0.1 ≈ 5 mm).
    ring : edge rings added around the data and landmark vertices to the solved region.
    cg_tol, refactor_after : CG's relative residual; the step's factorisation (CG's
        preconditioner) is redone when CG needed more than ``refactor_after`` iterations per
        coordinate.
    """

    def __init__(self, stiffness=(50.0, 20.0, 8.0, 3.0, 1.2, 0.5),
                 landmark_weight=(3.0, 2.0, 1.5, 1.0, 0.7, 0.5), gamma: float = 1.0,
                 max_iterations: int = 4, tol: float = 1e-3, max_normal_angle_deg: float = 60.0,
                 max_distance: float = 0.1, ring: int = 2, cg_tol: float = 1e-4,
                 refactor_after: int = 12) -> None:
        self.stiffness = stiffness
        self.landmark_weight = landmark_weight
        self.gamma = gamma
        self.max_iterations = max_iterations
        self.tol = tol
        self.max_normal_angle_deg = max_normal_angle_deg
        self.max_distance = max_distance
        self.ring = ring
        self.cg_tol = cg_tol
        self.refactor_after = refactor_after

    def fit(self, verts: np.ndarray, tris: np.ndarray, target: SurfaceQuery,
            fit_vertices: np.ndarray | None = None, landmark_vertices=None,
            landmark_points=None, landmark_weights=None, *, progress=None) -> "NonRigidICP":
        """Deform ``verts`` (V, 3) with triangles ``tris`` onto ``target``.

        ``fit_vertices`` (indices, default all) get closest-point terms; ``landmark_vertices`` /
        ``landmark_points`` (L,) / (L, 3) pull template vertices to target points, each scaled
        by ``landmark_weights`` (L,) if given.  Sets ``vertices_`` (V, 3), ``transforms_``
        (V, 4, 3) acting on unit coordinates, ``accepted_`` (mask over ``fit_vertices`` of the
        last accepted correspondences), ``steps_`` and ``seconds_``.  ``progress(fraction,
        message)`` (optional) is called before every stiffness step.
        """
        t0 = time.perf_counter()
        stiff = np.asarray(self.stiffness, dtype=np.float64).ravel()
        beta = np.asarray(self.landmark_weight, dtype=np.float64).ravel()
        if stiff.shape != beta.shape:
            raise ValueError("stiffness and landmark_weight need one value per step each")
        v0 = np.asarray(verts, dtype=np.float64)
        tris = np.asarray(tris, dtype=np.int64)
        n_all = len(v0)
        fit_all = np.arange(n_all) if fit_vertices is None else np.asarray(fit_vertices, np.int64)
        lm_all = np.zeros(0, np.int64) if landmark_vertices is None else np.asarray(landmark_vertices, np.int64)
        lm_pts = np.zeros((0, 3)) if landmark_points is None else np.asarray(landmark_points, np.float64)
        lm_w = np.ones(len(lm_all)) if landmark_weights is None else np.asarray(landmark_weights, np.float64)

        # the solved region and its own triangles
        region = _grow(np.union1d(fit_all, lm_all), tris, n_all, self.ring)
        local = -np.ones(n_all, np.int64)
        local[region] = np.arange(len(region))
        rtris = local[tris[(local[tris] >= 0).all(axis=1)]]
        fit_idx, lm_idx = local[fit_all], local[lm_all]
        n = len(region)

        # normalise: centre + unit RMS radius of the data vertices, so parameters are unitless
        centre = v0[fit_all].mean(axis=0)
        radius = float(np.sqrt(((v0[fit_all] - centre) ** 2).sum(axis=1).mean()))
        xh_all = np.c_[(v0 - centre) / radius, np.ones(n_all)]
        xh = xh_all[region]
        lm_unit = (lm_pts - centre) / radius

        lap = _edge_laplacian(rtris, n)
        stiff_op = sp.kron(lap / max(lap.diagonal().sum() / 2, 1), sp.diags([1, 1, 1, self.gamma ** 2]))
        X = np.tile(np.eye(4, 3), (n, 1))                       # vertex-major (4n, 3): identity
        cos_max = np.cos(np.radians(self.max_normal_angle_deg))
        flip = None
        self.steps_ = []
        accepted = np.ones(len(fit_idx), dtype=bool)
        for step, (alpha, b) in enumerate(zip(stiff, beta)):
            if progress is not None:
                progress(step / len(stiff), f"non-rigid ICP, stiffness step {step + 1} of {len(stiff)}")
            t_step = time.perf_counter()
            lu = None      # reusing the last step's factor cost as many CG iterations as it saved
            it = cg_total = 0
            med = float("nan")
            for it in range(1, self.max_iterations + 1):
                cur = _apply(xh, X)
                hit = target.closest(cur[fit_idx] * radius + centre)
                cosang = np.einsum("ij,ij->i", vertex_normals(cur, rtris)[fit_idx], hit.normals)
                if flip is None:   # a target wound the other way: flip its normals once
                    flip = bool(np.median(cosang) < 0)
                if flip:
                    cosang = -cosang
                accepted = ((cosang >= cos_max) & (hit.distances <= self.max_distance * radius)
                            & ~hit.on_boundary)
                if accepted.any():
                    med = float(np.median(hit.distances[accepted]))
                w = np.zeros(n)
                u = np.zeros((n, 3))
                w[fit_idx] = accepted / max(len(fit_idx), 1)
                u[fit_idx] = (hit.points - centre) / radius
                wl = np.zeros(n)
                ul = np.zeros((n, 3))
                if len(lm_idx):
                    c = lm_w * b ** 2 / len(lm_idx)
                    np.add.at(wl, lm_idx, c)
                    np.add.at(ul, lm_idx, c[:, None] * lm_unit)
                A, rhs = _normal_equations(xh, alpha ** 2 * stiff_op, w, u, wl, ul)
                if lu is None:
                    lu = sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                  options=dict(SymmetricMode=True))
                    X_new = lu.solve(rhs)
                else:
                    X_new, n_cg = _pcg(A, rhs, X, lu, self.cg_tol)
                    cg_total += n_cg
                    if n_cg > self.refactor_after * rhs.shape[1]:
                        lu = None                    # the matrix drifted: factor it afresh
                moved = np.abs(_apply(xh, X_new) - cur).max()
                X = X_new
                if moved < self.tol:
                    break
            self.steps_.append(NricpStep(float(alpha), float(b), it, float(accepted.mean()),
                                         med, cg_total, time.perf_counter() - t_step))

        T = _harmonic_extension(X.reshape(n, 12), region, tris, n_all).reshape(n_all, 4, 3)
        self.transforms_ = T
        self.vertices_ = np.einsum("ij,ijk->ik", xh_all, T) * radius + centre
        self.accepted_ = accepted
        self.region_ = region
        self.seconds_ = time.perf_counter() - t0
        return self


def _grow(seed: np.ndarray, tris: np.ndarray, n: int, rings: int) -> np.ndarray:
    adj = vertex_adjacency(tris, n)
    mask = np.zeros(n, dtype=bool)
    mask[seed] = True
    for _ in range(rings):
        mask |= (adj @ mask.astype(np.float64)) > 0
    return np.where(mask)[0]


def _edge_laplacian(tris: np.ndarray, n: int) -> sp.csr_matrix:
    """Graph Laplacian ``Mᵀ M`` of the node–arc incidence matrix M of the unique edges."""
    edges, _ = unique_edges(tris)
    m = len(edges)
    inc = sp.coo_matrix((np.r_[np.ones(m), -np.ones(m)],
                         (np.r_[np.arange(m), np.arange(m)], np.r_[edges[:, 0], edges[:, 1]])),
                        shape=(m, n)).tocsr()
    return (inc.T @ inc).tocsr()


def _normal_equations(xh, stiff, w, u, wl, ul, eps: float = 1e-9):
    """``A X = rhs`` (vertex-major): stiffness + per-vertex rank-1 data/landmark blocks."""
    n = len(xh)
    c = w + wl
    blocks = c[:, None, None] * xh[:, :, None] * xh[:, None, :]             # (n, 4, 4)
    r = np.repeat(np.arange(n) * 4, 16) + np.tile(np.repeat(np.arange(4), 4), n)
    k = np.repeat(np.arange(n) * 4, 16) + np.tile(np.tile(np.arange(4), 4), n)
    data = sp.coo_matrix((blocks.ravel(), (r, k)), shape=(4 * n, 4 * n))
    A = (stiff + data + eps * sp.eye(4 * n)).tocsr()
    tgt = w[:, None] * u + ul                                              # (n, 3)
    rhs = (xh[:, :, None] * tgt[:, None, :]).reshape(4 * n, 3) + eps * np.tile(np.eye(4, 3), (n, 1))
    return A, rhs


def _apply(xh: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Deformed unit-space vertices ``[x_i, 1] X_i``."""
    return (xh[:, None, :] @ X.reshape(len(xh), 4, 3))[:, 0]


def _pcg(A, rhs, x0, lu, rtol: float = 1e-4, maxiter: int = 60):
    """CG on each column, preconditioned by a factorisation of a nearby matrix."""
    M = sla.LinearOperator(A.shape, matvec=lu.solve)
    out = np.empty_like(x0)
    count = [0]

    def cb(_):
        count[0] += 1

    for c in range(rhs.shape[1]):
        out[:, c], _ = sla.cg(A, rhs[:, c], x0=x0[:, c], rtol=rtol, atol=0.0, M=M,
                              maxiter=maxiter, callback=cb)
    return out, count[0]


def _harmonic_extension(T_region: np.ndarray, region: np.ndarray, tris: np.ndarray,
                        n: int, eps: float = 1e-9) -> np.ndarray:
    """Per-vertex values (n, k): ``T_region`` on ``region``, elsewhere the minimiser of the edge
    stiffness energy Σ‖T_i − T_j‖² with the region held (vertices not connected to the region
    stay at the identity transform)."""
    out = np.tile(np.eye(4, 3).ravel(), (n, 1))
    out[region] = T_region
    free = np.setdiff1d(np.arange(n), region)
    if not len(free):
        return out
    lap = _edge_laplacian(tris, n)
    lff = lap[free][:, free] + eps * sp.eye(len(free))
    rhs = -(lap[free][:, region] @ T_region) + eps * out[free]
    out[free] = sla.splu(lff.tocsc()).solve(rhs)
    return out
