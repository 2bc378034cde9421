"""Actor rig from a neutral scan: known-answer NRICP fits, bad input, and the real james scan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.geometry.meshes import SurfaceQuery
from solver.actor.scan import Scan, actor_from_scan, fit_neutral, read_scan
from solver.actor.scan_landmarks import read_scan_landmarks
from solver.actor.scan_synthetic import face_triangles, remesh_surface, smooth_field, synthetic_face_rig

from tests.conftest import shared_path


def _rot(yaw_deg):
    a = np.radians(yaw_deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@pytest.fixture(scope="module")
def synthetic_case():
    """The synthetic rig, and a 'scan' of it: deformed by a smooth 4 mm field, 5% larger,
    re-meshed (1,500 other vertices, other triangles), in mm, turned 20° and moved."""
    rig, face = synthetic_face_rig()
    truth = 1.05 * (rig.neutral + smooth_field(rig.neutral, amplitude=0.4, wavelength=14.0, seed=1))
    verts, tris = remesh_surface(truth[face], face_triangles(rig, face), 1500, seed=2)
    to_scan = lambda p: 10.0 * p @ _rot(20).T + [30.0, -50.0, 200.0]   # noqa: E731
    scan = Scan(to_scan(verts), tris)
    landmarks = to_scan(truth[rig.landmark_vertices])
    return rig, face, truth, scan, landmarks, to_scan


def test_synthetic_known_answer(synthetic_case):
    """NRICP recovers the deformed, re-meshed surface: fitted face vertices lie within 0.1 mm
    (median) / 1 mm (p95) of the true surface, and within 2.5 mm (median) / 8 mm (p95) of their
    true positions (the tangential part is fixed only by the 68 landmarks and the stiffness; the
    p95 sits at the face region's rim).  Measured: 0.05 / 0.5 mm and 1.3 / 5 mm."""
    rig, face, truth, scan, landmarks, to_scan = synthetic_case
    actor, report = actor_from_scan(rig, scan, landmarks, face)
    s, R, t = report.transform
    truth_rig = s * to_scan(truth) @ R.T + t
    assert report.units.startswith("scan is in mm: scale 0.1")
    surf = SurfaceQuery(truth_rig[face], face_triangles(rig, face)).closest(actor.neutral[face])
    assert np.median(surf.distances) < 0.01 and np.percentile(surf.distances, 95) < 0.1
    err = np.linalg.norm(actor.neutral[face] - truth_rig[face], axis=1)
    assert np.median(err) < 0.25 and np.percentile(err, 95) < 0.8
    assert report.scan_to_fit["median"] < 0.05
    # the eyeball (a separate component) follows by a similarity: still a sphere of the scaled size
    eye = np.arange(rig.n_vertices - 96, rig.n_vertices)
    r0 = np.linalg.norm(rig.neutral[eye] - rig.neutral[eye].mean(0), axis=1)
    r1 = np.linalg.norm(actor.neutral[eye] - actor.neutral[eye].mean(0), axis=1)
    assert np.allclose(r1 / r0, (r1 / r0).mean(), atol=1e-4) and 0.95 < (r1 / r0).mean() < 1.15
    # the expressions came along with their meaning
    jaw = actor.deltas[0][rig.landmark_vertices]
    src = rig.deltas[0][rig.landmark_vertices]
    moving = np.linalg.norm(src, axis=1) > 0.1
    assert np.all(jaw[moving, 1] < 0)
    ratio = np.linalg.norm(jaw, axis=1).sum() / np.linalg.norm(src, axis=1).sum()
    assert 0.9 < ratio < 1.2


def test_units_and_topology(synthetic_case):
    """The same scan in metres, as quads+triangles, fits the same; explicit units override."""
    rig, face, truth, scan, landmarks, _ = synthetic_case
    metres = Scan(scan.vertices / 1000.0, scan.triangles)
    fitted_mm, rep_mm = fit_neutral(rig, scan, landmarks, face)
    fitted_m, rep_m = fit_neutral(rig, metres, landmarks / 1000.0, face)
    assert rep_m.units.startswith("scan is in m: scale 100")
    assert np.abs(fitted_m - fitted_mm).max() < 1e-3
    with pytest.raises(FacecapError, match="unknown scan units"):
        fit_neutral(rig, scan, landmarks, face, units="furlong")
    _, rep = fit_neutral(rig, scan, landmarks, face, units=0.1)
    assert rep.scale == 0.1


def test_obj_with_polygons_and_vertex_index_landmarks(tmp_path, synthetic_case):
    """An OBJ scan with a quad and a pentagon among its triangles is read and split; 68 picked
    scan vertex indices (JSON) work as landmarks."""
    from scipy.spatial import cKDTree

    rig, face, truth, scan, landmarks, _ = synthetic_case
    lines = [f"v {x} {y} {z}" for x, y, z in scan.vertices]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in scan.triangles]
    lines += ["f 1 2 3 4", "f 1 2 3 4 5"]
    path = tmp_path / "scan.obj"
    path.write_text("\n".join(lines) + "\n")
    loaded = read_scan(path)
    assert len(loaded.triangles) == len(scan.triangles) + 2 + 3
    picked = cKDTree(scan.vertices).query(landmarks)[1]
    (tmp_path / "lm.json").write_text(json.dumps(picked.tolist()))
    points = read_scan_landmarks(tmp_path / "lm.json", loaded.vertices)
    assert np.array_equal(points, scan.vertices[picked])
    _, report = fit_neutral(rig, Scan(loaded.vertices, loaded.triangles[:-5]), points, face)
    assert report.fit_to_scan["median"] < 0.02


@pytest.mark.parametrize("landmarks, message", [
    (None, "no scan landmarks given"),
    (np.zeros((67, 3)), "67 landmarks, expected 68"),
    (np.zeros((68, 2)), r"shape \(68, 2\)"),
    ("nan", "NaN or infinite"),
    ("shuffled", "do not fit the rig's landmark vertices like a face"),
    (list(range(67)), "67 landmark vertex indices"),
])
def test_bad_landmarks(synthetic_case, landmarks, message):
    rig, face, truth, scan, good, _ = synthetic_case
    if isinstance(landmarks, str):
        bad = good.copy()
        if landmarks == "nan":
            bad[5] = np.nan
        else:
            bad = bad[np.random.default_rng(0).permutation(68)]
        landmarks = bad
    with pytest.raises(FacecapError, match=message):
        actor_from_scan(rig, scan, landmarks, face)


def test_no_faces_and_no_region(tmp_path, synthetic_case):
    rig, face, truth, scan, landmarks, _ = synthetic_case
    path = tmp_path / "cloud.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in scan.vertices))
    with pytest.raises(FacecapError, match="no faces"):
        read_scan(path)
    with pytest.raises(FacecapError, match="no face region"):
        actor_from_scan(rig, scan, landmarks, None)


# ------------------------------------------------------------------------------ real data
JAMES = ("scans", "menpo3d_james")


def _ict_face(folder):
    return json.loads((folder / "vertex_indices.json").read_text())["idx_to_fitting_verts"]


@pytest.mark.slow
def test_james_landmark_checks(ict_rig):
    """james.ljson (menpo group order) is put into iBUG order and fits at 0.086 of the eye
    distance; mirrored or in the file's raw order it is refused with a hint."""
    from solver.actor.scan_landmarks import IBUG_MIRROR, check_scan_landmarks, read_scan_landmarks
    folder = shared_path(*JAMES)
    lm = read_scan_landmarks(folder / "james.ljson")
    rig_lm = ict_rig.landmark_basis()[0]
    fit = check_scan_landmarks(lm, rig_lm)
    assert 0.05 < fit.relative_residual < 0.12 and 0.08 < fit.scale < 0.11
    with pytest.raises(FacecapError, match="left and right are swapped"):
        check_scan_landmarks(lm[IBUG_MIRROR], rig_lm)
    raw = np.array(json.loads((folder / "james.ljson").read_text())["groups"]["LJSON"]["landmarks"]["points"])
    with pytest.raises(FacecapError, match="RMS residual"):
        check_scan_landmarks(raw, rig_lm)
    with pytest.raises(FacecapError, match="do not fit"):
        check_scan_landmarks(np.random.default_rng(1).normal(size=(68, 3)) * 50, rig_lm)


@pytest.mark.slow
def test_james_actor_rig(ict_rig):
    """ICT fitted to the real james scan (mm, found from the landmarks): the fitted face lies on
    the scan (scan → fitted surface mean < 1.5 mm; measured 0.7 mm), jawOpen still opens the
    jaw by about as much (chin landmark drop within 15%; measured −2.78 vs −2.82 cm), and every
    shape's delta at the 68 landmark vertices stays within 0.7–1.6× the template's (measured
    0.95–1.45, median 1.16; mouthRollUpper highest)."""
    folder = shared_path(*JAMES)
    ict = shared_path("rigs", "ict_facekit")
    actor, report = actor_from_scan(ict_rig, folder / "james.obj", folder / "james.ljson", _ict_face(ict))
    print(report.summary())
    assert report.units.startswith("scan is in mm")
    assert report.scan_to_fit["mean"] < 0.15 and report.fit_to_scan["median"] < 0.05
    assert actor.names == ict_rig.names and actor.n_vertices == ict_rig.n_vertices
    lv = ict_rig.landmark_vertices
    k = ict_rig.names.index("jawOpen")
    src, dst = ict_rig.deltas[k][lv[8], 1], actor.deltas[k][lv[8], 1]
    assert src < -2.0 and abs(dst / src - 1) < 0.15
    num = np.linalg.norm(actor.deltas[:, lv], axis=2).sum(1)
    den = np.linalg.norm(ict_rig.deltas[:, lv], axis=2).sum(1)
    ratio = num / den
    assert ratio.min() > 0.7 and ratio.max() < 1.6, dict(zip(ict_rig.names, ratio.round(2)))
    # the back of the head and the eyeballs were not dragged onto the scan: they moved smoothly
    # (the same similarity-like change as the face), eyeballs stayed spheres
    eye = np.arange(21451, 22221)
    r0 = np.linalg.norm(ict_rig.neutral[eye] - ict_rig.neutral[eye].mean(0), axis=1)
    r1 = np.linalg.norm(actor.neutral[eye] - actor.neutral[eye].mean(0), axis=1)
    assert np.std(r1 / r0) < 1e-3


@pytest.mark.slow
def test_ict_known_answer(ict_rig):
    """ICT's own face region re-meshed (6,000 Delaunay vertices), 5% larger plus a smooth 4 mm
    field, in mm: the fitted ICT face lies within 0.2 mm (median) / 1.5 mm (p95) of the true
    surface and within 2.5 mm / 7 mm of the true vertex positions (measured 0.07 / 0.76 mm and
    1.4 / 4.5 mm; benchmarks/bench_scan_fit.py --ict-known-answer)."""
    ict = shared_path("rigs", "ict_facekit")
    face = np.array(_ict_face(ict))
    truth = 1.05 * (ict_rig.neutral.astype(np.float64) + smooth_field(ict_rig.neutral, 0.4, 14.0, seed=1))
    ft = face_triangles(ict_rig, face)
    verts, tris = remesh_surface(truth[face], ft, 6000, seed=2)
    to_scan = lambda p: 10.0 * p + [3.0, -5.0, 20.0]   # noqa: E731
    actor, report = actor_from_scan(ict_rig, Scan(to_scan(verts), tris),
                                    to_scan(truth[ict_rig.landmark_vertices]), face)
    s, R, t = report.transform
    truth_rig = s * to_scan(truth) @ R.T + t
    surf = SurfaceQuery(truth_rig[face], ft).closest(actor.neutral[face]).distances
    assert np.median(surf) < 0.02 and np.percentile(surf, 95) < 0.15
    err = np.linalg.norm(actor.neutral[face] - truth_rig[face], axis=1)
    assert np.median(err) < 0.25 and np.percentile(err, 95) < 0.7


def test_progress_callback_reports_steps_and_changes_nothing(synthetic_case):
    from solver.actor.nricp import NonRigidICP

    rig, face, truth, scan, landmarks, _ = synthetic_case
    quick = dict(stiffness=(50.0, 8.0, 1.2), landmark_weight=(3.0, 1.5, 0.7))   # 3 steps: fast
    seen = []
    actor, _ = actor_from_scan(rig, scan, landmarks, face, nricp=NonRigidICP(**quick),
                               progress=lambda f, m: seen.append((f, m)))
    plain, _ = actor_from_scan(rig, scan, landmarks, face, nricp=NonRigidICP(**quick))
    np.testing.assert_array_equal(actor.neutral, plain.neutral)
    np.testing.assert_array_equal(actor.deltas, plain.deltas)
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    messages = [m for _, m in seen]
    assert sum("stiffness step" in m for m in messages) == 3
    assert sum("deformation transfer, shape" in m for m in messages) == rig.n_shapes
