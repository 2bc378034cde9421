"""Logs a user reads: no native MediaPipe/TFLite noise and no file:line warnings on stderr (issue 17)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from solver.errors import FacecapWarning, print_warnings_as_lines
from tests.conftest import shared_path

ROOT = Path(__file__).resolve().parents[3]
FILE_LINE = re.compile(r"\.py:\d+:")          # Python's default warning format: path.py:NN: Category: …


def _env(**extra):
    import os

    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    env.pop("FACECAP_NATIVE_LOGS", None)
    env.update(extra)
    return env


@pytest.mark.skipif(importlib.util.find_spec("mediapipe") is None, reason="mediapipe not installed")
def test_landmarks_command_prints_no_native_noise(tmp_path):
    video = shared_path("videos", "single_face.mp4")
    r = subprocess.run([sys.executable, "-m", "solver", "landmarks", "--video", str(video), "--max-frames", "3",
                        "--out", str(tmp_path / "lm.csv")], capture_output=True, text=True, cwd=ROOT,
                       env=_env(), timeout=600)
    assert r.returncode == 0, r.stderr
    assert "3 frames" in r.stdout and (tmp_path / "lm.csv").is_file()
    assert "W0000" not in r.stderr and "XNNPACK" not in r.stderr and "absl::InitializeLog" not in r.stderr
    assert not FILE_LINE.search(r.stderr), r.stderr


FILTER_SCRIPT = textwrap.dedent(r"""
    import os, sys
    from solver.landmarks import native_logs
    native_logs.quiet_native_logs()
    assert native_logs.hold_native_filter() == (os.environ.get("FACECAP_NATIVE_LOGS") is None)
    os.write(2, b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n")
    os.write(2, b"WARNING: All log messages before absl::InitializeLog() is called are written to STDERR\n")
    os.write(2, b"W0000 00:00:1797778879.178056   10177 inference_feedback_manager.cc:114] Feedback manager\n")
    os.write(2, b"E0000 00:00:1797778879.2   10177 graph.cc:1] a real error\n")
    print("python line", file=sys.stderr, flush=True)
    os.write(2, b"\r[###---] 1/2 frames")
    native_logs.release_native_filter()
    print("after", file=sys.stderr)
""")


def test_native_noise_is_dropped_and_everything_else_kept():
    r = subprocess.run([sys.executable, "-c", FILTER_SCRIPT], capture_output=True, cwd=ROOT, env=_env(),
                       timeout=120)   # bytes: a progress bar's "\r" kept as it is
    assert r.returncode == 0, r.stderr
    assert r.stderr == (b"E0000 00:00:1797778879.2   10177 graph.cc:1] a real error\npython line\n"
                        b"\r[###---] 1/2 frames" b"after\n")


def test_native_logs_can_be_kept_for_debugging():
    r = subprocess.run([sys.executable, "-c", FILTER_SCRIPT], capture_output=True, text=True, cwd=ROOT,
                       env=_env(FACECAP_NATIVE_LOGS="1"), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "XNNPACK" in r.stderr and "W0000" in r.stderr


def test_every_warning_is_one_plain_line(capsys):
    with print_warnings_as_lines():
        warnings.warn("few shapes matched", FacecapWarning)
        warnings.warn("Mean of empty slice", RuntimeWarning)
    err = capsys.readouterr().err
    assert err == "warning: few shapes matched\nwarning: Mean of empty slice (RuntimeWarning)\n"


def test_a_numpy_warning_from_the_cli_is_one_plain_line():
    script = ("import sys, numpy as np\nfrom solver.errors import print_warnings_as_lines\n"
              "with print_warnings_as_lines():\n    np.mean(np.array([]))\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, env=_env(),
                       timeout=120)
    assert r.returncode == 0 and r.stderr.startswith("warning: Mean of empty slice")
    assert not FILE_LINE.search(r.stderr) and len(r.stderr.strip().splitlines()) == 2   # two numpy warnings
