"""Bounded blendshape fit: box QP, exact recovery, bounds, gradients, prior protocol."""

import cv2
import numpy as np
import pytest
from scipy.integrate import trapezoid
from scipy.optimize import lsq_linear

from solver.fitting.fit import energy, fit_pose_and_weights, fit_weights
from solver.fitting.box_qp import solve_box_qp
from solver.prior.terms import RidgePrior
from solver.tracking.pose import project

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
R0 = cv2.Rodrigues(np.array([0.1, 0.25, -0.05]))[0] @ np.diag([1.0, -1.0, -1.0])
T0 = np.array([1.0, -2.0, 55.0])


def small_rig(n_shapes=6, n_landmarks=68, seed=0):
    rng = np.random.default_rng(seed)
    neutral = rng.normal(0, 1, (n_landmarks, 3)) * [6, 7, 3] + [0, 0, 8]
    deltas = rng.normal(0, 0.8, (n_shapes, n_landmarks, 3))
    return neutral, deltas


def observe(neutral, deltas, alpha, R=R0, t=T0):
    X = neutral + np.tensordot(alpha, deltas, axes=1)
    return project(X, cv2.Rodrigues(R)[0], t, K)


@pytest.mark.parametrize("seed", range(5))
def test_box_qp_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = 30
    M = rng.normal(0, 1, (60, n))
    b = rng.normal(0, 3, 60)
    A, c = M.T @ M, -M.T @ b  # ½‖Mx − b‖² up to a constant
    x = solve_box_qp(A, c, np.full(n, 0.5), 0.0, 1.0)
    ref = lsq_linear(M, b, bounds=(0, 1), tol=1e-12).x
    np.testing.assert_allclose(x, ref, atol=1e-7)


def test_box_qp_fallback_on_hard_problem():
    rng = np.random.default_rng(9)
    n = 40
    M = rng.normal(0, 1, (n, n)) @ np.diag(np.logspace(0, -4, n))  # badly conditioned
    b = rng.normal(0, 5, n)
    A, c = M.T @ M + 1e-10 * np.eye(n), -M.T @ b
    x = solve_box_qp(A, c, np.zeros(n), 0.0, 1.0, max_iter=2)  # forces the projected-Newton path
    ref = lsq_linear(M, b, bounds=(0, 1), tol=1e-14).x
    f = lambda v: 0.5 * v @ A @ v + c @ v
    assert f(x) <= f(ref) + 1e-7 * max(1.0, abs(f(ref)))
    assert np.all((x >= 0) & (x <= 1))


def test_exact_recovery_small_rig_zero_noise():
    neutral, deltas = small_rig()
    alpha = np.array([0.0, 0.3, 1.0, 0.7, 0.0, 0.45])
    q = observe(neutral, deltas, alpha)
    res = fit_weights(neutral, deltas, q, R0, T0, K, np.full(6, 0.5), max_iter=20, tol=0)
    np.testing.assert_allclose(res.alpha, alpha, atol=1e-7)
    assert res.data_energy < 1e-10


def test_bounds_respected_when_truth_is_outside():
    neutral, deltas = small_rig(seed=1)
    alpha = np.array([1.4, -0.5, 0.5, 0.2, 2.0, -1.0])
    q = observe(neutral, deltas, alpha)
    fast = fit_weights(neutral, deltas, q, R0, T0, K, None)  # default tolerance: stops early
    res = fit_weights(neutral, deltas, q, R0, T0, K, None, max_iter=20, tol=0)
    assert fast.energy <= res.energy * (1 + 1e-4)
    assert np.all(fast.alpha >= 0) and np.all(fast.alpha <= 1)
    assert np.all(res.alpha >= 0) and np.all(res.alpha <= 1)
    assert res.alpha[0] == 1.0 and res.alpha[1] == 0.0 and res.alpha[4] == 1.0
    # optimality on the box: no feasible descent direction at the solution
    _, g = energy(neutral, deltas, q, R0, T0, K, res.alpha)
    free = (res.alpha > 1e-9) & (res.alpha < 1 - 1e-9)
    assert np.all(np.abs(g[free]) < 1e-3 * np.abs(g).max())
    assert np.all(g[res.alpha <= 1e-9] >= -1e-6) and np.all(g[res.alpha >= 1 - 1e-9] <= 1e-6)


class QuarticPrior:
    """A non-quadratic test prior: E = Σ w (α − m)⁴ (exact grad, Gauss–Newton-like Hessian)."""

    def __init__(self, w, m):
        self.w, self.m = w, m
        self.began = []

    def value_grad_hess(self, a):
        d = a - self.m
        return float(self.w * np.sum(d ** 4)), 4 * self.w * d ** 3, np.diag(12 * self.w * d ** 2)

    def begin_frame(self, prev):
        self.began.append(prev)


@pytest.mark.parametrize("prior", [None, RidgePrior(300.0, np.full(6, 0.2)), QuarticPrior(5e3, np.full(6, 0.6))])
def test_objective_gradient_matches_finite_differences(prior):
    neutral, deltas = small_rig(seed=2)
    rng = np.random.default_rng(3)
    q = observe(neutral, deltas, rng.uniform(0, 1, 6)) + rng.normal(0, 2, (68, 2))
    w = rng.uniform(0.2, 1.0, 68)
    a = rng.uniform(0.1, 0.9, 6)
    E, g = energy(neutral, deltas, q, R0, T0, K, a, prior, w)
    h = 1e-6
    fd = [(energy(neutral, deltas, q, R0, T0, K, a + h * e, prior, w)[0]
           - energy(neutral, deltas, q, R0, T0, K, a - h * e, prior, w)[0]) / (2 * h) for e in np.eye(6)]
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5 * np.abs(g).max())


@pytest.mark.parametrize("prior", [RidgePrior(300.0, np.full(6, 0.2)), QuarticPrior(5e3, np.full(6, 0.6))])
def test_fit_reaches_the_prior_regularised_minimum(prior):
    """The fit minimises data + prior: its result beats nearby points and has a zero projected gradient."""
    neutral, deltas = small_rig(seed=4)
    rng = np.random.default_rng(5)
    q = observe(neutral, deltas, rng.uniform(0, 1, 6)) + rng.normal(0, 2, (68, 2))
    res = fit_weights(neutral, deltas, q, R0, T0, K, np.zeros(6), prior, max_iter=30, tol=0)
    E, g = energy(neutral, deltas, q, R0, T0, K, res.alpha, prior)
    free = (res.alpha > 1e-9) & (res.alpha < 1 - 1e-9)
    assert np.all(np.abs(g[free]) < 1e-4 * (1 + E))
    no_prior = fit_weights(neutral, deltas, q, R0, T0, K, np.zeros(6), None, max_iter=30, tol=0)
    assert energy(neutral, deltas, q, R0, T0, K, no_prior.alpha, prior)[0] > E  # the prior changed the answer
    for _ in range(20):
        other = np.clip(res.alpha + rng.normal(0, 0.02, 6), 0, 1)
        assert energy(neutral, deltas, q, R0, T0, K, other, prior)[0] >= E - 1e-9


def test_landmark_weights_zero_ignores_landmarks():
    neutral, deltas = small_rig(seed=6)
    alpha = np.array([0.2, 0.4, 0.6, 0.8, 0.1, 0.3])
    q = observe(neutral, deltas, alpha)
    q[:10] += 50.0
    w = np.ones(68)
    w[:10] = 0.0
    res = fit_weights(neutral, deltas, q, R0, T0, K, None, landmark_weights=w, max_iter=20, tol=0)
    np.testing.assert_allclose(res.alpha, alpha, atol=1e-7)


def test_joint_pose_and_weights_exact_recovery():
    neutral, deltas = small_rig(seed=7)
    alpha = np.array([0.5, 0.1, 0.9, 0.0, 0.3, 0.6])
    q = observe(neutral, deltas, alpha)
    R_start = cv2.Rodrigues(np.array([0.02, -0.03, 0.01]))[0] @ R0
    res, R, t = fit_pose_and_weights(neutral, deltas, q, R_start, T0 + [0.5, -0.3, 2.0], K, np.zeros(6),
                                     max_iter=30, tol=0)
    np.testing.assert_allclose(res.alpha, alpha, atol=1e-6)
    np.testing.assert_allclose(R, R0, atol=1e-8)
    np.testing.assert_allclose(t, T0, atol=1e-5)


def test_ridge_prior_protocol():
    p = RidgePrior(3.0, mean=np.array([0.1, 0.2]))
    a = np.array([0.5, 0.0])
    E, g, H = p.value_grad_hess(a)
    assert E == pytest.approx(3.0 * (0.16 + 0.04))
    np.testing.assert_allclose(g, 6.0 * (a - p.mean))
    np.testing.assert_allclose(H, 6.0 * np.eye(2))
    # the Gaussian it implies is normalised (check in 1D numerically)
    p1 = RidgePrior(3.0)
    xs = np.linspace(-6, 6, 20001)
    dens = np.exp([p1.log_density(np.array([x])) for x in xs])
    assert trapezoid(dens, xs) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.slow
def test_exact_recovery_on_ict_rig_observable_shapes(ict_rig):
    neutral, deltas = ict_rig.landmark_basis()
    # shapes that move the projected landmarks by ≥ 8 px per unit weight are observable
    base = observe(neutral, deltas, np.zeros(len(deltas)))
    motion = np.array([np.abs(observe(neutral, deltas, e) - base).max() for e in np.eye(len(deltas))])
    obs = np.flatnonzero(motion >= 8.0)
    assert len(obs) >= 20
    rng = np.random.default_rng(0)
    alpha = np.where(rng.random(len(obs)) < 0.5, rng.uniform(0.1, 0.9, len(obs)), 0.0)
    q = observe(neutral, deltas[obs], alpha)
    res = fit_weights(neutral, deltas[obs], q, R0, T0, K, None, max_iter=30, tol=0)
    np.testing.assert_allclose(res.alpha, alpha, atol=1e-5)
    # all 53 shapes: the landmarks are still reproduced exactly (unobservable shapes may take any value)
    full = np.zeros(len(deltas))
    full[obs] = alpha
    res = fit_weights(neutral, deltas, observe(neutral, deltas, full), R0, T0, K, None, max_iter=30, tol=0)
    assert np.abs(res.projected - observe(neutral, deltas, full)).max() < 1e-3
    assert np.all((res.alpha >= 0) & (res.alpha <= 1))


@pytest.mark.parametrize("tol", [1e-4, 1e-6])
@pytest.mark.parametrize("seed", range(3))
def test_fits_stop_within_tol_of_the_minimiser(seed, tol):
    """The stop is on the step size: the result is within ~tol of the converged weights, from a
    poor start and with noisy landmarks (where a relative-energy stop was not)."""
    neutral, deltas = small_rig(seed=seed)
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(0, 1, 6)
    alpha[:2] = 0.0
    q = observe(neutral, deltas, alpha) + rng.normal(0, 3.0, (68, 2))
    R = cv2.Rodrigues(np.array([0.03, -0.02, 0.02]))[0] @ R0
    t = T0 + [0.3, -0.2, 1.0]
    prior = RidgePrior(1.0)
    ref, _, _ = fit_pose_and_weights(neutral, deltas, q, R, t, K, np.full(6, 0.5), prior, tol=0, max_iter=60)
    res, _, _ = fit_pose_and_weights(neutral, deltas, q, R, t, K, np.full(6, 0.5), prior, tol=tol, max_iter=20)
    assert np.abs(res.alpha - ref.alpha).max() < 2 * tol
    ref = fit_weights(neutral, deltas, q, R0, T0, K, np.full(6, 0.5), prior, tol=0, max_iter=60)
    res = fit_weights(neutral, deltas, q, R0, T0, K, np.full(6, 0.5), prior, tol=tol, max_iter=20)
    assert np.abs(res.alpha - ref.alpha).max() < 2 * tol


def test_gradient_without_jacobian_matches_jacobian():
    """The chord steps form Jᵀr without J (solver.fitting.fit._Landmarks.point_gradient)."""
    import solver.fitting.fit as fit_mod

    neutral, deltas = small_rig()
    rng = np.random.default_rng(0)
    q = observe(neutral, deltas, np.full(6, 0.4)) + rng.normal(0, 2.0, (68, 2))
    seen = []
    original = fit_mod._Eval.__init__

    def record(self, *args, **kwargs):
        original(self, *args, **kwargs)
        seen.append(self)
    fit_mod._Eval.__init__ = record
    try:
        for w in (None, rng.uniform(0, 1, 68)):
            fit_weights(neutral, deltas, q, R0, T0, K, np.full(6, 0.5), landmark_weights=w)
            fit_pose_and_weights(neutral, deltas, q, R0, T0, K, np.full(6, 0.5), landmark_weights=w)
    finally:
        fit_mod._Eval.__init__ = original
    assert len(seen) > 4
    for ev in seen:
        np.testing.assert_allclose(ev._gfn(), ev.J @ ev.r, rtol=1e-9, atol=1e-9 * np.abs(ev.J @ ev.r).max())
