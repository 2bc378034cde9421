"""Marker trajectories → rig weights: readers, alignment, bounded L1/Tikhonov fit, marker maps."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError, InputFileError
from solver.prior.markers import (ANIMFACE_ICT_MAP, MarkerTrajectories, fit_weights_3d, load_marker_map,
                            marker_map_from_landmarks, read_c3d, read_markers, read_markers_csv,
                            solve_marker_weights, umeyama)
from solver.rig import Rig
from tests.conftest import shared_path


def _rig(rng, V=60, N=6):
    neutral = rng.normal(0, 5, (V, 3))
    deltas = rng.normal(0, 1, (N, V, 3))
    names = ["browDown_L", "eyeBlink_L", "jawOpen", "mouthClose", "mouthSmile_L", "noseSneer_L"][:N]
    return Rig(neutral, deltas, names)


def _markers_from_rig(rig, W, verts, names, rng, scale=10.0):
    T = len(W)
    pos = np.empty((T, len(verts), 3))
    for k in range(T):
        R = cv2.Rodrigues(rng.normal(0, 0.3, 3))[0]
        t = rng.normal(0, 20, 3)
        shape = rig.shape(W[k])[verts]
        pos[k] = (scale * shape) @ R.T + t  # markers in other units and head pose
    return MarkerTrajectories(names, pos, np.arange(T) / 60.0, np.arange(T))


def test_umeyama_recovers_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(10, 3))
    R = cv2.Rodrigues(np.array([0.3, -0.2, 0.5]))[0]
    dst = 2.5 * src @ R.T + [1, 2, 3]
    s, R2, t = umeyama(src, dst)
    assert s == pytest.approx(2.5) and np.allclose(R2, R) and np.allclose(t, [1, 2, 3])


@pytest.mark.parametrize("relative", [False, True])
def test_exact_recovery_under_rigid_motion_and_scale(relative):
    rng = np.random.default_rng(1)
    rig = _rig(rng)
    verts = rng.choice(rig.n_vertices, 25, replace=False)
    names = [f"m{i}" for i in range(25)]
    W = rng.uniform(0, 1, (12, rig.n_shapes))
    W[rng.random(W.shape) < 0.3] = 0.0
    W[0] = 0.0  # reference frame: the performer at rest
    traj = _markers_from_rig(rig, W, verts, names, rng)
    res = solve_marker_weights(rig, traj, dict(zip(names, verts.tolist())), beta=1e-9, eps=1e-10,
                               relative=relative, passes=200, tol=1e-10)
    np.testing.assert_allclose(res.weights, W, atol=1e-5)
    assert res.scale == pytest.approx(0.1, rel=1e-6)
    assert np.nanmax(res.rms) < 1e-5


def test_fit_respects_bounds_and_l1_shrinks():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(30, 4))
    a_true = np.array([1.6, -0.5, 0.5, 0.3])  # outside the box in two coordinates
    a = fit_weights_3d(B, B @ a_true, beta=1e-8, eps=1e-10)
    assert np.all(a >= 0) and np.all(a <= 1)
    assert a[0] == pytest.approx(1.0, abs=1e-9) and a[1] == pytest.approx(0.0, abs=1e-9)
    # a larger L1 weight shrinks the total weight
    a_l1 = fit_weights_3d(B, B @ np.array([0.5, 0.2, 0.5, 0.3]), beta=20.0)
    a_0 = fit_weights_3d(B, B @ np.array([0.5, 0.2, 0.5, 0.3]), beta=1e-8)
    assert a_l1.sum() < a_0.sum() - 0.05
    with pytest.raises(ValueError):
        fit_weights_3d(B, B @ a_true, eps=0.0)


def test_qp_matches_scipy_bvls_reference():
    rng = np.random.default_rng(6)
    for _ in range(5):
        B = rng.normal(size=(40, 8))
        d = B @ rng.uniform(-0.3, 1.3, 8) + rng.normal(0, 0.1, 40)
        for beta in (1e-3, 0.5):
            a = fit_weights_3d(B, d, beta, 1e-4)
            ref = fit_weights_3d(B, d, beta, 1e-4, method="bvls")
            np.testing.assert_allclose(a, ref, atol=1e-7)


def test_missing_markers_and_too_few(tmp_path):
    rng = np.random.default_rng(3)
    rig = _rig(rng)
    verts = rng.choice(rig.n_vertices, 10, replace=False)
    names = [f"m{i}" for i in range(10)]
    W = np.zeros((3, rig.n_shapes))
    W[1, 2] = 0.7
    traj = _markers_from_rig(rig, W, verts, names, rng)
    traj.positions[1, :2] = np.nan  # two markers occluded: still solvable
    traj.positions[2, :8] = np.nan  # only two seen: weights NaN, no crash
    res = solve_marker_weights(rig, traj, dict(zip(names, verts.tolist())), beta=1e-9, eps=1e-10,
                               passes=200, tol=1e-10)
    assert res.weights[1, 2] == pytest.approx(0.7, abs=1e-4)
    assert np.isnan(res.weights[2]).all()
    with pytest.raises(FacecapError, match="in the marker map"):
        solve_marker_weights(rig, traj, {"m0": 1, "other": 2})


def test_csv_reader_and_errors(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("frame,maya_time_film24,time_s,A_x,A_y,A_z,B_x,B_y,B_z\n"
                    "0,0,0.0,1,2,3,4,5,6\n1,0.4,0.0166667,1.5,2,3,,,\n")
    traj = read_markers(path)
    assert traj.names == ["A", "B"] and traj.positions.shape == (2, 2, 3)
    assert np.isnan(traj.positions[1, 1]).all() and traj.positions[1, 0, 0] == 1.5
    assert traj.times[1] == pytest.approx(1 / 60, abs=1e-6)
    path.write_text("frame,time_s,A_x,A_y,A_z\n0,0,1,2,3\n1,0.1,1,x,3\n")
    with pytest.raises(InputFileError, match=r":3: 'x' is not a number"):
        read_markers_csv(path)
    path.write_text("frame,time_s,A_x,A_y,A_z\n0,0,1,2\n")
    with pytest.raises(InputFileError, match=r":2: row has 4 cells"):
        read_markers_csv(path)
    path.write_text("frame,time,foo\n0,0,1\n")
    with pytest.raises(InputFileError, match="no '<marker>_x"):
        read_markers_csv(path)


@pytest.mark.filterwarnings("ignore:No analog data")
def test_c3d_round_trip(tmp_path):
    c3d = pytest.importorskip("c3d")
    rng = np.random.default_rng(4)
    T, M = 5, 4
    pos = rng.uniform(-100, 100, (T, M, 3)).astype(np.float32)
    writer = c3d.Writer(point_rate=60.0)
    writer.set_point_labels(["ForeHead_M", "NoseTop", "Chin", "Mouth_Up"])
    for k in range(T):
        pts = np.zeros((M, 5), np.float32)
        pts[:, :3] = pos[k]
        if k == 2:
            pts[1, 3] = -1.0  # marker 1 not reconstructed in frame 2
        writer.add_frames([(pts, np.zeros((0, 0)))])
    path = tmp_path / "take.c3d"
    with open(path, "wb") as fh:
        writer.write(fh)
    traj = read_markers(path)
    assert traj.names == ["ForeHead_M", "NoseTop", "Chin", "Mouth_Up"]
    assert traj.positions.shape == (T, M, 3)
    ok = np.isfinite(traj.positions).all(2)
    assert not ok[2, 1] and ok.sum() == T * M - 1
    np.testing.assert_allclose(traj.positions[ok], pos[ok], rtol=1e-5)
    np.testing.assert_allclose(np.diff(traj.times), 1 / 60)
    with pytest.raises(InputFileError):
        read_c3d(tmp_path / "missing.c3d")


def test_marker_map_file_errors(tmp_path):
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"A": 3, "B": 5}))
    assert load_marker_map(p, 10) == {"A": 3, "B": 5}
    with pytest.raises(InputFileError, match="not a vertex index"):
        load_marker_map(p, 4)
    p.write_text("[1, 2]")
    with pytest.raises(InputFileError, match="JSON object"):
        load_marker_map(p)
    p.write_text("{")
    with pytest.raises(InputFileError, match="not valid JSON"):
        load_marker_map(p)


def test_marker_map_from_landmarks_synthetic():
    rng = np.random.default_rng(5)
    rig = _rig(rng, V=80)
    rig = rig.with_landmarks(rng.choice(80, 68, replace=False))
    on = rng.choice(80, 12, replace=False)  # markers sit exactly on these vertices
    names = [f"m{i}" for i in range(12)]
    pos = 7.0 * rig.neutral[on] @ cv2.Rodrigues(np.array([0.1, 0.5, -0.2]))[0].T + 3.0
    traj = MarkerTrajectories(names, pos[None], np.zeros(1), np.zeros(1, int))
    lm_of_vertex = {int(v): i for i, v in enumerate(rig.landmark_vertices)}
    known = {n: lm_of_vertex[int(v)] for n, v in zip(names, on) if int(v) in lm_of_vertex}
    assert len(known) >= 4
    mapping = marker_map_from_landmarks(rig, traj, known)
    assert mapping == {n: int(v) for n, v in zip(names, on)}


@pytest.mark.slow
def test_animface_map_on_ict_solves_jaw_opening(ict_rig):
    csv_path = shared_path("mocap", "animface_markers", "JawMoCap.markers.csv")
    mapping = load_marker_map(ANIMFACE_ICT_MAP, ict_rig.n_vertices)
    assert len(mapping) == 41
    # mapped vertices of obvious landmarks sit close to the rig's own landmark vertices
    nose_tip = ict_rig.neutral[ict_rig.landmark_vertices[30]]
    assert np.linalg.norm(ict_rig.neutral[mapping["NoseHead"]] - nose_tip) < 1.5
    traj = read_markers_csv(csv_path)
    sub = MarkerTrajectories(traj.names, traj.positions[::80], traj.times[::80], traj.frames[::80])
    res = solve_marker_weights(ict_rig, sub, mapping)
    jaw = res.weights[:, ict_rig.names.index("jawOpen")]
    chin = sub.select(["Chin"])[:, 0, 1]
    # the jaw-opening shape follows the chin marker going down
    assert np.corrcoef(jaw, -chin)[0, 1] > 0.8
    assert np.all((res.weights >= 0) & (res.weights <= 1))
