"""A smooth identity offset of a rig's neutral, parameterised at its 68 landmark vertices.

The performer's neutral face is modelled as ``neutral + δ`` with ``δ`` a smooth 3D vector field.
``δ`` is a Gaussian process over the rig's neutral positions (each axis independent, a squared-
exponential kernel ``s²·exp(−‖x − y‖² / 2ℓ²)`` plus an optional shorter "detail" kernel
``(r·s)²·exp(−‖x − y‖² / 2ℓ_d²)``), observed only through its values at the landmark
vertices; everywhere else it is the GP's interpolant (kriging, the posterior mean). Writing the
landmark values in the kernel's eigenbasis ``K_LL = U Λ Uᵀ`` as ``δ_L = s·U Λ^½ z`` gives

* coefficients ``z`` (``n_modes`` per axis) whose prior is ``N(0, I)``: the regulariser is ``‖z‖²``,
  the GP's RKHS norm (smoothness and magnitude in one term);
* the extension to every vertex ``δ(v) = s·k(v, X_L) U Λ^-½ z``, which equals ``δ_L`` at the landmark
  vertices, decays to zero a few ``ℓ`` away from them (the back of the head is not dragged) and is
  bounded by ``s·‖z‖`` everywhere (RKHS bound: no ringing between landmarks);
* eigen-modes below ``rel_tol·λ_max`` are dropped: their prior amplitude is below 3 % of the
  first mode's (e.g. the difference between the upper and lower inner-lip landmarks, 1 mm apart
  on ICT: no smooth field separates them); on ICT with ℓ = 3 cm, 35 modes per axis remain.

Vertices outside the *skin* (the mesh components holding landmark vertices: eyeballs, teeth, gums,
tongue on ICT) do not deform: each such component moves rigidly with the mean offset of the
``n_anchor`` skin vertices nearest its centroid (an eyeball follows its eyelids).

Hand-written because the pieces are small and rig-specific: scikit-learn's GP regression would
refit per call and has no notion of mesh components. ``scipy.spatial.cKDTree`` finds the anchors,
``scipy.sparse.csgraph`` the components.

>>> import numpy as np
>>> from solver.rig import Rig
>>> rng = np.random.default_rng(0)
>>> rig = Rig(rng.normal(0, 4, (100, 3)), np.zeros((1, 100, 3)), ["jawOpen"], np.arange(68))
>>> basis = IdentityBasis.from_rig(rig, length_scale=3.0, detail_length_scale=None)
>>> z = rng.normal(size=(3, basis.n_modes))
>>> bool(np.allclose(basis.field(z)[rig.landmark_vertices], basis.landmark_offsets(z)))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FacecapError

#: kernel length scales (rig units; cm for ICT) and prior std of the offset. Chosen with
#: ``benchmarks/bench_actor.py``: on synthetic performers (alex_rom_3, not the test take) a
#: single smooth kernel of 4.5–6 cm was best (3D error 0.28–0.30 × the generic rig's) and the
#: added 1.5 cm detail kernel cost a little (0.32 ×: local detail can absorb expressions), but on
#: the real videos only the detail kernel let the identity take the performer's mouth and eyes
#: (single_face: reprojection 2.45 → 1.18 px vs 1.88 px; first frame's weights above the prior
#: mean 4.2 → 2.3 vs 4.1).
DEFAULT_LENGTH_SCALE = 4.5
DEFAULT_DETAIL_LENGTH_SCALE = 1.5
DEFAULT_DETAIL_RATIO = 0.5
DEFAULT_PRIOR_STD = 0.5


def mesh_components(rig) -> np.ndarray:
    """Connected-component label per vertex (0 for every vertex when the rig has no faces)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    fo, fi = np.asarray(rig.face_offsets), np.asarray(rig.face_indices)
    if len(fo) < 2 or len(fi) == 0:
        return np.zeros(rig.n_vertices, np.int64)
    sizes = np.diff(fo)
    first = np.repeat(fo[:-1], sizes)
    # edge from every corner to the next corner of its polygon (cyclic)
    pos = np.arange(len(fi)) - first
    nxt = first + (pos + 1) % np.repeat(sizes, sizes)
    A = sp.coo_matrix((np.ones(len(fi)), (fi, fi[nxt])), shape=(rig.n_vertices,) * 2)
    _, labels = connected_components(A, directed=False)
    return labels.astype(np.int64)


@dataclass
class IdentityBasis:
    """Linear map from identity coefficients ``z`` (3, n_modes) to vertex offsets.

    ``landmark_modes`` (68, n_modes): ``δ_L[:, axis] = landmark_modes @ z[axis]``;
    ``vertex_modes`` (V, n_modes): ``δ[:, axis] = vertex_modes @ z[axis]`` (skin by kriging, other
    components rigidly); ``skin`` (V,) bool; ``length_scale``, ``prior_std`` as built;
    ``similarity`` (7, 3·n_modes): the least-squares similarity part of ``δ_L`` (translation,
    rotation and scale, each in rig units of displacement at the landmarks' RMS radius) as a
    linear function of ``z.ravel()`` — the part the pose and the distance absorb.
    """

    landmark_modes: np.ndarray
    vertex_modes: np.ndarray
    skin: np.ndarray
    length_scale: float
    prior_std: float
    similarity: np.ndarray

    @property
    def n_modes(self) -> int:
        return self.landmark_modes.shape[1]

    @property
    def n_params(self) -> int:
        return 3 * self.n_modes

    @classmethod
    def from_rig(cls, rig, length_scale: float = DEFAULT_LENGTH_SCALE,
                 prior_std: float = DEFAULT_PRIOR_STD,
                 detail_length_scale: float | None = DEFAULT_DETAIL_LENGTH_SCALE,
                 detail_ratio: float = DEFAULT_DETAIL_RATIO, rel_tol: float = 1e-3,
                 n_anchor: int = 30) -> "IdentityBasis":
        """Build the basis from the rig's neutral and landmark vertices (see module docstring).

        ``detail_length_scale`` adds a second, shorter kernel with std ``detail_ratio·prior_std``
        (local detail such as the mouth's width relative to the nose)."""
        if rig.landmark_vertices is None:
            raise FacecapError("actor calibration needs the rig's 68 landmark vertices "
                               "(pass --landmark-vertices FILE)")
        kernels = [(float(length_scale), 1.0)]
        if detail_length_scale:
            kernels.append((float(detail_length_scale), float(detail_ratio)))
        if not length_scale > 0 or not prior_std > 0 or any(not (l > 0) for l, _ in kernels):
            raise FacecapError("identity length scale and prior std must be positive")
        X = rig.neutral.astype(np.float64)
        lm = np.asarray(rig.landmark_vertices)
        XL = X[lm]
        K = _kernel(XL, XL, kernels)
        lam, U = np.linalg.eigh(K)
        keep = lam > rel_tol * lam[-1]
        lam, U = lam[keep], U[:, keep]
        landmark_modes = prior_std * U * np.sqrt(lam)
        coef = prior_std * U / np.sqrt(lam)          # (68, n): k(v, X_L) @ coef = vertex row
        labels = mesh_components(rig)
        skin = np.isin(labels, np.unique(labels[lm]))
        vertex_modes = np.zeros((rig.n_vertices, coef.shape[1]))
        skin_idx = np.flatnonzero(skin)
        for a in range(0, len(skin_idx), 8192):  # chunks keep the (chunk, 68) kernel small
            idx = skin_idx[a:a + 8192]
            vertex_modes[idx] = _kernel(X[idx], XL, kernels) @ coef
        vertex_modes[lm] = landmark_modes  # exact (kriging interpolates) up to rounding
        _rigid_components(vertex_modes, X, labels, skin, n_anchor)
        return cls(landmark_modes, vertex_modes, skin, float(length_scale), float(prior_std),
                   _similarity_functionals(XL, landmark_modes))

    # -------------------------------------------------------------- evaluation
    def landmark_offsets(self, z: np.ndarray) -> np.ndarray:
        """Offsets (68, 3) at the landmark vertices."""
        return self.landmark_modes @ np.asarray(z, dtype=np.float64).reshape(3, -1).T

    def offsets_at(self, vertices: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Offsets (..., 3) at the given vertex indices."""
        return self.vertex_modes[vertices] @ np.asarray(z, dtype=np.float64).reshape(3, -1).T

    def field(self, z: np.ndarray) -> np.ndarray:
        """Offsets (V, 3) at every vertex."""
        return self.vertex_modes @ np.asarray(z, dtype=np.float64).reshape(3, -1).T

    def project(self, landmark_offsets: np.ndarray, ridge: float = 1e-9) -> np.ndarray:
        """Coefficients z (3, n_modes) whose landmark offsets best match (68, 3) offsets."""
        A = self.landmark_modes
        G = A.T @ A + ridge * np.eye(A.shape[1])
        return np.linalg.solve(G, A.T @ np.asarray(landmark_offsets, dtype=np.float64)).T


def similarity_basis(XL: np.ndarray) -> np.ndarray:
    """(3·L, 7) infinitesimal similarity motions of points XL (L, 3), axis-major like ``z``:
    3 translations, 3 rotations and 1 scale, each scaled to the points' RMS radius."""
    c = XL - XL.mean(0)
    r = np.sqrt((c * c).sum(1).mean())
    L = len(XL)
    cols = []
    for d in range(3):
        e = np.zeros((L, 3))
        e[:, d] = 1.0
        cols.append(e)
    for d in range(3):
        w = np.zeros(3)
        w[d] = 1.0 / r
        cols.append(np.cross(w, c))
    cols.append(c / r)
    return np.stack([col.T.ravel() for col in cols], axis=1)


def _similarity_functionals(XL: np.ndarray, landmark_modes: np.ndarray) -> np.ndarray:
    S = similarity_basis(XL)                                          # (3L, 7)
    G = np.kron(np.eye(3), landmark_modes)                            # vec(δ_L) = G z, axis-major
    return np.linalg.lstsq(S, G, rcond=None)[0]                       # (7, 3k)


def _kernel(A: np.ndarray, B: np.ndarray, kernels) -> np.ndarray:
    """Σ_j ratio_j² · exp(−‖a − b‖² / 2ℓ_j²) for ``kernels`` = [(ℓ_j, ratio_j), ...]."""
    if np.isscalar(kernels):
        kernels = [(float(kernels), 1.0)]
    d2 = np.maximum((A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T, 0.0)
    return sum(ratio ** 2 * np.exp(-d2 / (2.0 * ell ** 2)) for ell, ratio in kernels)


def _rigid_components(vertex_modes: np.ndarray, X: np.ndarray, labels: np.ndarray,
                      skin: np.ndarray, n_anchor: int) -> None:
    """Non-skin components move rigidly with the skin vertices nearest their centroid (in place)."""
    from scipy.spatial import cKDTree

    skin_idx = np.flatnonzero(skin)
    if skin_idx.size == len(X):
        return
    tree = cKDTree(X[skin_idx])
    k = min(n_anchor, len(skin_idx))
    for c in np.unique(labels[~skin]):
        members = np.flatnonzero(labels == c)
        _, near = tree.query(X[members].mean(0), k=k)
        vertex_modes[members] = vertex_modes[skin_idx[np.atleast_1d(near)]].mean(0)
