"""Prior terms of the weight fit built on the 3D spatial prior (paper, "Objective Function with 3D
Spatial Prior"), and the factory that makes facecap's default.

The density itself (:class:`~solver.prior.kde.KDEPrior`: automatic bandwidth, mean-shift binning, Parzen
window, upper and lower face apart) is in :mod:`solver.prior.kde`.

Prior terms (protocol of :mod:`solver.fitting.fit`: ``value_grad_hess(α) -> (E, grad, PSD Hessian)``
plus optional ``begin_frame(previous α)``; energies are in the fit's units, px²):

* :class:`PaperKDEPrior` — the paper's ``λ / P(α)`` exactly (computed in the log domain).
* :class:`NegLogKDEPrior` — ``−λ·log P(α)`` (log-sum-exp; numerically safe).
* :class:`GaussianPrior` — ``λ/2 · (α−μ)ᵀ Σ⁻¹ (α−μ)``, a Mahalanobis prior from the training covariance.
* :class:`TemporalPrior` — ``w·‖α − α_prev‖²``, ties the online solve to the previous frame.
* :class:`SumPrior` — sum of terms; facecap's default (:func:`make_prior` with
  ``method="facecap"``) is chosen by the closed-loop benchmark (``python -m solver bench``).

For −log-densities the Hessian returned is ``λ·H⁻¹`` per region: the exact Hessian of −log P for a
Gaussian mixture is ``H⁻¹ − H⁻¹·Cov_r(α−μ)·H⁻¹ ≼ H⁻¹``, so ``H⁻¹`` is a PSD upper bound (the fit's
Gauss–Newton step then majorises the energy and never overshoots because of the prior).
"""

from __future__ import annotations

import copy
import math
import os

from typing import Protocol, runtime_checkable

import numpy as np
from scipy.linalg import cho_solve, cholesky

from ..errors import FacecapError
from .kde import KDEPrior, floored_covariance

_MAX_NEG_LOG_P = 300.0  # λ/P is exp(−log P): clip so the paper's energy stays finite in float64


# ================================================================ prior terms
@runtime_checkable
class PriorTerm(Protocol):
    """A prior energy on the weights (see module docstring)."""

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        ...


class RidgePrior:
    """``E(α) = weight · ‖α − mean‖²`` (Tikhonov / L2 penalty), a Gaussian prior on α.

    >>> p = RidgePrior(2.0)
    >>> E, g, H = p.value_grad_hess(np.array([0.5, 0.0]))
    >>> float(E), g.tolist(), H.tolist()
    (0.5, [2.0, 0.0], [[4.0, 0.0], [0.0, 4.0]])
    """

    def __init__(self, weight: float = 1.0, mean: np.ndarray | None = None) -> None:
        self.weight = float(weight)
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        d = alpha if self.mean is None else alpha - self.mean
        H = getattr(self, "_H", None)
        if H is None or H.shape[0] != len(d) or H[0, 0] != 2.0 * self.weight:
            H = np.zeros((len(d), len(d)))
            np.fill_diagonal(H, 2.0 * self.weight)
            H.setflags(write=False)  # shared between calls: callers must not modify it
            self._H = H
        return float(self.weight * (d @ d)), 2.0 * self.weight * d, H

    def log_density(self, alpha: np.ndarray) -> float:
        """Log density of the matching (unbounded) Gaussian, variance ``1 / (2·weight)`` per shape."""
        if self.weight <= 0:
            return float("nan")
        E = self.value_grad_hess(np.asarray(alpha, dtype=np.float64))[0]
        return float(-E + 0.5 * len(alpha) * np.log(self.weight / np.pi))

    def begin_frame(self, previous_alpha: np.ndarray) -> None:
        """Ridge has no temporal state."""


class NegLogKDEPrior:
    """``E(α) = −λ·log P(α)`` with the KDE's PSD Hessian bound ``λ·H⁻¹``.

    ``tau`` > 0 widens every kernel to ``H + τ²·I`` (unknown rest offset of a new performer).
    """

    def __init__(self, kde: KDEPrior, lam: float, tau: float = 0.0) -> None:
        self.lam = float(lam)
        self.tau = float(tau)
        self.kde = kde.inflated(self.tau)
        self._hess = self.lam * kde.precision_matrix()

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        lp, g = self.kde.log_density_grad(alpha)
        return -self.lam * lp, -self.lam * g, self._hess.copy()

    def log_density(self, alpha: np.ndarray) -> float:
        return float(self.kde.log_density(alpha))


class PaperKDEPrior:
    """The paper's ``E(α) = λ / P(α)``, evaluated as ``exp(log λ − log P(α))``.

    The exponent is clipped at 300 (E ≤ 2·10¹³⁰) so the energy and its derivatives stay finite in
    float64; beyond the clip the energy is constant. Gradient ``E·g`` with ``g = ∇(−log P)``; PSD
    Hessian approximation ``E·(H⁻¹ + g gᵀ)`` (the exact one has ``∇²(−log P) ≼ H⁻¹`` in place of
    ``H⁻¹``). Because ``P`` of a d-dimensional KDE is huge near the data (``log P`` ≈ 50–160 for the
    53 ICT shapes), useful λ are huge too; ``make_prior(kde, "paper", lam)`` takes λ relative to the density
    of typical training frames (:func:`paper_log_lambda`).

    Used as the paper does, with a prior trained on the performer, the KDE's own kernels fit. For a
    new performer (``make_prior(kde, "paper")``: the solve's ``--prior-method paper``) they are
    widened by :data:`PAPER_TAU`: with the bundled prior the neutral face itself lies at
    ``log P = −822`` against the training frames' median of 134 (the exponent 956 is far beyond the
    clip), so λ/P is flat there and every weight stays at 0; widened, ``log P(0) = 47`` and the
    solved frames of ``single_face.mp4`` span 35–48 (a one-off probe).
    """

    def __init__(self, kde: KDEPrior, lam: float | None = None, log_lam: float | None = None) -> None:
        if log_lam is None:
            if lam is None or not lam > 0:
                raise ValueError("the paper's prior needs λ > 0")
            log_lam = math.log(lam)
        self.kde = kde
        self._log_lam = float(log_lam)
        self.lam = math.exp(min(self._log_lam, 700.0))
        self._prec = kde.precision_matrix()

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        lp, glp = self.kde.log_density_grad(alpha)
        expo = self._log_lam - lp
        if expo > _MAX_NEG_LOG_P:  # beyond the clip the energy is constant: no gradient
            E = math.exp(_MAX_NEG_LOG_P)
            return E, np.zeros_like(glp), E * self._prec
        E = math.exp(expo)
        g = -glp
        return E, E * g, E * (self._prec + np.outer(g, g))

    def log_density(self, alpha: np.ndarray) -> float:
        return float(self.kde.log_density(alpha))


def paper_log_lambda(kde: KDEPrior, weights: np.ndarray, relative: float) -> float:
    """log λ for :class:`PaperKDEPrior` such that ``λ/P = relative`` at the median density of ``weights``."""
    return float(math.log(relative) + np.median(kde.log_density(np.asarray(weights, dtype=np.float64))))


#: Kernel widening τ (std, weight units) of the paper's prior for a new performer (:class:`PaperKDEPrior`):
#: the unknown resting offset facecap's default prior also allows (:data:`FACECAP_DEFAULT`'s τ). On
#: ``benchmarks/bench_real.py``'s faces (MediaPipe, one-off runs of ``--prior-method paper``) it
#: takes the 3D error from all-zero weights to 0.127 cm (τ 0.05 / 0.2: 0.131 / 0.124; the default
#: prior: 0.099).
PAPER_TAU = 0.1

#: :meth:`GaussianPrior.at_rest`: λ of the prior at a calibrated rest, as a fraction of λ.
AT_REST_LAMBDA_SCALE = 0.5


class GaussianPrior:
    """``E(α) = λ/2 · (α−μ)ᵀ Σ⁻¹ (α−μ)``: −λ·log of a Gaussian fitted to the training weights.

    ``tau`` inflates the covariance, ``Σ = Σ_train + τ²·I``: a new performer's resting weights differ
    from the training performers' by an unknown offset, modelled as isotropic with std ``tau``
    (without it, the few performers of the training set make the prior over-confident about the rest pose).
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray, lam: float, min_std: float = 0.02,
                 tau: float = 0.0) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.lam = float(lam)
        self.tau = float(tau)
        self.min_std = float(min_std)
        self.train_cov = np.asarray(cov, dtype=np.float64)   # before the floor and τ (for at_rest)
        self.cov = floored_covariance(cov, min_std, self.tau)
        c = cholesky(self.cov, lower=True)
        n = len(self.mean)
        self.precision = cho_solve((c, True), np.eye(n))
        self._log_norm = -0.5 * n * math.log(2 * math.pi) - np.log(np.diag(c)).sum()
        self._hess = self.lam * self.precision

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        d = np.asarray(alpha, dtype=np.float64) - self.mean
        Pd = self.precision @ d
        return 0.5 * self.lam * float(d @ Pd), self.lam * Pd, self._hess.copy()

    def log_density(self, alpha: np.ndarray) -> float:
        d = np.asarray(alpha, dtype=np.float64) - self.mean
        return float(self._log_norm - 0.5 * d @ self.precision @ d)

    def at_rest(self) -> "GaussianPrior":
        """The prior for weights measured from a calibrated rest: centred at α = 0, without the
        rest-offset inflation τ, and with λ × :data:`AT_REST_LAMBDA_SCALE`.

        Why centred at 0: the training takes' mean is not a rest. ARKit reports a resting face with
        eyeBlink ~0.3, browInnerUp ~0.2 (the bundled prior's mean). Once neutral calibration has
        made the performer's rest the rig's neutral (:mod:`solver.fitting.neutral`), that mean
        would pull every resting frame toward that face (``benchmarks/bench_real.py`` with marked
        neutral frames, MediaPipe: true-neutral mean |w| 0.076 → 0.038, 3D error 0.143 → 0.111 cm).

        Why without τ: τ stands for a new performer's unknown resting offset, which the
        calibration has just measured. Kept, it widened the rarely used shapes the most
        (cheekPuff, jawForward: σ 0.06 → 0.12), and those are the ones that fire falsely.

        Why a lighter λ: with τ gone the frequent shapes are held tighter too (mouthSmile σ 0.25 →
        0.23). ``benchmarks/bench_real.py``'s clips, their detector tracks solved with each setting
(a sweep over the same tracks, not a repo command; the ½ λ row is what ``bench_real.py`` prints
now), "all faces" (MediaPipe / dlib):

        ============  ===========  ===========  =============  ===============
        at rest       smile peak   brows peak   3D error (cm)  false mean
        ============  ===========  ===========  =============  ===============
        τ 0.1, λ      0.47 / 0.45  0.59 / 0.81  0.112 / 0.141  0.071 / 0.079
        τ 0, λ        0.45 / 0.42  0.61 / 0.75  0.102 / 0.124  0.070 / 0.074
        τ 0, ¾ λ      0.47 / 0.43  0.63 / 0.78  0.104 / 0.126  0.072 / 0.076
        τ 0, ½ λ      0.49 / 0.45  0.65 / 0.83  0.106 / 0.128  0.075 / 0.079
        τ 0, ¼ λ      0.53 / 0.48  0.70 / 0.91  0.110 / 0.133  0.082 / 0.085
        ============  ===========  ===========  =============  ===============

        ½ λ is the lightest prior whose peaks and 3D error all beat the old one, and whose false
        activation does not grow beyond 0.004.
        """
        return GaussianPrior(np.zeros_like(self.mean), self.train_cov, self.lam * AT_REST_LAMBDA_SCALE,
                             self.min_std, tau=0.0)


class TemporalPrior:
    """``E(α) = w·‖α − α_prev‖²``: the previous frame's solve (set by ``begin_frame``) as a prior.

    Before the first ``begin_frame`` (or after ``begin_frame(None)``) the energy is 0.
    """

    def __init__(self, weight: float) -> None:
        self.weight = float(weight)
        self.previous: np.ndarray | None = None

    def begin_frame(self, previous_alpha: np.ndarray | None) -> None:
        self.previous = None if previous_alpha is None else np.array(previous_alpha, dtype=np.float64)

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        a = np.asarray(alpha, dtype=np.float64)
        n = len(a)
        if self.previous is None or self.weight == 0:
            return 0.0, np.zeros(n), np.zeros((n, n))
        d = a - self.previous
        return self.weight * float(d @ d), 2.0 * self.weight * d, 2.0 * self.weight * np.eye(n)


class SumPrior:
    """Sum of prior terms; forwards ``begin_frame`` to those that have it."""

    def __init__(self, *terms) -> None:
        self.terms = [t for t in terms if t is not None]

    def begin_frame(self, previous_alpha: np.ndarray | None) -> None:
        for t in self.terms:
            if hasattr(t, "begin_frame"):
                t.begin_frame(previous_alpha)

    def value_grad_hess(self, alpha: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        E, g, H = 0.0, np.zeros(len(alpha)), np.zeros((len(alpha), len(alpha)))
        for t in self.terms:
            e, gt, ht = t.value_grad_hess(alpha)
            E += e
            g += gt
            H += ht
        return E, g, H

    def log_density(self, alpha: np.ndarray) -> float:
        vals = [t.log_density(alpha) for t in self.terms if hasattr(t, "log_density")
                and not isinstance(t, TemporalPrior)]
        return float(vals[0]) if vals else float("nan")

    def at_rest(self) -> "SumPrior":
        """The terms centred at the rest where they can be (:meth:`GaussianPrior.at_rest`; the
        others copied as they are)."""
        return SumPrior(*[t.at_rest() if hasattr(t, "at_rest") else copy.copy(t) for t in self.terms])


def prior_at_rest(prior):
    """``prior`` centred at the rest (α = 0) when it can be (a Gaussian term, alone or in a sum);
    other priors (KDE, ridge — already at 0 —, None) are returned unchanged."""
    return prior.at_rest() if hasattr(prior, "at_rest") else prior


# ================================================================ factory
METHODS = ("facecap", "paper", "neglog", "gaussian", "ridge")
DEFAULTS = {  # λ per method (fit energy in px²), from cross-validation on the training takes
    "paper": 1.0,  # relative: λ/P = this value at the median training frame
    "neglog": 4.0,
    "gaussian": 4.0,
    "ridge": 30.0,
}
# facecap's default prior: a Gaussian (Mahalanobis) prior from the training covariance, inflated by
# τ² = 0.1² for a new performer's unknown resting offset, λ = 4, plus a temporal term 300·‖α − α_prev‖².
# Chosen by cross-validation between the two training takes of the benchmark (train on one, solve
# the other, σ = 1, 2, 4 px), never on its test take; see README "Priors".
FACECAP_DEFAULT = dict(method="gaussian", lam=4.0, tau=0.1, temporal=300.0)


def make_prior(kde: KDEPrior, method: str | None = None, lam: float | None = None,
               temporal: float | None = None, tau: float | None = None):
    """A prior term from a trained :class:`KDEPrior`: ``method`` in :data:`METHODS`.

    ``"facecap"`` (or ``None``) is facecap's default (see :data:`FACECAP_DEFAULT`, chosen by the
    closed-loop benchmark); ``lam`` overrides the method's λ (for ``"paper"`` it is relative: the
    energy λ/P equals ``lam`` at the median training frame), ``temporal`` adds
    :class:`TemporalPrior` with that weight, ``tau`` inflates the Gaussian/KDE covariance (for
    ``"paper"`` by :data:`PAPER_TAU` unless given; 0: the paper's own, performer-trained kernels).

    Parameters
    ----------
    kde : KDEPrior
        The trained density, for the rig's shape names.
    method : str, optional
        One of :data:`METHODS` (default ``"facecap"``).
    lam, temporal, tau : float, optional
        Override the method's λ, add a temporal term, widen the covariance.

    Returns
    -------
    prior term
        An object with ``value_grad_hess`` and ``log_density`` (a :class:`SumPrior` with a temporal term).
    """

    method = method or "facecap"
    if method not in METHODS:
        raise FacecapError(f"unknown prior method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "facecap":
        cfg = dict(FACECAP_DEFAULT)
        base = make_prior(kde, cfg["method"], cfg["lam"] if lam is None else lam,
                          tau=cfg.get("tau", 0.0) if tau is None else tau)
        t = cfg["temporal"] if temporal is None else temporal
        return SumPrior(base, TemporalPrior(t)) if t else base
    lam = DEFAULTS[method] if lam is None else float(lam)
    if method == "paper":  # λ is relative to the median training density (see paper_log_lambda)
        if not lam > 0:
            raise FacecapError("the paper's prior needs --lambda > 0")
        wide = kde.inflated(PAPER_TAU if tau is None else tau)
        term = PaperKDEPrior(wide, log_lam=math.log(lam) + wide.log_density_median_)
    elif method == "neglog":
        term = NegLogKDEPrior(kde, lam, 0.0 if tau is None else tau)
    elif method == "gaussian":
        term = GaussianPrior(kde.mean_, kde.cov_, lam, kde.min_std, 0.0 if tau is None else tau)
    else:
        term = RidgePrior(lam)
    return SumPrior(term, TemporalPrior(temporal)) if temporal else term


def check_names(kde: KDEPrior, names: list[str], source: str = "prior") -> KDEPrior:
    """``kde`` for the shapes ``names`` (reordered if needed); a clear error if the sets differ."""
    if list(kde.shape_names_) == list(names):
        return kde
    trained, wanted = set(kde.shape_names_), set(names)
    missing, extra = sorted(wanted - trained), sorted(trained - wanted)
    if not missing and not extra:
        return kde.reordered(list(names))
    parts = []
    if missing:
        parts.append(f"rig shapes it lacks: {', '.join(missing[:6])}{' …' if len(missing) > 6 else ''}")
    if extra:
        parts.append(f"shapes the rig lacks: {', '.join(extra[:6])}{' …' if len(extra) > 6 else ''}")
    raise FacecapError(f"{source} was trained for other shape names ({'; '.join(parts)}); retrain it "
                       "for this rig with 'python -m solver train-prior --rig …'")


def load_prior(path: str | os.PathLike, rig, method: str | None = None, lam: float | None = None,
               temporal: float | None = None):
    """Load a trained prior ``.npz`` for ``rig`` and build the prior term (default: facecap's)."""
    kde = KDEPrior.load(path)
    kde = check_names(kde, list(rig.names), source=str(path))
    return make_prior(kde, method, lam, temporal)
