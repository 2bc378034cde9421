"""``python -m solver solve`` and ``calibrate``: outputs and one-line errors on bad input."""

import json

import cv2
import numpy as np
import pytest

from solver.cli import main
from solver.landmarks.io import LandmarkTrack, write_landmarks_csv
from solver.retarget.livelink import read_livelink_csv
from solver.tracking.pose import project
from solver.rig import Rig

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
FRONTAL = np.diag([1.0, -1.0, -1.0])
NAMES = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp_L", "eyeBlink_L"]


@pytest.fixture
def setup(tmp_path):
    """A small rig .npz, its landmark-vertex JSON, a camera JSON, and an exact landmark CSV."""
    rng = np.random.default_rng(0)
    neutral = rng.normal(0, 1, (100, 3)) * [6, 7, 3] + [0, 0, 8]
    deltas = rng.normal(0, 0.6, (len(NAMES), 100, 3))
    lmv = np.arange(68) + 16
    rig = Rig(neutral, deltas, NAMES, lmv)
    rig.save(tmp_path / "rig.npz")
    (tmp_path / "lmv.json").write_text(json.dumps(lmv.tolist()))
    (tmp_path / "cam.json").write_text(json.dumps(dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)))
    T = 12
    W = np.clip(0.5 + 0.4 * np.sin(np.arange(T)[:, None] * 0.3 + np.arange(len(NAMES))), 0, 1)
    pts = np.empty((T, 68, 2))
    for k in range(T):
        rvec = cv2.Rodrigues(FRONTAL @ cv2.Rodrigues(np.array([0, 0.1 * np.sin(k / 5), 0]))[0])[0].ravel()
        pts[k] = project(rig.shape(W[k])[lmv], rvec, np.array([0.5, 0, 55.0]), K)
    pts[5] = np.nan  # a lost frame
    track = LandmarkTrack(np.arange(T), np.arange(T) / 30, pts, 640, 480)
    write_landmarks_csv(tmp_path / "lm.csv", track)
    return tmp_path, W


def solve_args(d, *extra, out="w.csv"):
    return ["solve", "--rig", str(d / "rig.npz"), "--landmark-vertices", str(d / "lmv.json"),
            "--landmarks", str(d / "lm.csv"), "--camera", str(d / "cam.json"), "--out", str(d / out), *extra]


def run_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_solve_writes_live_link_csv(setup, capsys):
    d, W = setup
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed")) == 0
    assert "solved 12 frames (1 without a face)" in capsys.readouterr().out
    take = read_livelink_csv(d / "w.csv")
    assert take.names == NAMES
    assert take.weights.shape == (12, len(NAMES))
    assert np.isnan(take.weights[5]).all()  # the lost frame is left empty
    ok = np.arange(12) != 5
    assert np.all((take.weights[ok] >= 0) & (take.weights[ok] <= 1))
    assert np.abs(take.weights[ok] - W[ok]).mean() < 0.05
    assert np.abs(take.head_ypr[ok, 0] - 0.1 * np.sin(np.arange(12)[ok] / 5)).max() < 0.02
    np.testing.assert_allclose(take.times - take.times[0], np.arange(12) / 30, atol=2e-3)


def test_solve_with_ridge_prior_and_guessed_camera(setup, capsys):
    d, W = setup
    argv = [a for a in solve_args(d, "--prior-method", "ridge", "--lambda", "5")]
    i = argv.index("--camera")
    del argv[i:i + 2]  # the CSV's '# width=640 height=480' line gives the size
    assert main(argv) == 0
    assert "camera guessed: f=768 px for 640x480" in capsys.readouterr().out
    take = read_livelink_csv(d / "w.csv")
    assert np.isfinite(take.weights[0]).all()


def test_prior_for_other_shape_names(setup, capsys):
    from solver.prior.kde import KDEPrior

    d, _ = setup
    rng = np.random.default_rng(1)
    other = ["a", "b", "c", "d", "e"]
    KDEPrior().fit(rng.uniform(0, 1, (200, 5)), other, ["lower"] * 5).save(d / "prior.npz")
    err = run_error(capsys, solve_args(d, "--prior", str(d / "prior.npz")))
    assert "other shape names" in err


def test_trained_prior_is_used(setup, capsys):
    from solver.prior.kde import KDEPrior

    d, W = setup
    KDEPrior().fit(np.clip(W + 0.05, 0, 1), NAMES).save(d / "prior.npz")
    assert main(solve_args(d, "--prior", str(d / "prior.npz"))) == 0
    assert np.isfinite(read_livelink_csv(d / "w.csv").weights[0]).all()


@pytest.mark.parametrize("case, match", [
    ("missing rig", "rig not found"),
    ("missing landmarks", "landmark file not found"),
    ("missing camera", "camera file not found"),
    ("missing prior", "prior file not found"),
    ("lmv not 68", "expected 68 indices"),
    ("lmv out of range", "out of range"),
    ("wrong columns", "wrong columns"),
    ("nan time", "no valid time"),
    ("partial nan", "coordinates empty"),
    ("method without prior", "no effect with --no-prior"),
    ("lambda without prior", "no effect with --no-prior"),
    ("nan camera", "positive"),
    ("no size", "image size is unknown"),
])
def test_bad_input_is_one_line_error(setup, capsys, case, match):
    d, _ = setup
    extra = ["--no-prior"]
    argv = None
    if case == "missing rig":
        (d / "rig.npz").unlink()
    elif case == "missing landmarks":
        (d / "lm.csv").unlink()
    elif case == "missing camera":
        (d / "cam.json").unlink()
    elif case == "missing prior":
        extra = ["--prior", str(d / "nope.npz")]
    elif case == "lmv not 68":
        (d / "lmv.json").write_text(json.dumps(list(range(67))))
    elif case == "lmv out of range":
        (d / "lmv.json").write_text(json.dumps(list(range(67)) + [100]))
    elif case == "wrong columns":
        text = (d / "lm.csv").read_text().replace("x67,y67", "x67,z67")
        (d / "lm.csv").write_text(text)
    elif case == "nan time":
        lines = (d / "lm.csv").read_text().splitlines()
        cells = lines[3].split(",")
        cells[1] = "nan"
        lines[3] = ",".join(cells)
        (d / "lm.csv").write_text("\n".join(lines) + "\n")
    elif case == "partial nan":
        lines = (d / "lm.csv").read_text().splitlines()
        cells = lines[3].split(",")
        cells[7] = ""
        lines[3] = ",".join(cells)
        (d / "lm.csv").write_text("\n".join(lines) + "\n")
    elif case == "method without prior":
        extra = ["--no-prior", "--prior-method", "paper"]
    elif case == "lambda without prior":
        extra = ["--no-prior", "--lambda", "3"]
    elif case == "nan camera":
        (d / "cam.json").write_text('{"fx": NaN, "fy": 800, "cx": 1, "cy": 1, "width": 640, "height": 480}')
    elif case == "no size":
        text = "\n".join(line for line in (d / "lm.csv").read_text().splitlines() if not line.startswith("#"))
        (d / "lm.csv").write_text(text + "\n")
        argv = solve_args(d, *extra)
        i = argv.index("--camera")
        del argv[i:i + 2]
    err = run_error(capsys, argv or solve_args(d, *extra))
    assert match in err, err
    assert not (d / "w.csv").exists()


def test_rig_vertex_count_mismatch(tmp_path, capsys):
    rig = tmp_path / "rig"
    (rig / "expressions").mkdir(parents=True)
    (rig / "neutral.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (rig / "expressions" / "jawOpen.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\n")
    (tmp_path / "lm.csv").write_text("frame,time," + ",".join(f"x{i},y{i}" for i in range(68)) + "\n")
    err = run_error(capsys, ["solve", "--rig", str(rig), "--landmarks", str(tmp_path / "lm.csv"),
                             "--no-prior", "--out", str(tmp_path / "w.csv")])
    assert "identical topology" in err


def test_calibrate_command(tmp_path, capsys):
    from tests.solver.geometry.test_camera import board_views  # tests/ is on sys.path under pytest

    for k, img in enumerate(board_views(6, seed=5)):
        cv2.imwrite(str(tmp_path / f"b{k}.png"), img)
    assert main(["calibrate", "--images", str(tmp_path), "--pattern", "9x6", "--square", "2.5",
                 "--out", str(tmp_path / "cam.json")]) == 0
    out = capsys.readouterr().out
    assert "RMS reprojection error" in out
    cam = json.loads((tmp_path / "cam.json").read_text())
    assert abs(cam["fx"] - 700) < 7
    err = run_error(capsys, ["calibrate", "--images", str(tmp_path / "none"), "--out", str(tmp_path / "c.json")])
    assert "not found" in err


@pytest.mark.slow
def test_solve_video_with_dlib(tmp_path, capsys):
    from tests.conftest import shared_path

    video = shared_path("videos", "single_face.mp4")
    rig = shared_path("rigs", "ict_facekit")
    assert main(["solve", "--rig", str(rig), "--landmark-vertices", str(rig / "vertex_indices.json"),
                 "--video", str(video), "--detector", "dlib", "--prior-method", "ridge",
                 "--out", str(tmp_path / "w.csv")]) == 0    # dlib: named (it was the default when written)
    take = read_livelink_csv(tmp_path / "w.csv")
    assert take.weights.shape[0] == 72 and np.isfinite(take.weights).all()
    jaw = take.names.index("jawOpen")
    assert take.weights[:, jaw].max() > 0.05  # the man talks


@pytest.mark.slow
def test_the_papers_prior_solves_a_real_clip(tmp_path, capsys):
    """``--prior-method paper`` with the bundled prior on a new performer: the smile and the blink
    of single_face.mp4 (benchmarks/labels/single_face.json), the resting face near 0. Unwidened
    (PAPER_TAU), λ/P was flat at the neutral face and every weight stayed 0."""
    from tests.conftest import shared_path

    video = shared_path("videos", "single_face.mp4")
    rig = shared_path("rigs", "ict_facekit")
    assert main(["solve", "--rig", str(rig), "--landmark-vertices", str(rig / "vertex_indices.json"),
                 "--video", str(video), "--prior-method", "paper", "--no-quality",
                 "--out", str(tmp_path / "w.csv")]) == 0
    take = read_livelink_csv(tmp_path / "w.csv")
    both = lambda base: take.weights[:, [take.names.index(f"{base}_{s}") for s in "LR"]].mean(1)  # noqa: E731
    assert both("mouthSmile")[24:67].mean() >= 0.4            # the big smile
    assert both("eyeBlink")[26:29].max() >= 0.6               # the blink inside it
    assert take.weights[:16].mean() <= 0.1                     # rest is rest


def test_solve_writes_a_true_live_link_face_csv(setup):
    """--format llf: the app's 63 columns in its order; the rig's shapes mapped to ARKit names,
    lost frames holding the last solved values (the app never writes an empty cell)."""
    from solver.retarget.livelink import LIVELINK_COLUMNS

    d, W = setup
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed", "--format", "llf", "--quiet",
                           out="llf.csv")) == 0
    header = (d / "llf.csv").read_text().splitlines()[0].split(",")
    assert header == list(LIVELINK_COLUMNS)
    rows = read_livelink_csv(d / "llf.csv")
    assert rows.n_frames == 24 and rows.fps == 60                 # 12 frames at 30 fps: 24 rows at the app's 60/s
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed", "--format", "llf", "--quiet",
                           "--llf-fps", "source", out="llf.csv")) == 0
    take = read_livelink_csv(d / "llf.csv")
    assert take.n_frames == 12 and take.fps == 30
    # every other row is a video frame (to the landmark file's times, written to 1 µs)
    np.testing.assert_allclose(rows.weights[::2], take.weights, atol=1e-4)
    rig_take_ok = np.arange(12) != 5
    assert np.isfinite(take.weights).all()
    jaw = take.weights[:, take.names.index("JawOpen")]
    assert np.abs(jaw[rig_take_ok] - W[rig_take_ok, 0]).mean() < 0.05
    assert jaw[5] == jaw[4]                                    # the lost frame holds
    brow = take.weights[:, take.names.index("BrowInnerUp")]    # the rig's only side, browInnerUp_L
    assert np.abs(brow[rig_take_ok] - W[rig_take_ok, 3]).mean() < 0.05
    assert (take.weights[:, take.names.index("TongueOut")] == 0).all()   # no rig shape: 0


def test_solve_writes_the_quality_report_beside_the_weights(setup, capsys):
    """Issue 8: every solve writes OUT.quality.csv (one row per frame) and OUT.quality.png."""
    import csv

    import cv2 as _cv2

    d, _W = setup
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed")) == 0
    rows = list(csv.DictReader((d / "w.quality.csv").open()))
    assert len(rows) == 12 and rows[5]["lost"] == "1" and rows[4]["lost"] == "0"
    assert rows[5]["reprojection_mean_px"] == "" and float(rows[4]["reprojection_mean_px"]) < 1.0
    assert float(rows[4]["reprojection_max_px"]) >= float(rows[4]["reprojection_mean_px"])
    assert rows[0]["recovered"] == "1" and rows[6]["recovered"] == "0"    # first face; frame 6 keeps tracking
    img = _cv2.imread(str(d / "w.quality.png"))
    assert img is not None and img.std() > 10
    assert "w.quality.csv" in capsys.readouterr().out
    assert main(solve_args(d, "--no-prior", "--no-quality", out="v.csv")) == 0
    assert not (d / "v.quality.csv").exists()


def test_solve_without_prior_flag_uses_bundled_default_and_says_so(setup, capsys):
    d, W = setup
    assert main(solve_args(d, "--jaw-mode", "fixed")) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "prior: facecap default (Live Link Face ROM takes, MIT)"
    take = read_livelink_csv(d / "w.csv")
    ok = np.arange(12) != 5
    assert np.all((take.weights[ok] >= 0) & (take.weights[ok] <= 1))
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed", out="n.csv")) == 0
    assert "prior: none (--no-prior)" in capsys.readouterr().out


def test_solve_picks_up_the_landmark_file_in_an_obj_set_folder(setup, capsys, monkeypatch):
    """Issue 17: ``--rig DIR`` of an OBJ set holding ICT-FaceKit's ``vertex_indices.json`` needs no
    ``--landmark-vertices``; the solve says in one line which file it used."""
    from solver.rig import find_landmark_file, write_obj_set

    d, W = setup
    monkeypatch.setenv("FACECAP_CACHE", str(d / "cache"))
    rig = Rig.load(d / "rig.npz")
    rig.face_indices, rig.face_offsets = np.array([0, 1, 2], np.int32), np.array([0, 3], np.int32)
    folder = write_obj_set(rig, d / "objset")
    assert find_landmark_file(folder) is None
    argv = ["solve", "--rig", str(folder), "--landmarks", str(d / "lm.csv"), "--camera", str(d / "cam.json"),
            "--no-prior", "--out", str(d / "w.csv")]
    assert "landmark" in run_error(capsys, argv)                    # none given, none in the folder
    (folder / "vertex_indices.json").write_text(json.dumps({"idx_to_landmark_verts": rig.landmark_vertices.tolist(),
                                                            "idx_to_fitting_verts": list(range(100))}))
    assert find_landmark_file(folder) == folder / "vertex_indices.json"
    assert main(argv) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if "vertex_indices.json" in line]
    assert len(lines) == 1 and lines[0].startswith("landmark vertices: "), out
    assert "solved 12 frames" in out


def test_solve_takes_the_rest_from_a_rest_take_and_refuses_it_misused(setup, capsys):
    d, _ = setup
    rig = Rig.load(d / "rig.npz")
    rest = np.array([project(rig.neutral[rig.landmark_vertices], cv2.Rodrigues(FRONTAL)[0].ravel(),
                             np.array([0.5, 0, 55.0]), K) for _ in range(8)])
    write_landmarks_csv(d / "rest.csv", LandmarkTrack(np.arange(8), np.arange(8) / 30, rest, 640, 480))
    assert main(solve_args(d, "--rest-take", str(d / "rest.csv"), "--rest-frames", "0-5", "--no-quality")) == 0
    out = capsys.readouterr().out
    assert f"the performer's rest from the rest take {d / 'rest.csv'} (marked frames)" in out
    assert "--rest-frames to mark it" in out and (d / "w.csv").exists()
    for extra, match in [(["--rest-frames", "0-5"], "--rest-frames marks the rest take's frames"),
                         (["--rest-take", str(d / "rest.csv"), "--neutral-frames", "0"], "give one of them"),
                         (["--rest-take", str(d / "nope.csv")], "not found"),
                         (["--rest-take", str(d / "rest.csv"), "--neutral-calibration", "off"],
                          "neutral calibration is off"),
                         (["--rest-take", str(d / "rest.csv"), "--rest-frames", "100"],
                          "none of the frames marked neutral (100)")]:
        err = run_error(capsys, solve_args(d, *extra, out="x.csv"))
        assert match in err, err
        assert not (d / "x.csv").exists()
    # no output may replace the rest take
    err = run_error(capsys, solve_args(d, "--rest-take", str(d / "rest.csv"), out="rest.csv"))
    assert "rest.csv" in err
