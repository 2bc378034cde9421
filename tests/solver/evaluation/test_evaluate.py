"""Evaluation against ground truth: exact per-vertex errors, alignment, nearest surface, regions,
frame matching, and clear errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver.errors import FacecapError
from solver.evaluation.evaluate import (Correspondences, default_regions, evaluate_meshes, evaluate_weights,
                             expression_labels, outer_ring, weight_vertex_errors)
from solver.evaluation.ground_truth import match_frames, read_landmarks, read_meshes, read_weights
from solver.retarget.livelink import write_weights_csv
from solver.rig import Rig
from solver.geometry.meshes import closest_points_on_triangles, surface_distance, triangulate

from tests.conftest import shared_path

NAMES = ["jawOpen", "mouthSmile_L", "eyeBlink_L", "browDown_L"]


def grid_rig(n: int = 12, seed: int = 0) -> Rig:
    """A curved n×n grid face (triangles); shapes move the inner vertices only, so the outer two
    rings are rigid (usable as alignment correspondences)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-5, 5, n), np.linspace(-6, 6, n))
    z = 3.0 - 0.05 * (x ** 2 + y ** 2)
    neutral = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    tris = np.concatenate([np.column_stack([a, a + 1, a + n + 1]), np.column_stack([a, a + n + 1, a + n])])
    inner = ((np.abs(x) < 3.5) & (np.abs(y) < 4.5)).ravel()
    lower, upper = inner & (neutral[:, 1] < 0), inner & (neutral[:, 1] >= 0)
    deltas = np.zeros((len(NAMES), n * n, 3))
    deltas[0, lower] = [0, -1.0, -0.3]
    deltas[1, lower] = rng.normal(0, 0.3, (lower.sum(), 3))
    deltas[2, upper] = [0, -0.4, 0.1]
    deltas[3, upper] = rng.normal(0, 0.2, (upper.sum(), 3))
    return Rig(neutral, deltas, NAMES, face_indices=tris.ravel().astype(np.int32),
               face_offsets=np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int32))


def rigid_vertices(rig: Rig) -> np.ndarray:
    return np.flatnonzero(np.abs(rig.deltas).sum((0, 2)) == 0)


def weights_pair(T: int = 6, seed: int = 1):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 1, (T, len(NAMES))), rng.uniform(0, 1, (T, len(NAMES)))


def subdivide(vertices: np.ndarray, tris: np.ndarray):
    """Midpoint subdivision: the same surface with more vertices and another topology."""
    v = list(vertices)
    mid = {}

    def m(a, b):
        key = (min(a, b), max(a, b))
        if key not in mid:
            mid[key] = len(v)
            v.append((vertices[a] + vertices[b]) / 2)
        return mid[key]

    out = []
    for a, b, c in tris:
        ab, bc, ca = m(a, b), m(b, c), m(c, a)
        out += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
    return np.array(v), np.array(out)


def test_weight_errors_equal_per_vertex_norms_of_the_meshes():
    rig = grid_rig()
    W, G = weights_pair()
    everything = {"face": np.arange(rig.n_vertices)}
    ev = evaluate_weights(rig, W, G, everything)
    for t in range(len(W)):
        expect = np.linalg.norm(rig.shape(W[t]) - rig.shape(G[t]), axis=1)
        np.testing.assert_allclose(ev.vertex_values(t, rig.n_vertices), expect, rtol=1e-5, atol=1e-6)
        assert ev.total_cm2()[t] == pytest.approx((expect ** 2).sum(), rel=1e-5)
        assert ev.mean_cm()[t] == pytest.approx(expect.mean(), rel=1e-5)
    # the same answer from the meshes themselves
    meshes = [rig.shape(g) for g in G]
    ev2 = evaluate_meshes(rig, W, meshes, regions=everything)
    assert ev2.method == "per-vertex"
    np.testing.assert_allclose(ev2.errors, ev.errors, rtol=1e-5, atol=1e-6)


def test_another_rig_of_the_same_topology_as_ground_truth():
    rig = grid_rig()
    reduced = rig.subset(["jawOpen", "eyeBlink_L"])
    W, G = weights_pair()
    idx = np.arange(rig.n_vertices)
    err = weight_vertex_errors(reduced, W[:, [0, 2]], G, idx, gt_rig=rig)
    expect = np.linalg.norm(np.stack([reduced.shape(w) for w in W[:, [0, 2]]]) -
                            np.stack([rig.shape(g) for g in G]), axis=2)
    np.testing.assert_allclose(err, expect, rtol=1e-5, atol=1e-6)


def test_lost_frames_are_nan_rows_and_left_out_of_the_summary():
    rig = grid_rig()
    W, G = weights_pair()
    W[2] = np.nan
    ev = evaluate_weights(rig, W, G, {"face": np.arange(rig.n_vertices)})
    assert ev.lost.tolist() == [False, False, True, False, False, False]
    ok = ~ev.lost
    assert ev.summary()["face"]["total_cm2"] == pytest.approx(ev.total_cm2()[ok].mean())


@pytest.mark.parametrize("with_scale", [False, True])
def test_rigidly_moved_ground_truth_gives_the_same_errors_after_alignment(with_scale):
    rig = grid_rig()
    W, G = weights_pair()
    regions = {"face": np.arange(rig.n_vertices)}
    reference = evaluate_meshes(rig, W, [rig.shape(g) for g in G], regions=regions)
    rng = np.random.default_rng(5)
    moved = []
    for g in G:
        R = Rotation.from_rotvec(rng.normal(0, 0.8, 3)).as_matrix()
        s = rng.uniform(5, 15) if with_scale else 1.0        # e.g. a scan in mm
        moved.append(s * rig.shape(g) @ R.T + rng.normal(0, 20, 3))
    rigid = rigid_vertices(rig)
    corr = Correspondences(rig_index=rigid, gt_index=rigid)
    ev = evaluate_meshes(rig, W, moved, regions=regions, correspondences=corr, with_scale=with_scale)
    np.testing.assert_allclose(ev.errors, reference.errors, atol=2e-5)
    s, R, t = ev.gt_transforms[0]
    assert s == pytest.approx(1.0) if not with_scale else s < 1.0


def test_different_topology_by_nearest_surface_is_zero_on_the_exact_surface():
    rig = grid_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    W, _ = weights_pair(T=3)
    gt_meshes, gt_tris = [], None
    for w in W:                       # ground truth = the solved surface, re-meshed
        v, gt_tris = subdivide(rig.shape(w), tris)
        gt_meshes.append(v)
    rigid = rigid_vertices(rig)
    corr = Correspondences(rig_index=rigid, gt_index=rigid)   # subdivide keeps the old vertices first
    ev = evaluate_meshes(rig, W, gt_meshes, gt_tris, regions={"face": np.arange(rig.n_vertices)},
                         correspondences=corr)
    assert ev.method == "nearest-surface" and ev.on == "rig"
    assert np.nanmax(ev.errors) < 1e-9
    back = evaluate_meshes(rig, W, gt_meshes, gt_tris, regions={"face": np.arange(len(gt_meshes[0]))},
                           correspondences=corr, on="ground-truth")
    assert np.nanmax(back.errors) < 1e-9


def test_surface_distance_matches_brute_force():
    rig = grid_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    V = rig.neutral.astype(np.float64)
    rng = np.random.default_rng(3)
    P = np.concatenate([V[rng.integers(0, len(V), 200)] + rng.normal(0, 0.5, (200, 3)),
                        rng.uniform(-20, 20, (50, 3))])                       # near and far points
    brute = np.array([np.linalg.norm(p - closest_points_on_triangles(np.repeat(p[None], len(tris), 0),
                                                                      V[tris[:, 0]], V[tris[:, 1]], V[tris[:, 2]]),
                                     axis=1).min() for p in P])
    np.testing.assert_allclose(surface_distance(P, V, tris, k=4), brute, atol=1e-9)


def test_registration_hook_gives_per_vertex_errors():
    rig = grid_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    W, G = weights_pair(T=2)
    truth = [rig.shape(g) for g in G]
    remeshed = [subdivide(t, tris) for t in truth]
    calls = []

    def register(gt_vertices, gt_triangles, template):   # stands in for non-rigid ICP
        calls.append(len(gt_vertices))
        return gt_vertices[: rig.n_vertices]             # the subdivision keeps the old vertices first

    ev = evaluate_meshes(rig, W, [v for v, _ in remeshed], remeshed[0][1], {"face": np.arange(rig.n_vertices)},
                         registration=register)
    ref = evaluate_meshes(rig, W, truth, regions={"face": np.arange(rig.n_vertices)})
    assert ev.method == "per-vertex" and len(calls) == 2
    np.testing.assert_allclose(ev.errors, ref.errors, atol=1e-6)


def test_outer_ring_skips_inner_holes():
    n = 12
    rig = grid_rig(n)
    ij = np.indices((n, n)).reshape(2, -1).T       # (row, col) of each vertex
    block = (ij.min(1) >= 2) & (ij.max(1) <= 9)
    hole = (np.abs(ij - 5.5).max(1) <= 1)          # a 4×4 hole in the middle of the block
    region = np.flatnonzero(block & ~hole)
    ring = outer_ring(region, rig.neutral, rig.face_indices, rig.face_offsets)
    expect = np.flatnonzero(block & ((ij.min(1) == 2) | (ij.max(1) == 9)))
    np.testing.assert_array_equal(np.sort(ring), expect)
    # a region reaching the mesh border: the border loop is the outer ring
    ring_all = outer_ring(np.arange(n * n), rig.neutral, rig.face_indices, rig.face_offsets)
    np.testing.assert_array_equal(np.sort(ring_all), np.flatnonzero((ij.min(1) == 0) | (ij.max(1) == n - 1)))


def test_default_regions_from_the_shapes():
    rig = grid_rig()
    reg = default_regions(rig)
    moved = np.flatnonzero(np.linalg.norm(rig.deltas, axis=2).max(0) > 0.01)
    assert set(reg["face"]) < set(moved)                         # the moved area minus its edge
    assert set(reg["mouth"]) <= set(reg["face"]) and set(reg["eyes"]) <= set(reg["face"])
    assert (rig.neutral[reg["mouth"], 1] < 0).all() and (rig.neutral[reg["eyes"], 1] >= 0).all()


def test_expression_labels_merge_sides():
    labels = expression_labels(np.array([[0.9, 0, 0], [0, 0.6, 0], [0.2, 0, 0.1]]),
                               ["mouthSmile_L", "EyeBlinkLeft", "jawOpen"])
    assert labels == ["mouthSmile", "EyeBlink", "(none ≥ 0.5)"]


# ------------------------------------------------------------------ bad input
def test_other_vertex_count_without_correspondences_is_a_clear_error():
    rig = grid_rig()
    W, G = weights_pair(T=1)
    with pytest.raises(FacecapError, match="correspondences"):
        evaluate_meshes(rig, W, [np.zeros((10, 3))], np.array([[0, 1, 2]]))


def test_weights_for_other_shape_names_are_a_clear_error(tmp_path):
    rig = grid_rig()
    path = tmp_path / "other.csv"
    write_weights_csv(path, ["cheekPuff", "noseSneer_L"], np.zeros((3, 2)), [0, 0.1, 0.2])
    with pytest.raises(FacecapError, match="match none of the rig's shapes"):
        read_weights(path, rig, "ground truth")
    partial = tmp_path / "partial.csv"
    write_weights_csv(partial, ["jawOpen"], np.zeros((3, 1)), [0, 0.1, 0.2])
    with pytest.raises(FacecapError, match="no column for the rig shapes"):
        read_weights(partial, rig, "solved")
    take = read_weights(partial, rig, "ground truth", allow_missing=True)
    assert take.weights.shape == (3, len(NAMES)) and take.notes


def test_frames_that_do_not_overlap_are_a_clear_error():
    with pytest.raises(FacecapError, match="do not overlap"):
        match_frames(np.arange(10), np.arange(10) / 30, np.arange(100, 110), None, "frame")
    with pytest.raises(FacecapError, match="do not overlap.*--time-offset"):
        match_frames(None, np.arange(10) / 30, None, 5000 + np.arange(10) / 30)
    ia, ib = match_frames(None, np.arange(10) / 30, None, 5000 + np.arange(0, 20) / 60, time_offset=-5000)
    np.testing.assert_array_equal(ia, np.arange(10))
    np.testing.assert_array_equal(ib, np.arange(0, 20, 2))
    ia, ib = match_frames(np.arange(5, 15), None, np.arange(10, 20), None)
    assert ia.tolist() == list(range(5, 10)) and ib.tolist() == list(range(5))


def test_mesh_folder_frame_numbers_from_names(tmp_path):
    for f in (12, 3):
        (tmp_path / f"smile_{f:04d}.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    take = read_meshes(tmp_path)
    assert take.frames.tolist() == [3, 12] and take.labels == ["smile_0003", "smile_0012"]
    assert take.triangles.tolist() == [[0, 1, 2]]
    (tmp_path / "neutral.obj").write_text("v 0 0 0\n")
    with pytest.raises(FacecapError, match="no frame number"):
        read_meshes(tmp_path)


# ------------------------------------------------------------------ CLI
def test_evaluate_cli_tables_report_and_heatmap(tmp_path, capsys):
    from solver.cli import main

    rig = grid_rig()
    rig_path = tmp_path / "rig.npz"
    rig.save(rig_path)
    W, G = weights_pair(T=8)
    times = np.arange(8) / 30
    write_weights_csv(tmp_path / "a.csv", rig.names, W, times)
    write_weights_csv(tmp_path / "b.csv", rig.names, 0.5 * (W + G), times)
    write_weights_csv(tmp_path / "gt.csv", rig.names, G, times)
    code = main(["evaluate", "--rig", str(rig_path), "--weights", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                 "--labels", "A", "B", "--gt-weights", str(tmp_path / "gt.csv"), "--report", str(tmp_path / "r.csv"),
                 "--heatmap", str(tmp_path / "h.png"), "--heatmap-frames", "2", "5"])
    out = capsys.readouterr().out
    assert code == 0 and "face cm²" in out and "per frame" in out
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 8 and lines[0].startswith("take,frame,time,expression,lost,face_mean_cm")
    assert (tmp_path / "h.png").stat().st_size > 1000
    # the flag repeated (and mixed with several after one flag): every file is evaluated, none replaced
    write_weights_csv(tmp_path / "c.csv", rig.names, G, times)
    code = main(["evaluate", "--rig", str(rig_path), "--weights", str(tmp_path / "a.csv"), "--labels", "A",
                 "--weights", str(tmp_path / "b.csv"), str(tmp_path / "c.csv"), "--labels", "B", "C",
                 "--gt-weights", str(tmp_path / "gt.csv"), "--report", str(tmp_path / "r3.csv")])
    assert code == 0
    rows = (tmp_path / "r3.csv").read_text().splitlines()[1:]
    assert len(rows) == 3 * 8 and [r.split(",")[0] for r in rows[::8]] == ["A", "B", "C"]
    first = [r.split(",")[5] for r in rows]
    assert len(set(first[16:])) == 1 and float(first[16]) < 1e-9 < float(first[0])   # C is the truth itself
    capsys.readouterr()
    # frames that do not overlap: one line, exit 2
    write_weights_csv(tmp_path / "late.csv", rig.names, G, times, frames=np.arange(100, 108))
    code = main(["evaluate", "--rig", str(rig_path), "--weights", str(tmp_path / "a.csv"),
                 "--gt-weights", str(tmp_path / "late.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "do not overlap" in err and len(err.strip().splitlines()) == 1
    # a take with every frame lost: one line, exit 2 (it printed an empty table with exit 0); beside
    # a solved take, a warning
    write_weights_csv(tmp_path / "lost.csv", rig.names, np.full_like(W, np.nan), times)
    code = main(["evaluate", "--rig", str(rig_path), "--weights", str(tmp_path / "lost.csv"),
                 "--gt-weights", str(tmp_path / "gt.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "no frame was solved" in err and len(err.strip().splitlines()) == 1
    code = main(["evaluate", "--rig", str(rig_path), "--weights", str(tmp_path / "a.csv"), str(tmp_path / "lost.csv"),
                 "--gt-weights", str(tmp_path / "gt.csv")])
    assert code == 0 and "warning: lost: no frame was solved" in capsys.readouterr().err


# ------------------------------------------------------------------ real data
@pytest.mark.slow
def test_ict_regions_and_james_landmarks(ict_rig, tmp_path):
    from solver.actor.scan_landmarks import IBUG_MIRROR

    vij = shared_path("rigs", "ict_facekit", "vertex_indices.json")
    import json

    fitting = np.array(json.loads(vij.read_text())["idx_to_fitting_verts"])
    reg = default_regions(ict_rig, vij)
    dropped = np.setdiff1d(fitting, reg["face"])
    assert 0 < len(dropped) < 0.1 * len(fitting) and set(reg["face"]) < set(fitting)
    assert set(reg["mouth"]) < set(reg["face"]) and set(reg["eyes"]) < set(reg["face"])
    assert not np.isin(ict_rig.landmark_vertices[36:48], dropped).any()   # eye corners/lids stay
    corr = read_landmarks(shared_path("scans", "menpo3d_james", "james.ljson"), ict_rig)
    assert corr.gt_points.shape == (68, 3) and corr.rig_index.tolist() == ict_rig.landmark_vertices.tolist()
    flat = tmp_path / "collinear.json"      # as fit-actor --scan refuses them (it aligned anyhow: 32.8 cm)
    flat.write_text(json.dumps([[float(k), 2.0 * k, 0.0] for k in range(68)]))
    with pytest.raises(FacecapError, match="ground-truth landmarks: .*flat or collinear"):
        read_landmarks(flat, ict_rig)
    mirrored = ict_rig.neutral[ict_rig.landmark_vertices][IBUG_MIRROR]
    flat.write_text(json.dumps(mirrored.tolist()))
    with pytest.raises(FacecapError, match="mirrored"):
        read_landmarks(flat, ict_rig)


def test_correspondence_files(tmp_path):
    from solver.evaluation.ground_truth import read_correspondences

    rig = grid_rig()
    good = tmp_path / "pairs.json"
    good.write_text('{"pairs": [[5, 0], [6, 1], [7, 2]]}')
    c = read_correspondences(good, rig.n_vertices)
    assert c.gt_index.tolist() == [5, 6, 7] and c.rig_index.tolist() == [0, 1, 2]
    bad = tmp_path / "bad.json"
    bad.write_text("[[1, 2]]")
    with pytest.raises(FacecapError, match="at least 3"):
        read_correspondences(bad, rig.n_vertices)
    bad.write_text("[[1, 2], [3, 4], [5, 9999]]")
    with pytest.raises(FacecapError, match="rig vertex indices"):
        read_correspondences(bad, rig.n_vertices)
