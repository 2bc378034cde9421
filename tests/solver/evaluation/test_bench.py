"""Closed-loop benchmark pieces: scene generation, noise, metrics, and a few-frame smoke run."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from solver.commands import bench_cmd as bench
from solver.evaluation.metrics import Regions, shape_errors, weight_vertex_errors
from solver.rig import Rig


def _rig():
    rng = np.random.default_rng(0)
    neutral = rng.normal(0, 3, (80, 3))
    deltas = rng.normal(0, 0.5, (3, 80, 3))
    return Rig(neutral, deltas, ["browDown_L", "jawOpen", "mouthClose"], landmark_vertices=np.arange(68))


def test_head_motion_puts_the_face_in_view():
    rig = _rig()
    cam = bench.bench_camera()
    t = np.arange(300) / 30.0
    pivot = rig.neutral[:68].mean(0)
    rv, tv = bench.head_motion(t, np.zeros((300, 3)), pivot)
    uv = bench.render_landmarks(rig, np.zeros((300, 3)), rv, tv, cam.K)
    assert np.all((uv[..., 0] > 0) & (uv[..., 0] < 640) & (uv[..., 1] > 0) & (uv[..., 1] < 480))
    centre = uv.mean(1)
    assert np.abs(centre - [319.5, 239.5]).max() < 60  # ±2 cm at 55 cm ≈ ±30 px
    assert np.abs(np.diff(centre, axis=0)).max() < 2.0  # slow motion
    # a take with head rotation uses it
    ypr = np.column_stack([np.full(300, 0.2), np.zeros(300), np.zeros(300)])
    rv2, _ = bench.head_motion(t, ypr, pivot)
    assert np.linalg.norm(rv2[0] - rv[0]) > 0.1


def test_noise_has_requested_sigma_and_outliers():
    clean = np.zeros((2000, 68, 2))
    noisy = bench.add_noise(clean, 2.0, outlier_fraction=0.02, outlier_px=10.0, seed=3)
    r = np.linalg.norm(noisy, axis=2)
    outliers = np.isclose(r, 10.0)
    assert outliers.mean() == pytest.approx(0.02, abs=0.003)
    assert noisy[~outliers].std() == pytest.approx(2.0, rel=0.02)
    np.testing.assert_array_equal(noisy, bench.add_noise(clean, 2.0, seed=3))  # reproducible


def test_shape_errors_and_regions():
    rig = _rig()
    regions = Regions.from_rig(rig)
    assert len(regions.face) == 80  # every vertex moves in this rig
    W = np.random.default_rng(1).uniform(0, 1, (10, 3))
    assert shape_errors(regions.face_deltas, W, W) == (0.0, 0.0)
    dW = W.copy()
    dW[:, 1] += 0.5
    e3, ez = shape_errors(regions.face_deltas, dW, W)
    expect = np.linalg.norm(0.5 * rig.deltas[1], axis=1).mean()
    assert e3 == pytest.approx(expect) and ez == pytest.approx(np.abs(0.5 * rig.deltas[1][:, 2]).mean())
    per_vertex = weight_vertex_errors(rig, dW, W, regions.face)   # (frames, vertices), not only means
    assert per_vertex.shape == (10, 80)
    np.testing.assert_allclose(per_vertex, np.tile(np.linalg.norm(0.5 * rig.deltas[1], axis=1), (10, 1)), rtol=1e-6)
    # mouth: face vertices a jaw*/mouth* shape moves by ≥ 0.2 rig units
    mag = np.linalg.norm(rig.deltas, axis=2)
    np.testing.assert_array_equal(regions.mouth, np.flatnonzero(mag[1:].max(0) >= 0.2))


def test_chunks_are_contiguous_excerpts():
    T = 2000
    scene = bench.Scene(np.zeros((T, 3)), np.arange(T) / 30, np.zeros((T, 3)), np.zeros((T, 3)),
                        np.zeros((T, 68, 2)), "take")
    parts = bench.chunks(scene, 120, 650)
    assert [len(p.weights) for p in parts] == [120, 120, 120]  # starts 0, 650, 1300 (1950 would overrun)
    assert all(p.times[0] == 0 for p in parts)
    assert bench.chunks(scene, 120, 5000) == [scene]


@pytest.mark.slow
def test_bench_smoke_run(capsys):
    from tests.conftest import shared_path

    data = shared_path("captures", "livelinkface").parent.parent
    args = argparse.Namespace(data=str(data), frames=12, stride=1, tune_every=650, sigmas=["2"],
                              ridge_lambda=30.0, paper_lambda=1.0, extra=["gaussian=4"],
                              skip_timing=True, verbose=False)
    assert bench.run(args) == 0
    out = capsys.readouterr().out
    for label in ("(a) no prior", "(b) ridge", "(c) paper KDE", "(d) facecap default", "gaussian=4"):
        assert label in out
    line = next(l for l in out.splitlines() if l.startswith("(a) no prior"))
    face, depth, mouth, rmse, reproj, fps = map(float, line.split()[3:9])
    assert 0 < depth < face < 1.0 and 0 < rmse < 1 and 0 < reproj < 10 and fps > 0
