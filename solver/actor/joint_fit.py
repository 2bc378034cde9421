"""Joint identity + per-frame pose + weight refinement over many frames (a small bundle adjustment).

Energy, summed over the chosen frames ``f`` and landmarks ``l`` (px²)::

    E = Σ_f Σ_l w_l·ρ(‖π(R_f (n_l + δ_l(z) + Σ_i α_fi D_il) + t_f) − q_fl‖)
        + Σ_f prior(α_f) + identity_weight · F · ‖z‖² + gauge_weight · F · ‖S z‖²

with ``δ(z)`` the smooth identity field of :class:`solver.actor.identity.IdentityBasis` (``z`` has
prior N(0, I), so ``‖z‖²`` is its smoothness-and-magnitude regulariser, scaled by the number of
frames ``F`` so that its strength does not depend on how many frames are used), ``S z`` the
similarity part of the identity at the landmarks (translation, rotation, scale: the pose and the
distance absorb it, so it is pinned to 0 — the rig keeps its size), ``ρ`` Huber's loss
(threshold ``huber`` × a robust estimate of the pixel noise; landmark outliers), ``0 ≤ α ≤ 1``.

Solved by Levenberg–Marquardt with the per-frame unknowns (6 pose + N weights) eliminated by the
Schur complement, the classic bundle-adjustment structure: the reduced system has only the
``3·n_modes`` identity unknowns. Bounds are handled by a projected step: weights at a bound whose
gradient points outward are held for the step, the others move and are clipped into the box.

Hand-written because SciPy's ``least_squares`` cannot exploit the block-arrow structure (its
dense Jacobian for 200 frames × 59 unknowns + identity is ~27,000 × 12,000) nor the weight bounds
with a sparse Jacobian (``trf`` + bounds needs a dense or LSMR path that converged poorly here).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class FrameSet:
    """The chosen frames' data and unknowns (arrays over frames ``f``).

    ``points`` (F, 68, 2) undistorted px; ``vertices`` (F, 68) landmark vertex per frame (the jaw
    ones move in contour mode); ``R`` (F, 3, 3), ``t`` (F, 3), ``alpha`` (F, N); ``neutral_mask``
    (F,) bool: frames whose weights are held at 0 (user-given neutral frames); ``frame_weights``
    (F,) multiply each frame's landmark energy (None = 1).
    """

    points: np.ndarray
    vertices: np.ndarray
    R: np.ndarray
    t: np.ndarray
    alpha: np.ndarray
    neutral_mask: np.ndarray
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # rows of the take
    frame_weights: np.ndarray | None = None


@dataclass
class JointResult:
    """The joint fit's solution: identity coefficients ``z``, the frames it used, energy and
    reprojection per iteration, the reduced Hessian in ``z`` and the robust pixel-noise estimate."""
    z: np.ndarray
    frames: FrameSet
    energy: list[float]
    reprojection_px: list[float]   # mean landmark distance per accepted iteration
    posterior_hessian: np.ndarray  # reduced (Schur) Hessian of E in z at the solution
    noise_px: float                # robust pixel-noise estimate at the solution


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


class JointProblem:
    """Evaluation and LM steps of the energy in the module docstring for one :class:`FrameSet`."""

    def __init__(self, rig, basis, K: np.ndarray, landmark_weights: np.ndarray, prior=None,
                 identity_weight: float = 1.0, huber: float = 2.5, weight_l1: float = 0.0,
                 gauge_weight: float = 100.0) -> None:
        self.rig, self.basis, self.K = rig, basis, np.asarray(K, dtype=np.float64)
        self.lmw = np.asarray(landmark_weights, dtype=np.float64)
        self.prior, self.identity_weight, self.huber = prior, float(identity_weight), float(huber)
        self.weight_l1 = float(weight_l1)
        self.gauge = 2.0 * float(gauge_weight) * basis.similarity.T @ basis.similarity  # Hessian / F
        self.neutral = rig.neutral.astype(np.float64)

    # ------------------------------------------------------------------ geometry
    def set_frames(self, fs: FrameSet) -> None:
        """Gather the per-frame vertex data (call again when ``fs.vertices`` change)."""
        self.fs = fs
        v = fs.vertices
        self.n_v = self.neutral[v]                                           # (F, 68, 3)
        self.D_v = np.ascontiguousarray(                                     # (F, 68, 3, N)
            np.moveaxis(self.rig.deltas[:, v].astype(np.float64), 0, -1))
        self.E_v = self.basis.vertex_modes[v]                                # (F, 68, k)
        self.uniq, self.inv = np.unique(v.ravel(), return_inverse=True)

    def _model(self, z, alpha):
        Zt = np.asarray(z).reshape(3, -1).T                                   # (k, 3)
        return self.n_v + self.E_v @ Zt + (self.D_v @ alpha[:, None, :, None])[..., 0]

    def _project(self, X, R, t):
        C = np.einsum("fij,flj->fli", R, X) + t[:, None]
        inv_z = 1.0 / C[..., 2]
        uv = np.stack([self.K[0, 0] * C[..., 0] * inv_z + self.K[0, 2],
                       self.K[1, 1] * C[..., 1] * inv_z + self.K[1, 2]], axis=-1)
        return C, inv_z, uv

    def residuals(self, z, R, t, alpha) -> np.ndarray:
        """Pixel residual vectors (F, 68, 2)."""
        return self._project(self._model(z, alpha), R, t)[2] - self.fs.points

    def noise_scale(self, r: np.ndarray) -> float:
        """Robust per-coordinate pixel noise σ from landmark distances (Rayleigh median 1.1774 σ)."""
        d = np.linalg.norm(r, axis=-1)[:, self.lmw > 0]
        return max(float(np.median(d)) / 1.1774, 0.2)

    def _robust(self, r: np.ndarray, kappa: float):
        """Huber energy per landmark and IRLS weights (both include the landmark weights)."""
        d = np.linalg.norm(r, axis=-1)
        big = d > kappa
        rho = np.where(big, 2.0 * kappa * d - kappa ** 2, d * d)
        w = np.where(big, kappa / np.maximum(d, 1e-12), 1.0)
        lw = self.lmw if self.fs.frame_weights is None else self.lmw * self.fs.frame_weights[:, None]
        return rho * lw, w * lw

    def _prior(self, a: np.ndarray):
        N = len(a)
        if self.prior is None:
            return 0.0, np.zeros(N), np.zeros((N, N))
        if hasattr(self.prior, "begin_frame"):
            self.prior.begin_frame(None)  # no temporal term: the chosen frames are not consecutive
        E, g, H = self.prior.value_grad_hess(a)
        return float(E), np.asarray(g, dtype=np.float64), np.array(H, dtype=np.float64)

    def energy(self, z, R, t, alpha, kappa: float) -> float:
        rho, _ = self._robust(self.residuals(z, R, t, alpha), kappa)
        zf = np.ravel(z)
        E = float(rho.sum()) + len(alpha) * (self.identity_weight * float(zf @ zf) + 0.5 * zf @ self.gauge @ zf)
        E += self.weight_l1 * float(alpha.sum())
        for a in alpha:
            E += self._prior(a)[0]
        return E

    # ------------------------------------------------------------------ one LM step
    def normal_equations(self, z, R, t, alpha, kappa):
        """Per-frame blocks (A, B, g) and identity block (C, gz) of the Gauss–Newton system."""
        fs = self.fs
        F, N = alpha.shape
        X = self._model(z, alpha)
        C, inv_z, uv = self._project(X, R, t)
        r = uv - fs.points
        _, w = self._robust(r, kappa)
        fx, fy = self.K[0, 0], self.K[1, 1]
        P = np.zeros(C.shape[:2] + (2, 3))                                    # d uv / d C
        P[..., 0, 0], P[..., 0, 2] = fx * inv_z, -fx * C[..., 0] * inv_z ** 2
        P[..., 1, 1], P[..., 1, 2] = fy * inv_z, -fy * C[..., 1] * inv_z ** 2
        PR = np.einsum("flac,fcd->flad", P, R)                                # d uv / d X
        J = np.empty(C.shape[:2] + (2, 6 + N))
        J[..., :3] = P @ -_skew(C - t[:, None])                               # R ← exp(ω) R
        J[..., 3:6] = P
        J[..., 6:] = PR @ self.D_v
        F68, m = C.shape[1], 6 + N
        Jw = (J * w[..., None, None]).reshape(F, 2 * F68, m)
        Jf = J.reshape(F, 2 * F68, m)
        A = 2.0 * np.matmul(Jw.transpose(0, 2, 1), Jf)
        g = 2.0 * np.matmul(Jw.transpose(0, 2, 1), r.reshape(F, -1, 1))[..., 0]
        # identity block via the Kronecker structure d uv / d z[d, i] = PR[..., d] · E_v[..., i]
        T = np.matmul(Jw.reshape(F, F68, 2, m).transpose(0, 1, 3, 2), PR)     # (F, 68, m, 3)
        B = 2.0 * np.matmul(T.reshape(F, F68, 3 * m).transpose(0, 2, 1), self.E_v)
        B = B.reshape(F, m, 3 * self.basis.n_modes)
        M = (PR * w[..., None, None]).transpose(0, 1, 3, 2) @ PR             # (F, 68, 3, 3)
        Mu = np.zeros((len(self.uniq), 3, 3))
        np.add.at(Mu, self.inv, M.reshape(-1, 3, 3))
        Eu = self.basis.vertex_modes[self.uniq]
        k = Eu.shape[1]
        EE = (Eu[:, :, None] * Eu[:, None, :]).reshape(len(Eu), k * k)
        Cz = 2.0 * (Mu.reshape(-1, 9).T @ EE).reshape(3, 3, k, k).transpose(0, 2, 1, 3).reshape(3 * k, 3 * k)
        gz_pt = ((w[..., None] * r)[..., None, :] @ PR)[..., 0, :]           # (F, 68, 3)
        gu = np.zeros((len(self.uniq), 3))
        np.add.at(gu, self.inv, gz_pt.reshape(-1, 3))
        gz = 2.0 * (gu.T @ Eu).ravel()
        lam_z = 2.0 * self.identity_weight * F
        Cz[np.diag_indices_from(Cz)] += lam_z
        Cz += F * self.gauge
        gz += lam_z * np.ravel(z) + F * self.gauge @ np.ravel(z)
        for f in range(F):
            _, gp, Hp = self._prior(alpha[f])
            g[f, 6:] += gp + self.weight_l1
            A[f, 6:, 6:] += Hp
        return A, B, g, Cz, gz

    def step(self, z, R, t, alpha, kappa, damping: float):
        """A projected LM step → (z, R, t, alpha) candidates and the reduced Hessian."""
        A, B, g, Cz, gz = self.normal_equations(z, R, t, alpha, kappa)
        F, m, _ = A.shape
        N = m - 6
        ga = g[:, 6:]
        held = ((alpha <= 0.0) & (ga > 0)) | ((alpha >= 1.0) & (ga < 0)) | self.fs.neutral_mask[:, None]
        hold = np.concatenate([np.zeros((F, 6), bool), held], axis=1)
        A = np.where(hold[:, :, None] | hold[:, None, :], 0.0, A)
        ii = np.arange(m)
        scale = A[:, ii, ii].mean(1, keepdims=True)
        A[:, ii, ii] += damping * A[:, ii, ii] + 1e-9 * scale + hold                # held rows: identity
        B = np.where(hold[:, :, None], 0.0, B)
        g = np.where(hold, 0.0, g)
        Y = np.linalg.solve(A, np.concatenate([B, g[:, :, None]], axis=2))
        YB, Yg = Y[:, :, :-1], Y[:, :, -1]
        S = Cz - B.reshape(F * m, -1).T @ YB.reshape(F * m, -1)
        S[np.diag_indices_from(S)] *= 1.0 + damping
        rhs = -gz + B.reshape(F * m, -1).T @ Yg.ravel()
        dz = np.linalg.solve(S, rhs)
        dx = -Yg - YB @ dz
        Rn = np.stack([cv2.Rodrigues(dx[f, :3])[0] for f in range(F)]) @ R
        tn = t + dx[:, 3:6]
        an = np.clip(alpha + dx[:, 6:6 + N], 0.0, 1.0)
        an[self.fs.neutral_mask] = 0.0
        return z + dz.reshape(np.shape(z)), Rn, tn, an, S


def solve_joint(problem: JointProblem, fs: FrameSet, z0: np.ndarray, max_iter: int = 15,
                tol: float = 1e-4, repick=None, repick_every: int = 4, *,
                progress=None) -> JointResult:
    """Levenberg–Marquardt on :class:`JointProblem` from ``z0`` and the frames' current unknowns.

    ``repick(z, fs) -> vertices (F, 68) or None``: called every ``repick_every`` iterations to move
    the jaw-line landmarks to the current silhouette (contour mode); the energy reference restarts
    then. Stops when the relative energy decrease of an accepted step is below ``tol``.
    ``progress(fraction, message)`` (optional) is called before every iteration.
    """
    problem.set_frames(fs)
    z = np.array(z0, dtype=np.float64)
    R, t, alpha = fs.R.copy(), fs.t.copy(), fs.alpha.copy()
    alpha[fs.neutral_mask] = 0.0
    kappa = problem.huber * problem.noise_scale(problem.residuals(z, R, t, alpha))
    E = problem.energy(z, R, t, alpha, kappa)
    energies, reproj = [E], [_mean_px(problem, z, R, t, alpha)]
    damping, S = 1e-3, None
    for it in range(max_iter):
        if progress is not None:
            progress(it / max_iter, f"joint fit, iteration {it + 1} of at most {max_iter}")
        if repick is not None and it and it % repick_every == 0:
            fs.R, fs.t, fs.alpha = R, t, alpha
            new_v = repick(z, fs)
            if new_v is not None and not np.array_equal(new_v, fs.vertices):
                fs.vertices = new_v
                problem.set_frames(fs)
                E = problem.energy(z, R, t, alpha, kappa)
        for _ in range(6):
            zn, Rn, tn, an, S = problem.step(z, R, t, alpha, kappa, damping)
            En = problem.energy(zn, Rn, tn, an, kappa)
            if En < E:
                break
            damping *= 10.0
        else:
            break
        done = (E - En) < tol * E
        z, R, t, alpha, E = zn, Rn, tn, an, En
        damping = max(damping / 3.0, 1e-7)
        energies.append(E)
        reproj.append(_mean_px(problem, z, R, t, alpha))
        # IRLS: re-estimate the Huber threshold from the new residuals
        kappa_new = problem.huber * problem.noise_scale(problem.residuals(z, R, t, alpha))
        if abs(kappa_new - kappa) > 0.05 * kappa:
            kappa = kappa_new
            E = problem.energy(z, R, t, alpha, kappa)
        if done:
            break
    if S is None:
        S = problem.step(z, R, t, alpha, kappa, 0.0)[4]
    fs.R, fs.t, fs.alpha = R, t, alpha
    noise = problem.noise_scale(problem.residuals(z, R, t, alpha))
    return JointResult(z, fs, energies, reproj, S, noise)


def _mean_px(problem: JointProblem, z, R, t, alpha) -> float:
    d = np.linalg.norm(problem.residuals(z, R, t, alpha), axis=-1)
    return float(d[:, problem.lmw > 0].mean())
