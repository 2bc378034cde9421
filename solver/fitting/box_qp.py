"""Box-constrained convex quadratic programmes, ``min ½xᵀAx + cᵀx`` s.t. ``lo ≤ x ≤ hi``, small and fast.

Hand-written because the fit solves one per Gauss–Newton step at hundreds of frames per second
(N ≈ 53): a primal–dual active-set method whose iterations are small LAPACK Cholesky solves, with
projected Newton as the fallback when the active set cycles. SciPy's bounded solvers reach the same
optimum with milliseconds of Python overhead per call (see :mod:`solver.fitting.fit`).

>>> import numpy as np
>>> x = solve_box_qp(np.eye(2), np.array([-2.0, 0.5]), np.zeros(2), 0.0, 1.0)
>>> x.round(6).tolist()
[1.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.linalg.lapack import dpotrs as _dpotrs


def _spd_solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Solve ``A x = b`` for symmetric positive definite A (LAPACK ``posv``: Cholesky, tiny overhead).

    Returns ``(x, lower Cholesky factor or None)``; the factor lets a caller re-solve cheaply."""
    factor, x, info = _dposv(A, b, lower=1)
    if info != 0:  # not numerically PD: least-squares fallback
        return np.linalg.lstsq(A, b, rcond=None)[0], None
    return x, factor


def _reduced_solve(A: np.ndarray, c: np.ndarray, x: np.ndarray, free: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """x with its free entries set to the minimiser of the quadratic, the others held (+ factor)."""
    x = x.copy()
    if free.all():
        return _spd_solve(A, -c)
    if not free.any():
        return x, None
    idx = np.flatnonzero(free)
    fixed = np.flatnonzero(~free)
    Af = A.take(idx, 0)
    rhs = -c[idx] - Af.take(fixed, 1) @ x[fixed]
    x[idx], factor = _spd_solve(Af.take(idx, 1), rhs)
    return x, factor


@dataclass
class QPState:
    """Final active set of :func:`_box_qp` and the Cholesky factor of its free block."""

    at_lo: np.ndarray
    at_hi: np.ndarray
    factor: np.ndarray | None
    free: np.ndarray      # indices of the free variables (the factor's rows)


def solve_box_qp(A: np.ndarray, c: np.ndarray, x0: np.ndarray, lo: np.ndarray | float,
                 hi: np.ndarray | float, max_iter: int = 12, tol: float = 1e-9) -> np.ndarray:
    """Minimise ``½ xᵀAx + cᵀx`` subject to ``lo ≤ x ≤ hi`` (A symmetric positive definite).

    Primal–dual active-set method (Hintermüller, Ito & Kunisch 2002): guess the active bounds from
    the point and its gradient, solve the free variables exactly, repeat until the active set
    stops changing — usually 1–3 small Cholesky solves when warm-started from the previous frame.
    If it has not settled after ``max_iter`` (it can cycle for a badly conditioned A), projected
    Newton with an Armijo search along the projection arc (Bertsekas 1982) finishes the job.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Symmetric positive definite Hessian.
    c : ndarray, shape (n,)
        Linear term.
    x0 : ndarray, shape (n,)
        Starting point (the previous frame's solution warm-starts the active set).
    lo, hi : float or ndarray, shape (n,)
        Bounds; ``±inf`` for unbounded variables.
    max_iter : int, default 12
        Active-set iterations before the projected-Newton fallback.
    tol : float, default 1e-9
        Convergence tolerance of the fallback.

    Returns
    -------
    ndarray, shape (n,)
        The minimiser, within the bounds.
    """
    return factorised_box_qp(A, c, x0, lo, hi, max_iter, tol)[0]


def factorised_box_qp(A, c, x0, lo, hi, max_iter: int = 12, tol: float = 1e-9) -> tuple[np.ndarray, QPState | None]:
    """:func:`solve_box_qp`, also returning the final active set (None after the fallback)."""
    n = len(c)
    lo_a = np.broadcast_to(np.asarray(lo, dtype=np.float64), (n,))
    hi_a = np.broadcast_to(np.asarray(hi, dtype=np.float64), (n,))
    x = np.clip(x0, lo_a, hi_a)
    scale = np.maximum(A.diagonal(), 1e-300)
    mu = A @ x + c  # multiplier estimate (= gradient on the active bounds)
    prev, factor, idx = None, None, None
    for _ in range(max_iter):
        d = mu / scale
        at_lo = d > x - lo_a
        at_hi = d < x - hi_a
        key = at_lo.tobytes() + at_hi.tobytes()
        if key == prev:
            return x, QPState(at_lo, at_hi, factor, idx)
        prev = key
        idx = np.flatnonzero(~(at_lo | at_hi))
        # fixed entries on their bounds, free ones 0 for the right-hand side below
        x = np.where(at_lo, lo_a, np.where(at_hi, hi_a, 0.0))
        if len(idx) == n:
            x, factor = _spd_solve(A, -c)
        elif len(idx):
            Af = A.take(idx, 0)
            x[idx], factor = _spd_solve(Af.take(idx, 1), -(c[idx] + Af @ x))
        else:
            factor = None
        mu = A @ x + c
        mu[idx] = 0.0
    return _projected_newton(A, c, x, lo_a, hi_a, tol=tol), None


def resolve_box_qp(A, g, x, lo, hi, qs: QPState | None) -> tuple[np.ndarray, QPState | None]:
    """Step ``s`` minimising ``gᵀs + ½ sᵀAs`` subject to ``lo ≤ x + s ≤ hi``, where ``x`` is the
    solution of an earlier box QP with the same A whose active set is ``qs``.

    If that active set is still optimal (the free variables stay inside the box and the bound
    multipliers keep their signs), the step is one pair of triangular solves with the stored
    Cholesky factor; otherwise the full active-set method runs again, warm-started."""
    if qs is not None:
        idx = qs.free
        if qs.factor is not None or not len(idx):
            s = np.zeros_like(x)
            if len(idx):
                s[idx] = _dpotrs(qs.factor, -g[idx], lower=1)[0]
            xn = x + s
            mu = g + A @ s
            if ((xn >= lo) & (xn <= hi)).all() and (mu[qs.at_lo] >= 0).all() and (mu[qs.at_hi] <= 0).all():
                return s, qs
    xn, qs = factorised_box_qp(A, g - A @ x, x, lo, hi)
    return xn - x, qs


def _projected_newton(A: np.ndarray, c: np.ndarray, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      max_iter: int = 50, tol: float = 1e-9) -> np.ndarray:
    """Bertsekas' projected Newton for the box QP; robust, slower fallback of :func:`solve_box_qp`."""
    x = np.clip(x0, lo, hi)
    eps = 1e-9
    for _ in range(max_iter):
        g = A @ x + c
        active = ((x <= lo + eps) & (g > 0)) | ((x >= hi - eps) & (g < 0))
        if np.abs(np.where(active, 0.0, g)).max(initial=0.0) <= tol:
            break
        d = _reduced_solve(A, g, np.zeros_like(x), ~active)[0]  # Newton step on the free variables
        s, gx = 1.0, g
        while True:
            step = np.clip(x + s * d, lo, hi) - x
            decrease = gx @ step + 0.5 * step @ (A @ step)
            if decrease <= 1e-4 * (gx @ step) or s < 1e-8:
                break
            s *= 0.5
        if np.abs(step).max() <= 1e-13:
            break
        x = x + step
    return x


# --------------------------------------------------------------------------- weight fit
