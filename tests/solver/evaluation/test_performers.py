"""Synthetic performers for the actor-calibration closed loop (solver.evaluation.performers)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.actor.identity import mesh_components
from solver.evaluation.performers import FEATURES, smooth_performer, structured_performer
from solver.geometry.align import umeyama
from tests.solver.actor.test_actor_video import face_rig


@pytest.fixture(scope="module")
def rig():
    return face_rig()


def test_a_seed_gives_one_performer_and_seeds_differ(rig):
    a, b, c = structured_performer(rig, 3), structured_performer(rig, 3), structured_performer(rig, 4)
    assert np.array_equal(a.rig.neutral, b.rig.neutral) and a.features == b.features
    assert not np.allclose(a.rig.neutral, c.rig.neutral)
    assert set(a.features) == set(FEATURES)
    assert all(abs(v) <= 2 * 1.3 * FEATURES[k].sd + 1e-12 for k, v in a.features.items())


def test_the_pose_part_is_removed(rig):
    """Rotation and translation at the landmarks are pose, not face shape."""
    lm = rig.landmark_vertices
    for perf in (structured_performer(rig, 0), smooth_performer(rig, np.arange(rig.n_vertices), 0, 0.5)):
        _, R, t = umeyama(rig.neutral[lm].astype(float), perf.rig.neutral[lm].astype(float), with_scale=False)
        assert np.allclose(R, np.eye(3), atol=1e-6) and np.allclose(t, 0, atol=1e-6)


def test_one_feature_moves_its_region_by_its_amplitude(rig):
    lm = rig.landmark_vertices
    region = list(FEATURES["nose_projection"].landmarks)
    perf = structured_performer(rig, 0, features={"nose_projection": 0.5}, radius=(1.0, 1.0))
    off = perf.rig.neutral - rig.neutral
    moved = off[lm[region], 2].mean() - np.median(off[lm, 2])
    assert 0.3 < moved <= 0.55                          # forward, by about its 5 mm
    assert np.linalg.norm(off, axis=1).max() < 0.6      # and nowhere by much more
    none = structured_performer(rig, 0, features={})
    assert np.allclose(none.rig.neutral, rig.neutral) and none.offset_mean < 1e-9


def test_warped_expressions_follow_the_face_and_kept_ones_do_not_change(rig):
    kept = structured_performer(rig, 1, warp=False)
    assert kept.rig.deltas is rig.deltas
    same = structured_performer(rig, 1, warp=True, features={})
    assert np.allclose(same.rig.deltas, rig.deltas)
    wide = structured_performer(rig, 1, warp=True, features={"face_width": 2.0})   # x stretched by ~12 %
    D, Dw = rig.deltas.astype(float), wide.rig.deltas.astype(float)
    big = np.abs(D[..., 0]) > 0.05
    ratio = np.median(Dw[..., 0][big] / D[..., 0][big])
    assert 1.02 < ratio < 1.15
    assert np.allclose(Dw[..., 1:], D[..., 1:], atol=0.05 * np.abs(D).max())


def test_on_ict_differences_are_face_sized_and_parts_without_landmarks_move_rigidly(ict_rig):
    ict = ict_rig
    face = ict.vertex_region("face")
    labels = mesh_components(ict)
    lm = ict.landmark_vertices
    for seed in (0, 1, 2):
        perf = structured_performer(ict, seed)
        off = perf.rig.neutral.astype(float) - ict.neutral
        assert 0.2 < perf.offset_mean < 0.8                                 # 2–8 mm at the landmarks
        assert 0.5 < np.linalg.norm(off[face], axis=1).max() < 1.6          # peaks of 0.5–1.6 cm
        for c in np.setdiff1d(np.unique(labels), np.unique(labels[lm]))[:4]:   # eyeballs, teeth, …
            idx = np.flatnonzero(labels == c)
            X = ict.neutral[idx].astype(float)
            s, R, t = umeyama(X, X + off[idx], with_scale=False)
            assert np.abs(X @ R.T + t - X - off[idx]).max() < 1e-3
