"""The hostile corpus as a user meets it (issue 18): the real ``python -m solver`` commands in a
subprocess, so what the in-process tests cannot see is checked too — the exit code, that stderr
holds exactly one ``error:`` line and nothing else (no traceback, no native-library noise), and
that every input is byte-identical afterwards with no new file (no sidecar, no staging folder).

Each case is one wrong thing a user does: an output (main file or sidecar) over an input or over
another output, a folder name as ``--out``, a number out of its range, a file a reader must refuse
(OBJ ``inf``, an OpenFace row without a timestamp, a Live Link column twice, a rig without shapes
or faces)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.rig import Rig
from tests.robustness.hostile_helpers import make_case, snapshot, solve_argv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = make_case(tmp_path_factory.mktemp("hostile_subprocess"))
    lm = (d / "lm.csv").read_bytes()
    (d / "w.quality.csv").write_bytes(lm)                   # a landmark file named like a sidecar
    rig = Rig.load(d / "rig.npz")
    Rig(rig.neutral, np.zeros((0,) + rig.neutral.shape), [], rig.landmark_vertices).save(d / "noshapes.npz")
    obj = d / "objrig"
    (obj / "expressions").mkdir(parents=True)
    square = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"
    (obj / "neutral.obj").write_text(square)
    (obj / "expressions" / "jawOpen.obj").write_text(square.replace("v 1 1 0", "v 1 inf 0"))
    (d / "scan.obj").write_text(square)
    (d / "scan.ljson").write_text(json.dumps([[0.0, 0.0, 0.0]] * 68))
    header = "frame,face_id,timestamp,confidence,success," + ",".join(
        [f"x_{i}" for i in range(68)] + [f"y_{i}" for i in range(68)])
    stamps = [f"{k / 30:.4f}" for k in range(5)]
    stamps[2] = ""                                          # row 3 (line 4) has no timestamp
    rows = [f"{k + 1},0,{stamps[k]},0.9,1," + ",".join(["100"] * 136) for k in range(5)]
    (d / "openface.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    (d / "dup.csv").write_text("Timecode,BlendShapeCount,jawOpen,mouthClose,JAWOPEN\n"
                               "00:00:00:00.000,3,0.1,0.2,0.3\n")
    take = {"name": "t", "landmarks": "lm.csv", "rigs": ["rig.npz"]}
    (d / "man_options.json").write_text(json.dumps({"takes": [{**take, "options": "x"}]}))
    (d / "man_outdir.json").write_text(json.dumps({"takes": [take], "output_dir": "lm.csv"}))
    return d


def _solver(*argv, cwd=None, memory_bytes=None):
    from solver.landmarks.native_logs import LEVELS as QUIET_NATIVE_ENV

    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    for key in QUIET_NATIVE_ENV:       # as a user's shell: the command must quiet the libraries itself
        env.pop(key, None)
    def limit():                       # a regression must fail the test, not take the machine's memory
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    return subprocess.run([sys.executable, "-m", "solver", *map(str, argv)], capture_output=True, text=True,
                          env=env, cwd=cwd or ROOT, timeout=300, preexec_fn=limit if memory_bytes else None)


def _evaluate(d, *extra):
    return ["evaluate", "--rig", d / "rig.npz", "--weights", d / "train.csv", "--gt-weights", d / "train.csv",
            *extra]


def _cases(d):
    def solve(out=None, **kw):
        argv = solve_argv(d, **kw)
        argv.remove("--no-quality")          # the quality sidecars are part of the plan under test
        if out is not None:                  # as typed (a Path would drop a trailing slash)
            argv[argv.index("--out") + 1] = str(out)
        return argv

    return {
        "quality report over an input": (solve(landmarks=d / "w.quality.csv", out=d / "w.csv"), "is also an input"),
        "--out names a folder": (solve(out=str(d / "newdir") + "/"), "names a folder"),
        "--out is the rig": (solve(out=d / "rig.npz"), "is also an input"),
        "--actor-out is --out": (solve(out=d / "w.csv", actor_out=d / "w.csv") + ["--actor-calibration", "take"],
                                 "--actor-out"),
        "rig without shapes": (solve(rig=d / "noshapes.npz"), "no shapes"),
        "OBJ with inf": (solve(rig=d / "objrig", landmark_vertices=None), "line 3: a vertex coordinate is not finite"),
        "OpenFace row without timestamp": (solve(landmarks=d / "openface.csv"), "line 4"),
        "--prior-scale nan": (solve() + ["--prior-scale", "nan"], "--prior-scale must be"),
        "--fit-iterations 0": (solve() + ["--fit-iterations", "0"], "--fit-iterations must be"),
        "evaluate --vmax 0": (_evaluate(d, "--heatmap", d / "h.png", "--vmax", "0"), "--vmax must be a number > 0"),
        "evaluate --vmax nan": (_evaluate(d, "--heatmap", d / "h.png", "--vmax", "nan"), "--vmax must be"),
        "evaluate --supersample 0": (_evaluate(d, "--heatmap", d / "h.png", "--supersample", "0"),
                                     "--supersample must be a whole number from 1 to 8"),
        "evaluate --supersample 1000": (_evaluate(d, "--heatmap", d / "h.png", "--supersample", "1000"),
                                        "--supersample must be"),
        "evaluate --report over a --weights file": (_evaluate(d, "--report", d / "train.csv"), "is also an input"),
        "evaluate --report = --heatmap": (_evaluate(d, "--report", d / "r.csv", "--heatmap", d / "r.csv"),
                                          "--heatmap"),
        "calibrate --pattern 100000x100000": (["calibrate", "--images", d, "--pattern", "100000x100000",
                                               "--out", d / "cam2.json"], "--pattern: each side"),
        "fit-actor --scan, template without faces": (
            ["fit-actor", "--rig", d / "rig.npz", "--landmark-vertices", d / "lmv.json", "--scan", d / "scan.obj",
             "--scan-landmarks", d / "scan.ljson", "--out", d / "actor.npz"], "has no faces"),
        "Live Link column twice": (["train-prior", "--rig", d / "rig.npz", "--captures", d / "dup.csv",
                                    "--out", d / "p2.npz"], "appears 2 times"),
        # a hostile-input sweep (stop 22): each of these was a traceback, a crash or a machine out of memory
        "--out name too long": (solve(out=d / ("x" * 300 + ".csv")), "File name too long"),
        "calibrate --pattern 2x2": (["calibrate", "--images", d, "--pattern", "2x2", "--out", d / "cam3.json"],
                                    "--pattern: each side"),
        "train-prior --bandwidth-scale 1e-160": (["train-prior", "--rig", d / "rig.npz", "--captures",
                                                  d / "train.csv", "--bandwidth-scale", "1e-160",
                                                  "--out", d / "p3.npz"], "--bandwidth-scale must be"),
        "bench --sigmas -1": (["bench", "--sigmas", "-1"], "--sigmas must be"),
        "landmarks --fps 1e-300": (["landmarks", "--video", d, "--fps", "1e-300", "--out", d / "l2.csv"],
                                   "--fps must be"),
        "bench --extra gaussian=abc": (["bench", "--extra", "gaussian=abc"], "λ must be a number > 0"),
        "run-manifest options not an object": (["run-manifest", d / "man_options.json"],
                                               "'options' must be an object"),
        "run-manifest output_dir a file": (["run-manifest", d / "man_outdir.json"], "is a file, not a folder"),
    }


CASE_NAMES = list(_cases(Path(".")))


@pytest.mark.parametrize("name", CASE_NAMES)
def test_hostile_command_is_one_error_line_and_changes_nothing(case, name):
    argv, fragment = _cases(case)[name]
    before = snapshot(case)
    r = _solver(*argv)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (name, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), (name, r.stderr)   # and no other noise
    assert fragment in lines[0], (name, lines[0])
    assert snapshot(case) == before, f"{name}: an input changed or a file appeared"
    assert not list(case.rglob(".facecap-stage.*")) and not (case / "newdir").exists()


# ------------------------------------------------------------------ native noise
NATIVE_NOISE = ("moov atom", "[mov,mp4", "XNNPACK", "absl::InitializeLog", "W0000", "I0000", "Feedback manager",
                "[ WARN:", "OpenCV(")


def test_damaged_video_is_one_line_without_ffmpeg_noise(tmp_path):
    """FFmpeg's own 'moov atom not found' line (written by the library, not Python) is silenced:
    the user sees facecap's one error line only."""
    video = tmp_path / "cut.mp4"
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(4000))     # an MP4 header, no moov atom
    r = _solver("landmarks", "--video", video, "--out", tmp_path / "l.csv")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert not any(n in r.stderr for n in NATIVE_NOISE), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mp4"]


@pytest.mark.slow
def test_mediapipe_start_up_lines_are_silenced(tmp_path):
    """MediaPipe's C++ start-up lines of its first inferences (absl's warnings) do not reach a
    command's stderr. (TFLite's one "Created … XNNPACK delegate" line comes from a graph thread
    just after the landmarker is made and can still slip through: not asserted.)"""
    pytest.importorskip("mediapipe")
    from tests.conftest import shared_path

    video = shared_path("videos", "single_face.mp4")
    r = _solver("landmarks", "--video", video, "--max-frames", "4", "--out", tmp_path / "l.csv")
    assert r.returncode == 0, r.stderr
    assert not any(n in r.stderr for n in NATIVE_NOISE if n != "XNNPACK"), r.stderr


# ------------------------------------------------------------------ a hostile-input sweep (stop 22)
def test_a_frame_range_longer_than_any_take_is_one_error_not_all_the_memory(case):
    """``--neutral-frames 0-99999999999999`` was expanded into a list: 24 GB, then the kernel ended
    the process. Run under a 3 GB address-space limit, so that a regression fails here."""
    from tests.robustness.hostile_helpers import solve_argv

    r = _solver(*solve_argv(case), "--neutral-frames", "0-99999999999999", memory_bytes=3 * 2 ** 30)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "spans" in r.stderr


def test_a_take_of_no_faces_teaches_no_actor_and_no_aam(tmp_path):
    """``fit-actor`` and ``train-aam`` read a landmark file without solving it frame by frame; they
    screen it as ``solve`` does, so points that are no face (all 0 here) are left out with a
    warning instead of fitting a rig to them (exit 0) or failing in the triangulation (a traceback)."""
    from tests.robustness.hostile_helpers import make_rig, write_flat_video, write_track

    rig = make_rig()
    rig.save(tmp_path / "rig.npz")
    write_track(tmp_path / "zeros.csv", np.zeros((40, 68, 2)), size=(160, 120))
    write_flat_video(tmp_path / "flat.mp4", 40)
    runs = [_solver("fit-actor", "--rig", tmp_path / "rig.npz", "--landmarks", tmp_path / "zeros.csv",
                    "--no-prior", "--out", tmp_path / "actor.npz"),
            _solver("train-aam", "--video", tmp_path / "flat.mp4", "--landmarks", tmp_path / "zeros.csv",
                    "--out", tmp_path / "aam.npz")]
    for r in runs:
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "40 frames are no face" in r.stderr and r.stderr.strip().splitlines()[-1].startswith("error: ")
    assert not (tmp_path / "actor.npz").exists() and not (tmp_path / "aam.npz").exists()


def test_a_calibration_image_too_small_for_a_board_is_one_error(tmp_path):
    import cv2

    for k in range(3):
        cv2.imwrite(str(tmp_path / f"tiny{k}.png"), np.full((2, 2), 128, np.uint8))
    r = _solver("calibrate", "--images", tmp_path, "--out", tmp_path / "cam.json")
    assert r.returncode == 2 and "too small to show a checkerboard" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("size", [(16, 2000), (2, 2)])
def test_frames_too_small_for_a_face_find_none_and_do_not_crash(tmp_path, size):
    """A 16×2000 video ended the process with a native heap corruption in dlib's CNN (the default
    detector's fallback), a 2×2 one with a traceback; they now find no face."""
    from tests.robustness.hostile_helpers import write_flat_video

    write_flat_video(tmp_path / "v.mp4", 5, size)
    for detector in ("mediapipe", "dlib"):
        r = _solver("landmarks", "--video", tmp_path / "v.mp4", "--detector", detector, "--out", tmp_path / "l.csv")
        assert r.returncode in (0, 2) and "Traceback" not in r.stderr, (detector, r.returncode, r.stderr)
        assert "no face" in r.stderr
