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
    return d


def _solver(*argv, cwd=None):
    from solver.landmarks.native_logs import LEVELS as QUIET_NATIVE_ENV

    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    for key in QUIET_NATIVE_ENV:       # as a user's shell: the command must quiet the libraries itself
        env.pop(key, None)
    return subprocess.run([sys.executable, "-m", "solver", *map(str, argv)], capture_output=True, text=True,
                          env=env, cwd=cwd or ROOT, timeout=300)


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
