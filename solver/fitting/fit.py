"""Blendshape weight fit: bounded 0 ≤ α ≤ 1, 2D reprojection energy plus a prior term.

Energy (paper, "2D Objective Function", with optional per-landmark weights ``w_l``)::

    E(α) = Σ_l w_l ‖Π(K [R|t] (B0 + Σ_i α_i B_i)^(l)) − q_l‖²  +  prior.E(α)

Prior-term protocol (every prior in :mod:`solver.prior.terms` implements it)::

    value_grad_hess(alpha (N,)) -> (E: float, grad (N,), hess (N, N) positive semi-definite approx)
    begin_frame(previous_alpha (N,) | None)   # optional: called by the tracker once per frame,
                                              # None on the first frame after a (re)start

The prior's energy is added to the pixel energy as is (units px²), so its weight (λ) lives in the
prior object. :class:`solver.prior.terms.RidgePrior` is the reference implementation.

Why a hand-written solver: the problem is small (N ≈ 53 bounded unknowns, 136 residuals) and
nearly quadratic (the perspective division is the only non-linearity), but SciPy's bounded
solvers spend milliseconds of Python overhead per frame on it. ``benchmarks/bench_online.py
--compare-scipy`` (ICT rig, ridge prior, warm start, analytic Jacobians) printed 0.90 ms per frame
here vs 49 ms for ``least_squares(method='trf')`` and 34 ms for ``L-BFGS-B``, at the same energy.
Here each Gauss–Newton step's box-constrained quadratic is solved by a primal–dual active-set
method (:mod:`solver.fitting.box_qp`: a few small Cholesky solves; projected Newton as a fallback); warm-started frames
usually take one Gauss–Newton step and two or three cheap chord steps that reuse its Cholesky
factor until the step-size convergence test passes (see :func:`_gauss_newton`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.rotations import rotation_matrix
from .box_qp import factorised_box_qp, resolve_box_qp


@dataclass
class FitResult:
    """Result of :func:`fit_weights`: weights, total/data/prior energy, iterations, projected landmarks."""

    alpha: np.ndarray
    energy: float
    data_energy: float
    prior_energy: float
    n_iter: int
    projected: np.ndarray


class LandmarkBasis:
    """Model-space landmark vertices in the planar layout the fits use: ``b0`` (3, L), ``dp`` (3, N, L).

    Build it once per set of landmark vertices and pass it as ``basis=`` to skip the per-call
    re-layout of ``neutral``/``deltas``.
    """

    def __init__(self, neutral: np.ndarray, deltas: np.ndarray) -> None:
        self.N, self.L = deltas.shape[0], deltas.shape[1]
        self.b0 = np.ascontiguousarray(np.asarray(neutral, dtype=np.float64).T)
        self.dp = np.ascontiguousarray(np.moveaxis(np.asarray(deltas), 2, 0), dtype=np.float64)
        self.dpn = np.ascontiguousarray(self.dp.transpose(1, 0, 2).reshape(self.N, 3 * self.L))  # (N, 3L)


class _Landmarks:
    """A landmark basis plus one frame's data (planar pixels, weights, intrinsics)."""

    def __init__(self, neutral, deltas, points, K, landmark_weights, basis: LandmarkBasis | None = None) -> None:
        basis = basis if basis is not None else LandmarkBasis(neutral, deltas)
        self.N, self.L, self.b0, self.dp, self.dpn = basis.N, basis.L, basis.b0, basis.dp, basis.dpn
        self.q = np.asarray(points, dtype=np.float64).T.ravel()  # (2L,) = [u..., v...]
        self.fx, self.fy, self.cx, self.cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        self.sw = None
        if landmark_weights is not None:
            self.sw = np.tile(np.sqrt(np.asarray(landmark_weights, dtype=np.float64)), 2)

    def camera_basis(self, R: np.ndarray) -> np.ndarray:
        """Deltas rotated into camera space, (3, N, L)."""
        return (R @ self.dp.reshape(3, -1)).reshape(3, self.N, self.L)

    def residual(self, P: np.ndarray):
        """Weighted residuals (2L,), pixels (2L,) and normalised coords of camera-space points P (3, L)."""
        inv_z = 1.0 / P[2]
        xn, yn = P[0] * inv_z, P[1] * inv_z
        uv = np.concatenate([self.fx * xn + self.cx, self.fy * yn + self.cy])
        r = uv - self.q
        return (r if self.sw is None else r * self.sw), uv, xn, yn, inv_z

    def point_gradient(self, r: np.ndarray, xn, yn, inv_z) -> np.ndarray:
        """``Jᵀr`` per camera-space point, (3, L): lets the fits form the gradient without J."""
        L = self.L
        a, b = r[:L] * (self.fx * inv_z), r[L:] * (self.fy * inv_z)
        if self.sw is not None:
            a, b = a * self.sw[:L], b * self.sw[L:]
        return np.stack([a, b, -(a * xn + b * yn)])

    def shape_jacobian(self, J: np.ndarray, cd: np.ndarray, xn, yn, inv_z) -> None:
        """Fill J (N, 2L) with d(pixels)/dα for camera-space deltas cd (3, N, L)."""
        L = self.L
        J[:, :L] = (cd[0] - cd[2] * xn) * (self.fx * inv_z)
        J[:, L:] = (cd[1] - cd[2] * yn) * (self.fy * inv_z)


class _Eval:
    """Energy terms at one point of the Gauss–Newton loop; the Jacobian is built only when asked
    for (the last accepted point of a fit never needs it)."""

    __slots__ = ("state", "r", "_jac", "_J", "_gfn", "uv", "Ed", "Ep", "gp", "Hp", "E")

    def __init__(self, state, r, jac, uv, prior, alpha, gfn=None):
        self.state, self.r, self._jac, self._J, self._gfn, self.uv = state, r, jac, None, gfn, uv
        self.Ed = float(r @ r)
        if prior is None:
            self.Ep, self.gp, self.Hp = 0.0, None, None
        else:
            Ep, self.gp, self.Hp = prior.value_grad_hess(alpha)
            self.Ep = float(Ep)
        self.E = self.Ed + self.Ep
        if not np.isfinite(self.E):  # e.g. a step that put points behind the camera: reject it
            self.E = np.inf

    @property
    def J(self) -> np.ndarray:
        if self._J is None:
            self._J = self._jac()
        return self._J

    @property
    def Jr(self) -> np.ndarray:
        """``J @ r`` (half the data-energy gradient), without building J when it is not there."""
        return self._J @ self.r if self._J is not None or self._gfn is None else self._gfn()


def _gauss_newton(evaluate, state, x_of, retract, n_pose: int, lo, hi, max_iter: int, tol: float,
                  damping: float, max_chord: int = 4) -> tuple[_Eval, int]:
    """Box-constrained Gauss–Newton with backtracking, shared by the two fits.

    ``evaluate(state) -> _Eval``; ``x_of(state)`` is the QP variable vector of a state;
    ``retract(state, step)`` applies a step. The prior acts on the last N entries (the weights).

    Convergence: after a full (not backtracked) Gauss–Newton step, up to ``max_chord`` chord
    steps follow: steps along the true gradient at the new point (``Jᵀr`` formed without J) that
    reuse the iteration's Gauss–Newton Hessian, active set and Cholesky factor, so each costs a
    residual, a gradient and two triangular solves instead of a Jacobian, ``JJᵀ`` and a box QP.
    The fit has converged when the next step would move no weight by more than ``tol`` and no
    landmark, through the pose, by more than ``POSE_PX_PER_WEIGHT·tol`` px (that last small step
    is not taken), or when, from the second chord step on, the a-posteriori bound of a linearly
    converging iteration, ``size·ρ/(1 − ρ)`` with ``ρ`` the ratio of the last two chord step
    sizes, is below ``tol``. A Newton-type step estimates the distance to the minimiser, so the result is
    within about ``tol`` of it, and the weights are a continuous function of the landmarks up to
    about ``tol``. (The earlier rule, "stop when the energy decrease is below ``tol·E``", stopped
    at different iterates for landmarks 1e-4 px apart: the tracker's weights jumped by up to 7e-4,
    ``tests/solver/tracking/test_tracker.py::test_weights_are_continuous_in_the_landmarks``.) When chord steps stop
    contracting (or would raise the energy), a new Gauss–Newton iteration starts. ``tol = 0``
    iterates to ``max_iter`` Gauss–Newton steps (or until the step vanishes). Returns the final
    point and the number of Gauss–Newton iterations.
    """
    ev = evaluate(state)
    n_iter = 0
    for n_iter in range(1, max_iter + 1):
        if not np.isfinite(ev.E):
            break
        J = ev.J
        grad = 2.0 * (J @ ev.r)
        H = 2.0 * (J @ J.T)
        if ev.gp is not None:
            grad[n_pose:] += ev.gp
            H[n_pose:, n_pose:] += ev.Hp
        H.flat[:: len(H) + 1] += damping * (np.trace(H) / len(H) + 1e-12) + 1e-12
        x0 = x_of(ev.state)
        x1, qs = factorised_box_qp(H, grad - H @ x0, x0, lo, hi)
        step = x1 - x0
        for n_halve in range(8):  # backtrack if the non-linearity makes the step overshoot
            cand = evaluate(retract(ev.state, step))
            if cand.E <= ev.E + 1e-12 * max(ev.E, 1.0) and np.isfinite(cand.E):
                break
            step *= 0.5
        else:
            break
        ev = cand
        size = _step_size(step, J, n_pose)
        if size < 1e-10 or (tol > 0 and size <= tol):
            break
        if tol <= 0 or n_halve > 0:
            continue
        converged = False
        for k in range(max_chord):
            x = x_of(ev.state)
            g = 2.0 * ev.Jr  # the true gradient: a stale one would move the fixed point
            if ev.gp is not None:
                g[n_pose:] += ev.gp
            chord, qs = resolve_box_qp(H, g, x, lo, hi, qs)
            new_size = _step_size(chord, J, n_pose)
            if new_size <= tol:  # the point is within ~tol of the minimiser: done
                converged = True
                break
            if new_size > 0.5 * size:  # not contracting: a fresh Jacobian is needed
                break
            cand = evaluate(retract(ev.state, chord))
            if not (cand.E <= ev.E + 1e-12 * max(ev.E, 1.0)):
                break
            rho = new_size / size  # chord steps converge linearly: from the 2nd on, estimate the rate
            ev, size = cand, new_size
            if k > 0 and size * rho / (1.0 - rho) <= tol:  # a-posteriori distance to the minimiser
                converged = True
                break
        if converged:
            break
    return ev, n_iter


def _step_size(step: np.ndarray, J: np.ndarray, n_pose: int) -> float:
    """Step size for the convergence test: the largest weight change, or the largest landmark
    motion (px) that the pose part causes divided by :data:`POSE_PX_PER_WEIGHT`."""
    size = float(np.abs(step[n_pose:]).max(initial=0.0))
    if n_pose:
        size = max(size, float(np.abs(step[:n_pose] @ J[:n_pose]).max()) / POSE_PX_PER_WEIGHT)
    return size


# A weight change of 1e-4 moves landmarks by ~1e-3 px on a face ~200 px tall (ICT, f = 800 px,
# 55 cm); the pose part of a step is held to ~100× the weight tolerance in px: 1e-2 px at the
# default tolerance, far below landmark noise, and it only affects the next frame's warm start.
POSE_PX_PER_WEIGHT = 100.0


def fit_weights(neutral: np.ndarray, deltas: np.ndarray, points: np.ndarray, R: np.ndarray,
                t: np.ndarray, K: np.ndarray, alpha0: np.ndarray | None = None, prior=None,
                landmark_weights: np.ndarray | None = None, lower: float = 0.0, upper: float = 1.0,
                max_iter: int = 6, tol: float = 1e-4, damping: float = 1e-6,
                basis: LandmarkBasis | None = None) -> FitResult:
    """Bounded Gauss–Newton fit of blendshape weights with the pose held fixed.

    neutral (L, 3) and deltas (N, L, 3): the landmark vertices of the rig in model space;
    points (L, 2): observed (undistorted) pixels; R (3, 3), t (3,): model → camera; K: intrinsics;
    alpha0: warm start (clipped into the box); prior: an object of the prior-term protocol;
    landmark_weights (L,): per-landmark weights w_l ≥ 0; ``damping``: relative Levenberg damping
    added to the Gauss–Newton Hessian's diagonal (keeps unobservable shapes well posed);
    ``tol``: step-size convergence tolerance on the weights (the result is within about ``tol`` of
    the minimiser; ``tol = 0`` iterates to ``max_iter`` or until the step vanishes); ``basis``: a prebuilt
    :class:`LandmarkBasis` of neutral/deltas (they may then be None).
    """
    lm = _Landmarks(neutral, deltas, points, K, landmark_weights, basis)
    R = np.asarray(R, dtype=np.float64)
    c0 = R @ lm.b0 + np.asarray(t, dtype=np.float64).reshape(3, 1)
    cd = lm.camera_basis(R)
    cdn = np.ascontiguousarray(cd.transpose(1, 0, 2).reshape(lm.N, 3 * lm.L))

    def evaluate(a):
        r, uv, xn, yn, inv_z = lm.residual(c0 + a @ cd)

        def jac():
            Ja = np.empty((lm.N, 2 * lm.L))
            lm.shape_jacobian(Ja, cd, xn, yn, inv_z)
            if lm.sw is not None:
                Ja *= lm.sw
            return Ja

        def grad():
            return cdn @ lm.point_gradient(r, xn, yn, inv_z).ravel()
        return _Eval(a, r, jac, uv, prior, a, grad)

    alpha = np.zeros(lm.N) if alpha0 is None else np.clip(np.asarray(alpha0, dtype=np.float64), lower, upper)
    ev, n_iter = _gauss_newton(evaluate, alpha, lambda a: a, lambda a, s: a + s, 0, lower, upper,
                               max_iter, tol, damping)
    return FitResult(ev.state, ev.E, ev.Ed, ev.Ep, n_iter, ev.uv.reshape(2, lm.L).T.copy())


def energy(neutral: np.ndarray, deltas: np.ndarray, points: np.ndarray, R: np.ndarray, t: np.ndarray,
           K: np.ndarray, alpha: np.ndarray, prior=None, landmark_weights: np.ndarray | None = None
           ) -> tuple[float, np.ndarray]:
    """The fit's objective ``E(α)`` and its analytic gradient (for checks and other optimisers)."""
    lm = _Landmarks(neutral, deltas, points, K, landmark_weights)
    R = np.asarray(R, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64)
    cd = lm.camera_basis(R)
    r, _uv, xn, yn, inv_z = lm.residual(R @ lm.b0 + np.asarray(t, float).reshape(3, 1) + a @ cd)
    J = np.empty((lm.N, 2 * lm.L))
    lm.shape_jacobian(J, cd, xn, yn, inv_z)
    if lm.sw is not None:
        J *= lm.sw
    E, g = float(r @ r), 2.0 * (J @ r)
    if prior is not None:
        Ep, gp, _ = prior.value_grad_hess(a)
        E, g = E + float(Ep), g + gp
    return E, g


def fit_pose_and_weights(neutral: np.ndarray, deltas: np.ndarray, points: np.ndarray, R: np.ndarray,
                         t: np.ndarray, K: np.ndarray, alpha0: np.ndarray | None = None, prior=None,
                         landmark_weights: np.ndarray | None = None, lower: float = 0.0,
                         upper: float = 1.0, max_iter: int = 6, tol: float = 1e-4,
                         damping: float = 1e-6, basis: LandmarkBasis | None = None) -> tuple[FitResult, np.ndarray, np.ndarray]:
    """Joint Gauss–Newton refinement of pose (R, t) and bounded weights; returns ``(fit, R, t)``.

    Same energy as :func:`fit_weights`; the rotation is updated multiplicatively
    (``R ← exp([ω]×) R``), so the 6 pose unknowns are unbounded (infinite bounds in the box QP).
    It removes the one-frame lag of "PnP against the previous frame's shape".

    Parameters
    ----------
    neutral : ndarray, shape (68, 3)
        The rig's landmark vertices at rest (rig units).
    deltas : ndarray, shape (N, 68, 3)
        Each shape's offset of those vertices.
    points : ndarray, shape (68, 2)
        The frame's landmarks, pixels.
    R, t : ndarray, shapes (3, 3) and (3,)
        Starting pose, camera-from-rig.
    K : ndarray, shape (3, 3)
        Camera intrinsics.
    alpha0 : ndarray, shape (N,), optional
        Starting weights (default zeros).
    prior : prior term, optional
        Any object with ``value_grad_hess`` (see the module docstring).
    landmark_weights : ndarray, shape (68,), optional
        Per-landmark weights of the pixel energy.
    lower, upper : float
        Bounds of every weight.
    max_iter, tol, damping : int, float, float
        Gauss–Newton iterations, step-size tolerance and Levenberg damping.
    basis : LandmarkBasis, optional
        Precomputed layout of ``neutral``/``deltas`` (the tracker keeps one per rig).

    Returns
    -------
    fit : FitResult
        Weights, energies and iterations.
    R, t : ndarray
        The refined pose.
    """
    lm = _Landmarks(neutral, deltas, points, K, landmark_weights, basis)
    N, L = lm.N, lm.L
    lo = np.concatenate([np.full(6, -np.inf), np.full(N, lower)])
    hi = np.concatenate([np.full(6, np.inf), np.full(N, upper)])

    def evaluate(state):
        Rm, tv, a = state
        M = Rm @ (lm.b0 + a @ lm.dp)                 # rotated model points (3, L)
        r, uv, xn, yn, inv_z = lm.residual(M + tv[:, None])

        def jac():
            J = np.empty((N + 6, 2 * L))
            ax, ay = lm.fx * inv_z, lm.fy * inv_z
            Mx, My, Mz = M
            # d/dω_k: dP = e_k × M, projected as du = ax (dPx − xn dPz), dv = ay (dPy − yn dPz)
            J[0, :L], J[0, L:] = -My * xn * ax, (-Mz - My * yn) * ay
            J[1, :L], J[1, L:] = (Mz + Mx * xn) * ax, Mx * yn * ay
            J[2, :L], J[2, L:] = -My * ax, Mx * ay
            J[3, :L], J[3, L:] = ax, 0.0                  # d/dt
            J[4, :L], J[4, L:] = 0.0, ay
            J[5, :L], J[5, L:] = -xn * ax, -yn * ay
            lm.shape_jacobian(J[6:], lm.camera_basis(Rm), xn, yn, inv_z)
            if lm.sw is not None:
                J *= lm.sw
            return J

        def grad():
            W = lm.point_gradient(r, xn, yn, inv_z)      # (3, L)
            g = np.empty(N + 6)
            C = M @ W.T                                  # Σ_l M_l × W_l (rotation about the camera)
            g[0], g[1], g[2] = C[1, 2] - C[2, 1], C[2, 0] - C[0, 2], C[0, 1] - C[1, 0]
            g[3:6] = W.sum(axis=1)
            g[6:] = lm.dpn @ (Rm.T @ W).ravel()
            return g
        return _Eval(state, r, jac, uv, prior, a, grad)

    def x_of(state):
        return np.concatenate([np.zeros(6), state[2]])

    def retract(state, step):
        Rm, tv, a = state
        return rotation_matrix(step[:3]) @ Rm, tv + step[3:6], a + step[6:]

    alpha = np.zeros(N) if alpha0 is None else np.clip(np.asarray(alpha0, dtype=np.float64), lower, upper)
    state = (np.array(R, dtype=np.float64), np.array(t, dtype=np.float64).ravel(), alpha)
    ev, n_iter = _gauss_newton(evaluate, state, x_of, retract, 6, lo, hi, max_iter, tol, damping)
    Rm, tv, a = ev.state
    return FitResult(a, ev.E, ev.Ed, ev.Ep, n_iter, ev.uv.reshape(2, L).T.copy()), Rm, tv
