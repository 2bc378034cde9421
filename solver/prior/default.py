"""facecap's bundled default prior: ARKit-named, trained on the MIT-licensed Live Link Face takes,
usable on any rig through the shape-name mapping (:mod:`solver.names`).

The prior file ``solver/data/default_prior_arkit.npz`` is a :class:`~solver.prior.kde.KDEPrior` over
ARKit's 52 names (made by ``tools/make_default_prior.py``; sources and licences in
``solver/data/README.md``). :func:`default_kde_for` turns it into a prior over a rig's own shapes:

* the mapping matrix ``M`` (rig shapes × ARKit channels) is a linear map, and a linear map of a
  Gaussian mixture is a Gaussian mixture: means ``M μ_k``, kernels ``M H Mᵀ``, mean ``M μ``,
  covariance ``M Σ Mᵀ`` — exact, no retraining. A rig lacking some ARKit shapes thus gets the
  marginal over the shapes it has;
* a rig shape split from one ARKit channel (ICT's ``browInnerUp_L``/``_R``, ``cheekPuff_L``/``_R``)
  gets a small independent spread (``split_std``) on top, so the two sides may differ a little;
* a rig shape no ARKit channel maps to gets mean 0 and a wide spread (``weak_std``): a weak ridge.

>>> from solver.names import ARKIT_NAMES
>>> kde = default_kde_for(["eyeBlink_L", "eyeBlink_R", "browInnerUp_L", "browInnerUp_R", "myShape"])
>>> kde.shape_names_[:2], round(float(kde.cov_[4, 4]), 3)
(['eyeBlink_L', 'eyeBlink_R'], 0.25)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.linalg import cholesky

from ..errors import InputFileError
from .kde import REGIONS, KDEPrior, _RegionKDE

#: The bundled prior (package data).
DEFAULT_PRIOR_FILE = Path(__file__).resolve().parent.parent / "data" / "default_prior_arkit.npz"
#: How every front end names it in its one "prior: …" line.
DEFAULT_PRIOR_LABEL = "facecap default (Live Link Face ROM takes, MIT)"
#: Spread (weight units) of a rig shape the prior does not know: a weak ridge toward 0.
WEAK_STD = 0.5
#: Extra independent spread of each side of a rig shape split from one ARKit channel.
SPLIT_STD = 0.05


def prior_label(path=None, method: str | None = None, enabled: bool = True) -> str:
    """The one line every front end prints about the prior it solves with."""
    if not enabled:
        return "prior: none (--no-prior)"
    if path:
        return f"prior: {path}"
    if method == "ridge":
        return "prior: ridge (no trained prior)"
    return f"prior: {DEFAULT_PRIOR_LABEL}"


def load_default_kde() -> KDEPrior:
    """The bundled ARKit-named prior, as trained."""
    if not DEFAULT_PRIOR_FILE.is_file():
        raise InputFileError(f"{DEFAULT_PRIOR_FILE}: facecap's default prior is missing from the install "
                             "(regenerate it with 'python tools/make_default_prior.py'), or pass --prior FILE")
    return KDEPrior.load(DEFAULT_PRIOR_FILE)


def default_kde_for(names: list[str], regions: list[str] | None = None,
                    kde: KDEPrior | None = None) -> KDEPrior:
    """The default prior (or ``kde``) as a prior over the rig shapes ``names`` (see module docstring)."""
    from ..names import default_region, map_shape_names

    kde = load_default_kde() if kde is None else kde
    names = [str(n) for n in names]
    regions = [default_region(n) for n in names] if regions is None else list(regions)
    mapping = map_shape_names(kde.shape_names_, names)
    M = mapping.matrix                                         # (rig shapes, prior shapes)
    extra = _extra_variance(M)
    out = KDEPrior(kde.kernel, kde.bandwidth, kde.bandwidth_scale, kde.cluster_bandwidth, kde.min_std,
                   kde.max_seeds, kde.random_state)
    out.shape_names_, out.regions_, out.n_frames_ = names, regions, kde.n_frames_
    out.mean_, out.rest_ = M @ kde.mean_, M @ kde.rest_
    out.cov_ = M @ kde.cov_ @ M.T + np.diag(extra)
    out.region_models_ = {}
    for region in REGIONS:
        idx = np.array([i for i, r in enumerate(regions) if r == region], np.int64)
        if idx.size:
            out.region_models_[region] = _map_region(kde, M[idx], idx, extra[idx], out)
    out.n_clusters_ = {r: len(m.means) for r, m in out.region_models_.items()}
    out.bandwidths_ = {r: (m.h_cluster, m.h_kde) for r, m in out.region_models_.items()}
    out.log_density_median_ = _median_log_density(out)
    return out


def _extra_variance(M: np.ndarray) -> np.ndarray:
    """Per rig shape: weak spread where nothing maps, a small own spread where sides were split."""
    extra = np.zeros(len(M))
    unmapped = ~M.any(axis=1)
    extra[unmapped] = WEAK_STD ** 2
    for i in np.flatnonzero(~unmapped):  # another row with the same sources: a split channel
        same = np.flatnonzero(np.all(M == M[i], axis=1))
        extra[i] = SPLIT_STD ** 2 if len(same) > 1 else 0.0
    return extra


def _map_region(kde: KDEPrior, M_r: np.ndarray, idx: np.ndarray, extra: np.ndarray,
                out: KDEPrior) -> _RegionKDE:
    """One rig region's mixture from the prior's: exact when its shapes map from one prior region."""
    used = np.flatnonzero(M_r.any(axis=0))
    sources = [r for r, m in kde.region_models_.items() if np.isin(used, m.index).any()]
    if len(sources) == 1:
        m = kde.region_models_[sources[0]]
        A = M_r[:, m.index]                                    # (rig region shapes, prior region shapes)
        H = m.chol @ m.chol.T
        means = m.means @ A.T
        return _RegionKDE(idx, means, _chol(A @ H @ A.T + np.diag(extra)), m.counts, m.h_cluster, m.h_kde)
    # a custom region mixing the prior's upper and lower face (or no source at all): one Gaussian
    cov = out.cov_[np.ix_(idx, idx)] + 1e-6 * np.eye(len(idx))
    return _RegionKDE(idx, out.mean_[idx][None, :], _chol(cov), np.array([out.n_frames_]),
                      0.0, 1.0)


def _chol(H: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor; a (rare) rank-deficient map gets the smallest jitter that makes one."""
    from numpy.linalg import LinAlgError

    for jitter in (0.0, 1e-9, 1e-7, 1e-5, 1e-3):
        try:
            return cholesky(H + jitter * np.eye(len(H)), lower=True)
        except LinAlgError:
            continue
    raise LinAlgError("the mapped prior kernel is not positive definite")


def _median_log_density(kde: KDEPrior, n: int = 256) -> float:
    """Median log density at points built from the regions' cluster means (the paper's λ reference)."""
    X = np.tile(kde.mean_, (n, 1))
    for m in kde.region_models_.values():
        X[:, m.index] = m.means[np.arange(n) % len(m.means)]
    return float(np.median(kde.log_density(X)))
