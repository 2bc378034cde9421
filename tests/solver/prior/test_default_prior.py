"""The bundled default prior: present, small, reproducible from its tool, and mapped onto any rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver.names import ARKIT_NAMES
from solver.prior.default import (DEFAULT_PRIOR_FILE, SPLIT_STD, WEAK_STD, default_kde_for,
                                  load_default_kde)
from solver.prior.terms import make_prior
from tests.conftest import shared_path

ICT_LIKE = ["eyeBlink_L", "eyeBlink_R", "browInnerUp_L", "browInnerUp_R", "cheekPuff_L", "cheekPuff_R",
            "jawOpen", "mouthSmile_L", "mouthSmile_R", "myCustomShape"]


def test_bundled_prior_is_small_arkit_and_trained_on_the_three_takes():
    assert DEFAULT_PRIOR_FILE.stat().st_size < 300_000
    kde = load_default_kde()
    assert kde.shape_names_ == list(ARKIT_NAMES)
    assert kde.n_frames_ == 4030 + 3809 + 328


def test_mapping_is_exact_for_a_renamed_permuted_rig():
    kde = load_default_kde()
    names = [n[0].upper() + n[1:] for n in ARKIT_NAMES][::-1]   # Live Link spelling, reversed order
    mapped = default_kde_for(names)
    W = np.random.default_rng(0).uniform(0, 0.6, (5, len(ARKIT_NAMES)))
    np.testing.assert_allclose(mapped.log_density(W[:, ::-1]), kde.log_density(W), rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(mapped.mean_, kde.mean_[::-1])


def test_split_subset_and_unknown_shapes():
    kde = load_default_kde()
    mapped = default_kde_for(ICT_LIKE)
    i = {n: k for k, n in enumerate(ICT_LIKE)}
    j = {n: k for k, n in enumerate(ARKIT_NAMES)}
    # split: both sides carry the channel's mean and variance (+ a small own spread)
    for side in ("browInnerUp_L", "browInnerUp_R"):
        assert mapped.mean_[i[side]] == pytest.approx(kde.mean_[j["browInnerUp"]])
        assert mapped.cov_[i[side], i[side]] == pytest.approx(kde.cov_[j["browInnerUp"], j["browInnerUp"]]
                                                              + SPLIT_STD ** 2)
    # a subset: the marginal (same mean and covariance entries)
    assert mapped.cov_[i["jawOpen"], i["mouthSmile_L"]] == pytest.approx(
        kde.cov_[j["jawOpen"], j["mouthSmileLeft"]])
    # a shape the prior lacks: mean 0 and a weak spread
    assert mapped.mean_[i["myCustomShape"]] == 0.0
    assert mapped.cov_[i["myCustomShape"], i["myCustomShape"]] == pytest.approx(WEAK_STD ** 2)
    for method in ("facecap", "gaussian", "neglog", "paper"):
        E, g, H = make_prior(mapped, method).value_grad_hess(np.full(len(ICT_LIKE), 0.2))
        assert np.isfinite(E) and np.isfinite(g).all() and np.isfinite(H).all()


#: The libraries the bundled prior was built with (tools/make_default_prior.py on Python 3.11):
#: mean shift's clusters depend on the order sums are taken in, so another BLAS/LAPACK build (numpy 2
#: on Python 3.13) makes a prior that is equally good but not equal.
BUILT_WITH_NUMPY_MAJOR = "1"


@pytest.mark.skipif(np.__version__.split(".")[0] != BUILT_WITH_NUMPY_MAJOR,
                    reason="the bundled prior was built with numpy 1.x (Python 3.11); other BLAS builds "
                           "cluster differently, so equality is checked only there")
def test_tool_regenerates_the_bundled_file(tmp_path):
    """The bundled prior is what the tool makes (run as a user runs it: one BLAS thread, which the
    tool sets itself; mean shift's clusters depend on the summation order): the same file, or on
    another CPU's BLAS kernels the same model (:func:`_assert_same_prior`)."""
    import os
    import subprocess
    import sys

    data = shared_path("captures/livelinkface").parent.parent
    root = Path(__file__).resolve().parents[3]
    out = tmp_path / "p.npz"
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    subprocess.run([sys.executable, str(root / "tools" / "make_default_prior.py"), "--data", str(data),
                    "--out", str(out)], check=True, env=dict(env, PYTHONPATH=str(root)), capture_output=True)
    a, b = np.load(out), np.load(DEFAULT_PRIOR_FILE)
    assert sorted(a.files) == sorted(b.files)
    if not all(np.array_equal(a[k], b[k]) for k in a.files):
        _assert_same_prior(out, DEFAULT_PRIOR_FILE)


def _assert_same_prior(made: Path, bundled: Path) -> None:
    """The prior ``made`` on a CPU whose BLAS kernels sum in another order than the one that built
    ``bundled``: mean shift then moves a few cluster centres (on an AMD EPYC: the same 84 / 227
    clusters, a centre up to 0.69 away), so equality becomes the same model — names, regions,
    moments and cluster counts, and every method's energy on the same weights (measured there:
    facecap's and neglog's within 1e-10, the paper's within 0.9 %)."""
    from solver.prior.kde import KDEPrior

    a, b = KDEPrior.load(made), KDEPrior.load(bundled)
    assert a.shape_names_ == b.shape_names_ and a.n_clusters_ == b.n_clusters_
    assert np.array_equal(np.load(made)["regions"], np.load(bundled)["regions"])
    for name in ("mean_", "cov_", "rest_"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9)
    X = np.clip(np.random.default_rng(0).beta(0.5, 3.0, (300, len(a.shape_names_))), 0, 1)
    for method, rtol in (("facecap", 1e-8), ("neglog", 1e-8), ("paper", 0.02)):
        ea = [make_prior(a, method).value_grad_hess(x)[0] for x in X]
        eb = [make_prior(b, method).value_grad_hess(x)[0] for x in X]
        np.testing.assert_allclose(ea, eb, rtol=rtol, err_msg=method)


def test_papers_prior_is_not_flat_at_a_new_performers_rest():
    """The paper's λ/P(α) on the bundled prior: with its own kernels the neutral face lies so far
    out (log P ≈ −800 against a training median of ≈ 130) that the clipped energy is flat there and
    a fit never leaves it; widened by PAPER_TAU it pulls, finitely, toward the training frames."""
    from solver.prior.terms import PAPER_TAU, PaperKDEPrior

    kde = load_default_kde()
    zero = np.zeros(len(kde.shape_names_))
    narrow = make_prior(kde, "paper", tau=0.0)
    assert isinstance(narrow, PaperKDEPrior) and not narrow.value_grad_hess(zero)[1].any()
    wide = make_prior(kde, "paper")
    E, g, H = wide.value_grad_hess(zero)
    assert PAPER_TAU > 0 and np.isfinite(E) and E < 1e6 and np.abs(g).max() > 0 and np.isfinite(H).all()
    assert kde.inflated(PAPER_TAU).log_density(zero) > kde.log_density(zero) + 500
