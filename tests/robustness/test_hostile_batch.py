"""Hostile inputs to the headless batch (the corpus of ``test_hostile_inputs.py``, batch side): the
batch CLI runs in a subprocess (bpy module); bad input is one ``facecap batch: error: …`` line,
exit 2, every file intact."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.robustness.hostile_helpers import NOT_UTF8, assert_untouched, snapshot, write_flat_video, write_track

ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- the batch (bpy)
@pytest.fixture(scope="module")
def batch_case(tmp_path_factory):
    pytest.importorskip("bpy")
    from tests.addon.test_addon_helpers import make_landmarks, make_rig, make_video

    d = tmp_path_factory.mktemp("hostile_batch")
    script = ("import sys, bpy\nsys.path.insert(0, sys.argv[1])\nfrom tests.addon.test_addon_helpers import make_rig\n"
              "from facecap_addon import rig_io\nbpy.ops.wm.read_factory_settings(use_empty=True)\n"
              "rig_io.object_from_rig(make_rig(seed=0), 'Face')\nbpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", script, str(ROOT), str(d / "rigs.blend")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    _w, pts, _cam = make_landmarks(make_rig(seed=0), 8, seed=1)
    make_video(d / "a.mp4", 8)
    write_track(d / "a.csv", pts, size=(160, 120))
    return d


def _batch(d, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "facecap_addon.batch", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)


def _batch_error(r, *fragments):
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.startswith("facecap batch: error: ")]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.mark.blender
def test_batch_hostile_inputs(batch_case, tmp_path):
    d = batch_case
    base = ["--blend", d / "rigs.blend", "--video", d / "a.mp4", "--rig-object", "Face"]
    before = snapshot(d)
    (tmp_path / "cam.json").write_bytes(NOT_UTF8)
    _batch_error(_batch(d, *base, "--landmarks", d / "a.csv", "--camera", tmp_path / "cam.json",
                        "--out", tmp_path / "o.blend"), "not a text file (not UTF-8)")
    (tmp_path / "notblend.blend").write_text("hello\n")
    _batch_error(_batch(d, "--blend", tmp_path / "notblend.blend", "--video", d / "a.mp4", "--rig-object", "Face",
                        "--out", tmp_path / "o.blend"), "not a .blend file")
    _batch_error(_batch(d, *base, "--landmarks", d / "a.csv", "--out", d / "rigs.blend"), "is also an input")
    other = np.full((169, 68, 2), 50.0)
    write_track(tmp_path / "other.csv", other, size=(960, 540))
    _batch_error(_batch(d, *base, "--landmarks", tmp_path / "other.csv", "--out", tmp_path / "o.blend"),
                 "960x540 images but", "do not match")
    write_track(tmp_path / "long.csv", other, size=None)
    _batch_error(_batch(d, *base, "--landmarks", tmp_path / "long.csv", "--out", tmp_path / "o.blend"),
                 "frames up to 168")
    assert_untouched(d, before)
    assert not (tmp_path / "o.blend").exists()


@pytest.mark.blender
def test_batch_take_without_a_face_warns_and_bakes_nothing(batch_case, tmp_path):
    d = batch_case
    write_track(tmp_path / "none.csv", np.full((8, 68, 2), np.nan), size=(160, 120))
    r = _batch(d, "--blend", d / "rigs.blend", "--video", d / "a.mp4", "--rig-object", "Face",
               "--landmarks", tmp_path / "none.csv", "--out", tmp_path / "o.blend")
    assert r.returncode == 0, r.stderr
    assert "facecap batch: warning: a → Face: nothing baked (no frame solved)" in r.stderr
    assert "no frame was solved" in r.stderr and "baked" not in r.stdout


@pytest.mark.blender
def test_batch_sigterm_exits_143_and_writes_nothing(batch_case, tmp_path):
    """SIGTERM while the batch detects landmarks: exit 143, one line, no .blend, no temporary file."""
    pytest.importorskip("dlib")
    video = write_flat_video(tmp_path / "long.mp4", 3000)   # faceless frames go fast: long enough to be signalled
    out = tmp_path / "o.blend"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "facecap_addon.batch", "--blend", str(batch_case / "rigs.blend"),
                             "--video", str(video), "--rig-object", "Face", "--no-clips", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    for line in proc.stdout:  # wait until the take has started
        if "take 1/1" in line:
            break
    time.sleep(0.5)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    _rest, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 143, stderr
    assert "facecap batch: terminated; nothing written" in stderr and "Traceback" not in stderr
    assert not out.exists() and not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


# ----------------------------------------------------------------------------- the output plan (issue 18)
def _new_files(folder: Path, before: set) -> set:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} - before


@pytest.mark.blender
def test_batch_checks_every_take_and_every_output_before_the_first_take(batch_case, tmp_path):
    """A later take's bad landmarks, a take name leaving the output folder, a report or export
    over an input, a bad number: refused before the first take is solved, nothing new written."""
    d = batch_case
    import shutil

    shutil.copy(d / "a.mp4", tmp_path / "b.mp4")
    write_track(tmp_path / "b.csv", np.full((8, 68, 2), 50.0), size=(960, 540))     # wrong size: take 2
    base = ["--blend", d / "rigs.blend", "--rig-object", "Face"]
    out = tmp_path / "out" / "o.blend"
    before = snapshot(d)
    listed = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")}
    r = _batch(d, *base, "--video", d / "a.mp4", tmp_path / "b.mp4", "--landmarks", d / "a.csv", tmp_path / "b.csv",
               "--out", out)
    _batch_error(r, "960x540 images but")
    assert "take 1/2" not in r.stdout                  # refused before the first take ran
    write_track(tmp_path / "x.csv", np.full((8, 68, 2), 50.0), size=(160, 120))
    write_track(tmp_path / "x.quality.csv", np.full((8, 68, 2), 50.0), size=(160, 120))
    kept = (tmp_path / "x.quality.csv").read_bytes()
    listed = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")}
    cases = [
        (["--video", d / "a.mp4", "--landmarks", d / "a.csv", "--take-name", "../../evil", "--out", out],
         "outside the output folder"),
        (["--video", d / "a.mp4", "--landmarks", tmp_path / "x.quality.csv", "--take-name", "x",
          "--out", tmp_path / "o.blend"], "is also an input"),                          # report over an input
        (["--video", d / "a.mp4", "--landmarks", tmp_path / "x.csv", "--take-name", "x", "--no-quality",
          "--export-llf", tmp_path, "--out", tmp_path / "o.blend"], "is also an input"),  # x_Face.csv
        (["--video", d / "a.mp4", "--landmarks", d / "a.csv", "--rig-scale", "0", "--import-rig", d,
          "--out", out], "--rig-scale must be a number > 0"),
        (["--video", d / "a.mp4", d / "a.mp4", "--landmarks", d / "a.csv", d / "a.csv", "--out", out],
         "two takes are named 'a'"),
        (["--video", d / "a.mp4", "--landmarks", d / "a.csv", "--out", str(tmp_path / "newdir") + "/"],
         "names a folder"),
    ]
    (tmp_path / "x_Face.csv").write_bytes((tmp_path / "x.csv").read_bytes())
    cases[2][0][3] = tmp_path / "x_Face.csv"                    # the export would replace this input
    listed = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")}
    for argv, fragment in cases:
        r = _batch(d, *base, *argv)
        _batch_error(r, fragment)
        assert "take 1/" not in r.stdout, argv
        assert not _new_files(tmp_path, listed), (argv, _new_files(tmp_path, listed))
    assert (tmp_path / "x.quality.csv").read_bytes() == kept
    assert not (tmp_path.parent / "evil.quality.csv").exists()
    assert_untouched(d, before)


@pytest.mark.blender
def test_batch_writes_its_reports_and_exports_together(batch_case, tmp_path):
    d = batch_case
    out = tmp_path / "out" / "o.blend"
    r = _batch(d, "--blend", d / "rigs.blend", "--rig-object", "Face", "--video", d / "a.mp4",
               "--landmarks", d / "a.csv", "--export-llf", tmp_path / "llf", "--out", out)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.parent.iterdir())
    assert names == ["a.quality.csv", "a.quality.png", "o.blend"], names
    assert sorted(p.name for p in (tmp_path / "llf").iterdir()) == ["a_Face.csv"]
    assert not [p for p in tmp_path.rglob(".facecap-stage*")]
