"""The 3D spatial prior's density: a mean-shift-binned Parzen KDE of blendshape weights (paper,
"3D Spatial Constraints", "Data Binning"). The prior *terms* the weight fit uses are in :mod:`solver.prior.terms`.

Training (:class:`KDEPrior`), separately for the upper and the lower face:

1. **Automatic bandwidth.** The data are sphered by their covariance ``S`` (``kernel="full"``,
   the default) or by a single variance ``tr(S)/d`` (``kernel="isotropic"``, the paper's single σ).
   The bandwidth matrix is ``H = h²·S`` with ``h`` from the *normal-scale* selector of
   Chacón, Duong & Wand (2011) / Chacón & Duong (2013): the bandwidth that minimises the asymptotic
   mean integrated squared error of the r-th density derivative when the data are Gaussian,
   ``h² = (4 / (d + 2r + 2))^(2/(d+2r+4)) · n^(−2/(d+2r+4))``. Mean shift follows the density
   *gradient*, so clustering uses r = 1 (the choice Chacón & Duong 2013 recommend for mean-shift
   clustering); the Parzen density over the cluster means uses r = 0 with n = number of clusters.
   ``bandwidth="lcv"`` instead picks the KDE's ``h`` by leave-one-out likelihood cross-validation
   over the cluster means. Why not the full plug-in / smoothed-CV selectors of the paper's
   citations: they need fourth-order derivative functionals whose cost grows as d⁴ (d ≈ 20–30 here)
   and no SciPy implementation exists; the normal-scale rule is their closed-form pilot and is
   consistent for the unimodal-ish weight clouds of facial captures.
2. **Data binning by mean shift** (Fukunaga & Hostetler 1975) with a Gaussian kernel in the
   sphered space: seeds are grid bins of size h (sampled uniformly *over bins*, so rare
   configurations are as likely to seed as frequent ones), modes closer than h are merged, every
   frame is assigned to its nearest mode and each cluster is replaced by the mean of its frames.
   Hand-written because SciPy has no mean shift (scikit-learn's is not a dependency); it is a
   vectorised, chunked matrix computation.
3. **Parzen window** Gaussian KDE with equal weight per cluster mean:
   ``P_r(α_r) = 1/m Σ_k N(α_r; μ_k, H_r)``, and ``P(α) = P_upper(α_upper) · P_lower(α_lower)``
   (the paper estimates the two independently).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.special import logsumexp

from ..errors import FacecapError, InputFileError

REGIONS = ("upper", "lower")
FORMAT = "facecap-kde-prior-1"


# ================================================================ bandwidth selection
def normal_scale_h(n: int, d: int, deriv: int = 0) -> float:
    """Normal-scale bandwidth multiplier ``h`` (``H = h²·S``) for the ``deriv``-th density derivative.

    Chacón, Duong & Wand (2011), eq. for ``H_NS,r``: ``(4/(d+2r+2))^(1/(d+2r+4)) · n^(−1/(d+2r+4))``.

    >>> round(normal_scale_h(1000, 1), 4)  # Silverman's 1.06·n^(-1/5) for d = 1
    0.2661
    """
    if n < 1 or d < 1:
        raise ValueError("need n ≥ 1 and d ≥ 1")
    e = d + 2 * deriv + 4
    return float((4.0 / (d + 2 * deriv + 2)) ** (1.0 / e) * n ** (-1.0 / e))


def lcv_h(points: np.ndarray, candidates: np.ndarray | None = None) -> float:
    """Leave-one-out likelihood cross-validation of ``h`` for sphered ``points`` (m, d)."""
    m, d = points.shape
    if m < 3:
        return normal_scale_h(max(m, 1), d)
    if candidates is None:
        candidates = normal_scale_h(m, d) * np.geomspace(0.1, 2.0, 24)
    sq = _sqdist(points, points)
    np.fill_diagonal(sq, np.inf)
    scores = [np.sum(logsumexp(-0.5 * sq / h ** 2, axis=1)) - m * d * math.log(h) for h in candidates]
    return float(candidates[int(np.argmax(scores))])


def _sqdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (len(a), len(b)), clipped at 0."""
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0)


# ================================================================ mean shift
def mean_shift(points: np.ndarray, bandwidth: float, max_seeds: int = 400, max_iter: int = 60,
               tol: float = 1e-3, min_bin_freq: int = 1, chunk: int = 8192,
               random_state: int | None = 0) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-kernel mean shift of ``points`` (n, d) with a scalar ``bandwidth``.

    Returns ``(modes (m, d), labels (n,))``: the merged modes and each point's nearest mode.
    Seeds are the means of occupied grid bins of size ``bandwidth`` (at most ``max_seeds``,
    sampled uniformly over bins). Iteration stops per seed once it moves less than
    ``tol·bandwidth``. Modes closer than ``bandwidth`` are merged, keeping the one with the higher
    density.
    """
    X = np.asarray(points, dtype=np.float64)
    n, d = X.shape
    if n == 0:
        raise ValueError("mean shift needs at least one point")
    h = float(bandwidth)
    keys = np.floor(X / h).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), d))
    np.add.at(sums, inverse, X)
    bins = np.flatnonzero(counts >= min_bin_freq)
    if len(bins) > max_seeds:
        bins = np.random.default_rng(random_state).choice(bins, max_seeds, replace=False)
    seeds = sums[bins] / counts[bins, None]

    Xf = X.astype(np.float32)
    xx = (Xf * Xf).sum(1)
    inv2h2 = np.float32(0.5 / (h * h))

    def shift(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Sf = S.astype(np.float32)
        num = np.zeros_like(Sf)
        den = np.zeros(len(Sf), np.float32)
        ss = (Sf * Sf).sum(1)
        for a in range(0, n, chunk):  # chunked: a seeds × n kernel matrix would not fit in memory
            sq = ss[:, None] + xx[None, a:a + chunk] - 2.0 * (Sf @ Xf[a:a + chunk].T)
            K = np.exp(-np.maximum(sq, 0.0) * inv2h2)
            num += K @ Xf[a:a + chunk]
            den += K.sum(1)
        den = np.maximum(den, np.float32(1e-30))
        return (num / den[:, None]).astype(np.float64), den.astype(np.float64)

    active = np.ones(len(seeds), bool)
    density = np.zeros(len(seeds))
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        new, den = shift(seeds[idx])
        moved = np.linalg.norm(new - seeds[idx], axis=1)
        seeds[idx] = new
        density[idx] = den
        active[idx[moved < tol * h]] = False
    # merge modes closer than h, densest first (as scikit-learn's MeanShift does)
    order = np.argsort(-density)
    kept: list[int] = []
    for i in order:
        if not kept or np.min(np.linalg.norm(seeds[kept] - seeds[i], axis=1)) >= h:
            kept.append(int(i))
    modes = seeds[kept]
    labels = np.empty(n, np.int64)
    for a in range(0, n, chunk):
        labels[a:a + chunk] = np.argmin(_sqdist(X[a:a + chunk], modes), axis=1)
    return modes, labels


# ================================================================ the KDE estimator
class _RegionKDE:
    """Plain-array state of one region's Parzen density: ``1/m Σ_k N(x; means[k], H)``."""

    def __init__(self, index: np.ndarray, means: np.ndarray, chol: np.ndarray, counts: np.ndarray,
                 h_cluster: float, h_kde: float) -> None:
        self.index = np.asarray(index, np.int64)
        self.means = np.asarray(means, np.float64)
        self.chol = np.asarray(chol, np.float64)  # lower Cholesky factor C of H = C Cᵀ
        self.counts = np.asarray(counts, np.int64)
        self.h_cluster = float(h_cluster)
        self.h_kde = float(h_kde)
        d = self.means.shape[1]
        self.white_means = solve_triangular(self.chol, self.means.T, lower=True).T
        # log of the Gaussian normalisation and of the equal cluster weights 1/m
        self.log_norm = (-0.5 * d * math.log(2 * math.pi) - np.log(np.diag(self.chol)).sum()
                         - math.log(len(self.means)))
        self.precision = cho_solve((self.chol, True), np.eye(d))

    def inflated(self, tau: float) -> "_RegionKDE":
        """The same mixture with kernel covariance ``H + τ²·I`` (see :class:`GaussianPrior`)."""
        if tau <= 0:
            return self
        H = self.chol @ self.chol.T + tau ** 2 * np.eye(len(self.chol))
        return _RegionKDE(self.index, self.means, cholesky(H, lower=True), self.counts, self.h_cluster,
                          self.h_kde)

    def terms(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """``log P(x)`` and ``∇ log P(x)`` for one point x (d,)."""
        u = solve_triangular(self.chol, x, lower=True)
        diff = u[None, :] - self.white_means
        logk = -0.5 * np.einsum("ij,ij->i", diff, diff)
        lse = logsumexp(logk)
        r = np.exp(logk - lse)
        # ∇ log P = −H⁻¹ (x − Σ r_k μ_k) = −C⁻ᵀ (u − Σ r_k ν_k)
        grad = -solve_triangular(self.chol, diff.T @ r, lower=True, trans="T")
        return float(lse + self.log_norm), grad

    def log_density(self, X: np.ndarray) -> np.ndarray:
        """``log P`` for many points X (T, d)."""
        U = solve_triangular(self.chol, np.atleast_2d(X).T, lower=True).T
        return logsumexp(-0.5 * _sqdist(U, self.white_means), axis=1) + self.log_norm


class KDEPrior:
    """Mean-shift-binned Parzen density of blendshape weights, upper and lower face separately.

    Parameters
    ----------
    kernel : ``"full"`` (bandwidth matrix ∝ the data covariance) or ``"isotropic"`` (the paper's σ).
    bandwidth : ``"normal-scale"`` (default), ``"lcv"`` or a number (the KDE's ``h`` in sphered units).
    bandwidth_scale : multiplier on the automatic KDE bandwidth (< 1: tighter kernels).
    cluster_bandwidth : ``"normal-scale"`` (gradient rule, r = 1) or a number (sphered units).
    min_std : floor on each shape's standard deviation before sphering, so shapes that never move
        in the training data still get a usable (not singular) kernel.
    max_seeds : at most this many mean-shift seeds per region.

    Learned attributes: ``shape_names_``, ``regions_``, ``mean_`` (N,), ``cov_`` (N, N),
    ``rest_`` (N,) (a low percentile per shape: the training performers' resting weights),
    ``n_frames_``, ``region_models_`` (dict region → plain-array state), ``n_clusters_``,
    ``bandwidths_`` (dict region → (h_cluster, h_kde)).

    >>> rng = np.random.default_rng(0)
    >>> W = np.clip(rng.normal(0.3, 0.1, (500, 3)), 0, 1)
    >>> kde = KDEPrior().fit(W, ["browDown_L", "jawOpen", "mouthClose"], ["upper", "lower", "lower"])
    >>> kde.log_density(W[:2]).shape
    (2,)
    """

    def __init__(self, kernel: str = "full", bandwidth: str | float = "normal-scale",
                 bandwidth_scale: float = 1.0, cluster_bandwidth: str | float = "normal-scale",
                 min_std: float = 0.02, max_seeds: int = 400, random_state: int | None = 0) -> None:
        self.kernel = kernel
        self.bandwidth = bandwidth
        self.bandwidth_scale = bandwidth_scale
        self.cluster_bandwidth = cluster_bandwidth
        self.min_std = min_std
        self.max_seeds = max_seeds
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def fit(self, weights, shape_names: list[str], regions: list[str] | None = None) -> "KDEPrior":
        """Learn the density from training weights (T, N) for ``shape_names`` (N)."""
        from ..names import default_region

        W = np.asarray(weights, dtype=np.float64)
        names = [str(n) for n in shape_names]
        if W.ndim != 2 or W.shape[1] != len(names):
            raise FacecapError(f"prior training weights must be (frames, {len(names)}), got {W.shape}")
        W = W[np.isfinite(W).all(1)]
        if len(W) < 2:
            raise FacecapError("prior training needs at least 2 frames with finite weights")
        if self.kernel not in ("full", "isotropic"):
            raise ValueError(f"kernel must be 'full' or 'isotropic', not {self.kernel!r}")
        regions = [default_region(n) for n in names] if regions is None else list(regions)
        if len(regions) != len(names) or any(r not in REGIONS for r in regions):
            raise FacecapError("regions must be 'upper' or 'lower', one per shape")
        self.shape_names_ = names
        self.regions_ = regions
        self.n_frames_ = len(W)
        self.mean_ = W.mean(0)
        self.cov_ = np.cov(W, rowvar=False).reshape(len(names), len(names))
        self.rest_ = np.percentile(W, 5, axis=0)
        self.region_models_ = {}
        for region in REGIONS:
            idx = np.array([i for i, r in enumerate(regions) if r == region], np.int64)
            if idx.size:
                self.region_models_[region] = self._fit_region(W[:, idx], idx)
        self.n_clusters_ = {r: len(m.means) for r, m in self.region_models_.items()}
        self.bandwidths_ = {r: (m.h_cluster, m.h_kde) for r, m in self.region_models_.items()}
        step = max(1, len(W) // 5000)
        self.log_density_median_ = float(np.median(self.log_density(W[::step])))
        return self

    def _scale_factor(self, X: np.ndarray) -> np.ndarray:
        """Lower Cholesky factor L of the sphering covariance S (= L Lᵀ)."""
        d = X.shape[1]
        S = np.cov(X, rowvar=False).reshape(d, d) if len(X) > 1 else np.zeros((d, d))
        floor = self.min_std ** 2
        if self.kernel == "isotropic":
            return np.eye(d) * math.sqrt(max(np.trace(S) / d, floor))
        # floor each shape's variance (keeps S positive definite when a shape never moves)
        sd = np.sqrt(np.maximum(np.diag(S), floor))
        corr = S / np.outer(np.sqrt(np.maximum(np.diag(S), 1e-300)), np.sqrt(np.maximum(np.diag(S), 1e-300)))
        corr = np.where(np.outer(np.diag(S) > 0, np.diag(S) > 0), corr, np.eye(d))
        S = corr * np.outer(sd, sd) + 1e-9 * np.eye(d)
        return cholesky(S, lower=True)

    def _fit_region(self, X: np.ndarray, idx: np.ndarray) -> _RegionKDE:
        n, d = X.shape
        L = self._scale_factor(X)
        Z = solve_triangular(L, X.T, lower=True).T  # sphered data
        hc = (normal_scale_h(n, d, deriv=1) if self.cluster_bandwidth == "normal-scale"
              else float(self.cluster_bandwidth))
        modes, labels = mean_shift(Z, hc, max_seeds=self.max_seeds, random_state=self.random_state)
        used = np.unique(labels)
        counts = np.bincount(labels, minlength=len(modes))[used]
        means = np.stack([X[labels == k].mean(0) for k in used])
        m = len(means)
        if self.bandwidth == "normal-scale":
            hk = normal_scale_h(m, d, deriv=0)
        elif self.bandwidth == "lcv":
            hk = lcv_h(solve_triangular(L, means.T, lower=True).T)
        else:
            hk = float(self.bandwidth)
        hk *= float(self.bandwidth_scale)
        return _RegionKDE(idx, means, hk * L, counts, hc, hk)

    # ------------------------------------------------------------------ evaluation
    def _check(self) -> None:
        if not hasattr(self, "region_models_"):
            raise FacecapError("the KDE prior is not trained: call fit() or KDEPrior.load()")

    def log_density(self, alpha) -> np.ndarray | float:
        """``log P(α) = Σ_regions log P_r(α_r)`` for α (N,) or many (T, N)."""
        self._check()
        A = np.asarray(alpha, dtype=np.float64)
        X = np.atleast_2d(A)
        out = np.zeros(len(X))
        for m in self.region_models_.values():
            out += m.log_density(X[:, m.index])
        return float(out[0]) if A.ndim == 1 else out

    def density(self, alpha) -> np.ndarray | float:
        """``P(α)`` (may underflow to 0 far from the data; use :meth:`log_density`)."""
        return np.exp(self.log_density(alpha))

    def log_density_grad(self, alpha) -> tuple[float, np.ndarray]:
        """``log P(α)`` and its gradient for one α (N,)."""
        self._check()
        a = np.asarray(alpha, dtype=np.float64)
        g = np.zeros(len(a))
        total = 0.0
        for m in self.region_models_.values():
            lp, gr = m.terms(a[m.index])
            total += lp
            g[m.index] = gr
        return total, g

    def precision_matrix(self) -> np.ndarray:
        """Block-diagonal ``H⁻¹`` (N, N): the PSD Hessian bound of −log P."""
        self._check()
        N = len(self.shape_names_)
        P = np.zeros((N, N))
        for m in self.region_models_.values():
            P[np.ix_(m.index, m.index)] = m.precision
        return P

    def reordered(self, names: list[str]) -> "KDEPrior":
        """The same prior with its shapes in the order ``names`` (a permutation of ``shape_names_``)."""
        self._check()
        pos = {n: i for i, n in enumerate(self.shape_names_)}
        perm = np.array([pos[n] for n in names])  # new position j holds old shape perm[j]
        new_of_old = np.argsort(perm)
        out = KDEPrior(self.kernel, self.bandwidth, self.bandwidth_scale, self.cluster_bandwidth,
                       self.min_std, self.max_seeds, self.random_state)
        out.shape_names_ = list(names)
        out.regions_ = [self.regions_[i] for i in perm]
        out.n_frames_ = self.n_frames_
        out.log_density_median_ = self.log_density_median_
        out.mean_, out.rest_ = self.mean_[perm], self.rest_[perm]
        out.cov_ = self.cov_[np.ix_(perm, perm)]
        out.region_models_ = {r: _RegionKDE(new_of_old[m.index], m.means, m.chol, m.counts,
                                            m.h_cluster, m.h_kde)
                              for r, m in self.region_models_.items()}
        out.n_clusters_, out.bandwidths_ = dict(self.n_clusters_), dict(self.bandwidths_)
        return out

    def inflated(self, tau: float) -> "KDEPrior":
        """The same density with every kernel widened to ``H + τ²·I`` (a new performer's unknown
        resting offset; see :class:`~solver.prior.terms.GaussianPrior`); ``self`` when τ ≤ 0.

        ``log_density_median_`` is re-estimated at the cluster means (the training frames are not
        kept): per region, the median log density of its means, summed over the regions.
        """
        if tau <= 0:
            return self
        out = self.reordered(list(self.shape_names_))
        out.region_models_ = {r: m.inflated(tau) for r, m in self.region_models_.items()}
        out.log_density_median_ = float(sum(np.median(m.log_density(m.means))
                                            for m in out.region_models_.values()))
        return out

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the trained prior as ``.npz`` (atomically), with the shape names it was trained for."""
        from ..fileio import atomic_save_npz

        self._check()
        arrays = dict(format=np.array(FORMAT), shape_names=np.array(self.shape_names_),
                      regions=np.array(self.regions_), mean=self.mean_, cov=self.cov_, rest=self.rest_,
                      n_frames=np.array(self.n_frames_), kernel=np.array(self.kernel),
                      log_density_median=np.array(self.log_density_median_),
                      params=np.array([float(self.bandwidth_scale), float(self.min_std)]))
        for r, m in self.region_models_.items():
            arrays.update({f"{r}_index": m.index, f"{r}_means": m.means, f"{r}_chol": m.chol,
                           f"{r}_counts": m.counts, f"{r}_h": np.array([m.h_cluster, m.h_kde])})
        atomic_save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "KDEPrior":
        """Read a prior written by :meth:`save`; a damaged or inconsistent file is an
        :class:`InputFileError` (every array's shape and finiteness is checked)."""
        from numpy.linalg import LinAlgError

        from ..fileio import read_npz, scalar

        path = Path(path)
        if not path.exists():
            raise InputFileError(f"{path}: prior file not found (train one with "
                                 "'python -m solver train-prior … --out prior.npz')")
        z = read_npz(path, "prior")
        if "format" not in z or str(z["format"]) != FORMAT:
            raise InputFileError(f"{path}: not a facecap prior .npz (no '{FORMAT}' marker)")
        try:
            params = np.asarray(z["params"], np.float64)
            if params.shape != (2,):
                raise ValueError(f"params has shape {params.shape}, expected (2,)")
            obj = cls(kernel=str(scalar(z["kernel"])), bandwidth_scale=float(params[0]), min_std=float(params[1]))
            obj.shape_names_ = [str(s) for s in z["shape_names"]]
            obj.regions_ = [str(s) for s in z["regions"]]
            obj.mean_, obj.cov_, obj.rest_ = (np.asarray(z[k], np.float64) for k in ("mean", "cov", "rest"))
            obj.n_frames_ = int(scalar(z["n_frames"]))
            obj.log_density_median_ = float(scalar(z["log_density_median"]))
            _check_prior_arrays(obj)
            obj.region_models_ = {}
            for r in REGIONS:
                if f"{r}_index" in z:
                    h = np.asarray(z[f"{r}_h"], np.float64).reshape(2)
                    m = _RegionKDE(z[f"{r}_index"], z[f"{r}_means"], z[f"{r}_chol"], z[f"{r}_counts"], h[0], h[1])
                    _check_region(m, len(obj.shape_names_), r)
                    obj.region_models_[r] = m
        except (ValueError, KeyError, TypeError, IndexError, OverflowError, LinAlgError, ZeroDivisionError) as exc:
            raise InputFileError(f"{path}: the prior .npz is damaged or inconsistent ({exc}); "
                                 "train it again with 'python -m solver train-prior'") from None
        obj.n_clusters_ = {r: len(m.means) for r, m in obj.region_models_.items()}
        obj.bandwidths_ = {r: (m.h_cluster, m.h_kde) for r, m in obj.region_models_.items()}
        return obj


def floored_covariance(cov: np.ndarray, min_std: float, tau: float = 0.0) -> np.ndarray:
    """The covariance of the Gaussian prior term (:class:`solver.prior.terms.GaussianPrior`): ``cov``
    widened by ``tau²·I``, every standard deviation floored at ``min_std`` with the correlations kept,
    plus 1e-9·I so that a rank-deficient training set still has a Cholesky factor."""
    cov = np.asarray(cov, dtype=np.float64) + tau ** 2 * np.eye(len(cov))
    sd = np.sqrt(np.maximum(np.diag(cov), min_std ** 2))
    d0 = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = np.where(np.outer(np.diag(cov) > 0, np.diag(cov) > 0), cov / np.outer(d0, d0), np.eye(len(sd)))
    return corr * np.outer(sd, sd) + 1e-9 * np.eye(len(sd))


def _check_prior_arrays(kde: KDEPrior) -> None:
    """Shapes and finiteness of a loaded prior's global arrays (ValueError when wrong)."""
    n = len(kde.shape_names_)
    if n == 0 or len(set(kde.shape_names_)) != n:
        raise ValueError("shape names are missing or repeated")
    if len(kde.regions_) != n or any(r not in REGIONS for r in kde.regions_):
        raise ValueError("regions must be 'upper' or 'lower', one per shape")
    if kde.mean_.shape != (n,) or kde.rest_.shape != (n,) or kde.cov_.shape != (n, n):
        raise ValueError(f"mean/rest/cov have shapes {kde.mean_.shape}, {kde.rest_.shape}, "
                         f"{kde.cov_.shape} for {n} shapes")
    if not all(np.isfinite(a).all() and np.abs(a).max() <= 1e3 for a in (kde.mean_, kde.rest_, kde.cov_)):
        raise ValueError("mean or covariance not finite or beyond ±1000 (weights are about 0..1)")
    if not np.allclose(kde.cov_, kde.cov_.T, rtol=1e-6, atol=1e-12):
        raise ValueError("the covariance is not symmetric")
    cholesky(floored_covariance(kde.cov_, kde.min_std), lower=True)  # LinAlgError if the Gaussian term cannot exist
    if not (math.isfinite(kde.log_density_median_) and kde.n_frames_ > 0 and kde.min_std > 0
            and math.isfinite(kde.min_std) and kde.kernel in ("full", "isotropic")):
        raise ValueError("bad scalar parameters")


def _check_region(m: _RegionKDE, n_shapes: int, region: str) -> None:
    d = len(m.index)
    if (m.means.ndim != 2 or m.means.shape[1] != d or len(m.means) == 0 or m.chol.shape != (d, d)
            or len(np.unique(m.index)) != d or (d and (m.index.min() < 0 or m.index.max() >= n_shapes))):
        raise ValueError(f"{region} region arrays have inconsistent shapes")
    if not (np.all(np.diag(m.chol) > 0) and np.isfinite(m.white_means).all() and np.isfinite(m.log_norm)
            and np.isfinite(m.precision).all()):
        raise ValueError(f"{region} region kernel is singular or not finite")
