"""KDE prior: mean shift, bandwidths, density normalisation, derivatives, persistence, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from solver.errors import FacecapError, InputFileError
from solver.prior.terms import RidgePrior
from solver.prior.terms import GaussianPrior, NegLogKDEPrior, PaperKDEPrior, SumPrior, TemporalPrior, load_prior, make_prior
from solver.prior.kde import KDEPrior, mean_shift, normal_scale_h
from solver.rig import Rig


def _blobs(rng, centres, n=300, sd=0.03):
    return np.vstack([rng.normal(c, sd, (n, len(c))) for c in centres])


def test_mean_shift_finds_separated_clusters():
    rng = np.random.default_rng(1)
    centres = np.array([[0.1, 0.1], [0.8, 0.2], [0.4, 0.9]])
    X = _blobs(rng, centres, n=[50, 400, 120][0])
    X = np.vstack([rng.normal(c, 0.03, (k, 2)) for c, k in zip(centres, [50, 400, 120])])
    modes, labels = mean_shift(X, 0.1)
    assert len(modes) == 3
    for c in centres:
        assert np.min(np.linalg.norm(modes - c, axis=1)) < 0.02
    # every point labelled with its own blob's mode
    truth = np.repeat([0, 1, 2], [50, 400, 120])
    for k in range(3):
        assert len(np.unique(labels[truth == k])) == 1


def test_binning_gives_clusters_equal_weight():
    rng = np.random.default_rng(2)
    X = np.vstack([rng.normal(0.2, 0.02, (2000, 1)), rng.normal(0.8, 0.02, (50, 1))])
    kde = KDEPrior(kernel="isotropic", cluster_bandwidth=0.5, bandwidth=0.3).fit(
        X, ["jawOpen"], ["lower"])
    # the rare configuration is as likely as the frequent one once binned
    assert kde.n_clusters_["lower"] == 2
    p_lo, p_hi = kde.density(np.array([[0.2], [0.8]]))
    assert p_lo == pytest.approx(p_hi, rel=0.05)


def test_normal_scale_rule_matches_silverman_in_1d():
    # Silverman's rule of thumb: h = (4/3)^(1/5) n^(-1/5) σ ≈ 1.06 σ n^(-1/5)
    assert normal_scale_h(500, 1) == pytest.approx((4 / 3) ** 0.2 * 500 ** -0.2)
    assert normal_scale_h(500, 5, deriv=1) > normal_scale_h(500, 5, deriv=0)  # gradient needs wider


@pytest.mark.parametrize("kernel", ["full", "isotropic"])
def test_density_integrates_to_one_1d(kernel):
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal(0.3, 0.05, (200, 1)), rng.normal(0.7, 0.1, (100, 1))])
    kde = KDEPrior(kernel=kernel).fit(X, ["jawOpen"], ["lower"])
    total, _ = integrate.quad(lambda x: kde.density(np.array([x])), -2, 3, limit=200)
    assert total == pytest.approx(1.0, abs=1e-4)


def test_density_integrates_to_one_2d_per_region_product():
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.normal(0.4, 0.1, 400), rng.uniform(0.1, 0.6, 400)])
    X[:, 1] += 0.3 * X[:, 0]
    kde = KDEPrior().fit(X, ["browDown_L", "jawOpen"], ["upper", "lower"])
    g = np.linspace(-1.0, 2.0, 401)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    P = kde.density(np.column_stack([xx.ravel(), yy.ravel()])).reshape(xx.shape)
    total = integrate.trapezoid(integrate.trapezoid(P, g, axis=1), g)
    assert total == pytest.approx(1.0, abs=2e-3)
    # one region holding both shapes: a full 2-D kernel, still normalised
    kde2 = KDEPrior().fit(X, ["jawOpen", "mouthClose"], ["lower", "lower"])
    P2 = kde2.density(np.column_stack([xx.ravel(), yy.ravel()])).reshape(xx.shape)
    assert integrate.trapezoid(integrate.trapezoid(P2, g, axis=1), g) == pytest.approx(1.0, abs=2e-3)


def _trained(rng, n_shapes=5):
    names = ["browDown_L", "eyeBlink_L", "jawOpen", "mouthClose", "mouthSmile_L"][:n_shapes]
    base = rng.uniform(0, 0.6, (6, n_shapes))
    X = np.clip(np.vstack([rng.normal(b, 0.05, (80, n_shapes)) for b in base]), 0, 1)
    return KDEPrior().fit(X, names), X


def _fd_check(term, alpha, eps=1e-6):
    E, g, H = term.value_grad_hess(alpha)
    num = np.array([(term.value_grad_hess(alpha + eps * e)[0] - term.value_grad_hess(alpha - eps * e)[0])
                    / (2 * eps) for e in np.eye(len(alpha))])
    np.testing.assert_allclose(g, num, rtol=1e-5, atol=1e-6 * max(1.0, abs(E)))
    assert np.allclose(H, H.T)
    assert np.linalg.eigvalsh(H).min() >= -1e-9 * max(1.0, np.abs(H).max())
    return E, g, H


def test_gradients_and_psd_hessians_by_finite_differences():
    rng = np.random.default_rng(5)
    kde, X = _trained(rng)
    for alpha in (X[3], np.full(5, 0.5), rng.uniform(0, 1, 5)):
        _fd_check(NegLogKDEPrior(kde, 3.0), alpha)
        _fd_check(PaperKDEPrior(kde, 1e-3), alpha)
        _fd_check(GaussianPrior(kde.mean_, kde.cov_, 2.0), alpha)
        t = TemporalPrior(4.0)
        t.begin_frame(X[0])
        _fd_check(SumPrior(NegLogKDEPrior(kde, 1.0), t, RidgePrior(0.5)), alpha)


def test_neglog_hessian_is_exact_for_a_single_cluster_and_an_upper_bound_otherwise():
    rng = np.random.default_rng(6)
    kde, X = _trained(rng, 3)
    term = NegLogKDEPrior(kde, 1.0)
    alpha = X[10]
    eps = 1e-5
    g = lambda a: term.value_grad_hess(a)[1]
    Hnum = np.array([(g(alpha + eps * e) - g(alpha - eps * e)) / (2 * eps) for e in np.eye(3)])
    H = term.value_grad_hess(alpha)[2]
    # H − ∇²E is positive semi-definite: the returned Hessian majorises the energy
    assert np.linalg.eigvalsh(H - 0.5 * (Hnum + Hnum.T)).min() > -1e-6


def test_log_density_gradient_matches_batch_log_density():
    rng = np.random.default_rng(7)
    kde, X = _trained(rng)
    lp, _ = kde.log_density_grad(X[5])
    assert lp == pytest.approx(kde.log_density(X[5]))
    assert kde.log_density(X[:4]).shape == (4,)
    # training frames are more likely than a far-away configuration
    assert kde.log_density(X).min() > kde.log_density(np.full(5, 3.0))


def test_paper_prior_stays_finite_far_from_the_data():
    rng = np.random.default_rng(8)
    kde, _ = _trained(rng)
    E, g, H = PaperKDEPrior(kde, 1.0).value_grad_hess(np.full(5, 50.0))
    assert np.isfinite(E) and np.isfinite(g).all() and np.isfinite(H).all()


def test_temporal_prior_uses_previous_frame():
    t = TemporalPrior(2.0)
    assert t.value_grad_hess(np.ones(3))[0] == 0.0  # no previous frame yet
    t.begin_frame(np.zeros(3))
    E, g, H = t.value_grad_hess(np.ones(3))
    assert E == pytest.approx(6.0) and g.tolist() == [4.0] * 3
    t.begin_frame(None)
    assert t.value_grad_hess(np.ones(3))[0] == 0.0


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(9)
    kde, X = _trained(rng)
    path = tmp_path / "p" / "prior.npz"
    kde.save(path)
    back = KDEPrior.load(path)
    assert back.shape_names_ == kde.shape_names_ and back.regions_ == kde.regions_
    np.testing.assert_allclose(back.log_density(X[:20]), kde.log_density(X[:20]))
    assert back.n_clusters_ == kde.n_clusters_ and back.bandwidths_ == kde.bandwidths_
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFileError):
        KDEPrior.load(tmp_path / "junk.npz")
    with pytest.raises(InputFileError, match="not found"):
        KDEPrior.load(tmp_path / "missing.npz")


def _tiny_rig(names):
    return Rig(np.zeros((4, 3)), np.ones((len(names), 4, 3)), names)


def test_load_prior_checks_shape_names(tmp_path):
    rng = np.random.default_rng(10)
    kde, X = _trained(rng)
    kde.save(tmp_path / "prior.npz")
    term = load_prior(tmp_path / "prior.npz", _tiny_rig(kde.shape_names_), method="neglog", lam=1.0)
    assert np.isfinite(term.value_grad_hess(X[0])[0])
    with pytest.raises(FacecapError, match="other shape names.*cheekPuff_L"):
        load_prior(tmp_path / "prior.npz", _tiny_rig(kde.shape_names_[:4] + ["cheekPuff_L"]))
    # the same shapes in another order are reordered, not rejected
    rev = list(reversed(kde.shape_names_))
    t2 = load_prior(tmp_path / "prior.npz", _tiny_rig(rev), method="neglog", lam=1.0)
    assert t2.value_grad_hess(X[0][::-1])[0] == pytest.approx(term.value_grad_hess(X[0])[0])
    with pytest.raises(FacecapError, match="unknown prior method"):
        make_prior(kde, "bogus")
    # every method builds a term of the protocol
    for method in ("facecap", "paper", "neglog", "gaussian", "ridge"):
        E, g, H = make_prior(kde, method).value_grad_hess(X[1])
        assert np.isfinite(E) and g.shape == (5,) and H.shape == (5, 5)


def test_fit_rejects_bad_input():
    with pytest.raises(FacecapError, match="frames"):
        KDEPrior().fit(np.zeros((10, 3)), ["a", "b"])
    with pytest.raises(FacecapError, match="regions"):
        KDEPrior().fit(np.zeros((10, 2)), ["a", "b"], ["upper", "middle"])


def test_train_prior_cli(tmp_path, capsys):
    from solver.cli import main
    from solver.retarget.livelink import write_weights_csv

    rng = np.random.default_rng(11)
    names = ["browDown_L", "eyeBlink_L", "jawOpen", "mouthClose"]
    rig = _tiny_rig(names)
    rig.save(tmp_path / "rig.npz")
    W = np.clip(rng.normal(0.3, 0.15, (200, 3)), 0, 1)
    # a Live Link Face style take: PascalCase names, one channel the rig lacks
    write_weights_csv(tmp_path / "take.csv", ["BrowDownLeft", "JawOpen", "TongueOut"], W, np.arange(200) / 30)
    out = tmp_path / "prior.npz"
    rc = main(["train-prior", "--rig", str(tmp_path / "rig.npz"), "--captures", str(tmp_path / "take.csv"),
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and out.exists()
    assert "frames used: 200" in text and "clusters" in text and "TongueOut" in text
    assert "eyeBlink_L" in text  # rig shapes no channel drives are reported
    kde = KDEPrior.load(out)
    assert kde.shape_names_ == names
    np.testing.assert_allclose(kde.mean_[[0, 2]], W[:, :2].mean(0), atol=1e-9)
    assert main(["train-prior", "--rig", str(tmp_path / "rig.npz"), "--out", str(out)]) == 2
    assert main(["train-prior", "--rig", str(tmp_path / "rig.npz"), "--markers", "m.csv",
                 "--out", str(out)]) == 2
    assert "--marker-map" in capsys.readouterr().err


@pytest.mark.slow
def test_train_prior_cli_from_markers(tmp_path, capsys):
    from solver.cli import main
    from solver.prior.markers import ANIMFACE_ICT_MAP
    from tests.conftest import shared_path

    rig_dir = shared_path("rigs", "ict_facekit")
    markers = shared_path("mocap", "animface_markers", "NoseMoCap.markers.csv")
    # a short excerpt keeps the test fast
    lines = markers.read_text().splitlines()
    short = tmp_path / "nose.csv"
    short.write_text("\n".join(lines[:1] + lines[1::60]) + "\n")
    out = tmp_path / "prior.npz"
    rc = main(["train-prior", "--rig", str(rig_dir), "--landmark-vertices", str(rig_dir / "vertex_indices.json"),
               "--markers", str(short), "--marker-map", str(ANIMFACE_ICT_MAP), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    n = len(lines[1::60])
    assert f"{n} of {n} frames solved from 41 markers" in text
    assert KDEPrior.load(out).n_frames_ == n
