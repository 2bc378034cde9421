"""``python -m facecap_addon.batch --manifest``: the Blender outputs of a job manifest, one fresh bpy
process per take (a corrupt take recorded, the others baked, a re-run skipping them)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import FPS, ROOT, make_landmarks, make_rig, make_video  # noqa: E402

T = 6


def _run(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "facecap_addon.batch", *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=600)


@pytest.fixture
def manifest(tmp_path):
    """Three takes (video + landmarks; the last one's landmarks corrupt) × the rigs FaceA, FaceB of a .blend."""
    from facecap_addon import rig_io
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = make_rig(seed=0)
    rig_io.object_from_rig(rig, "FaceA")
    rig_io.object_from_rig(make_rig(seed=5), "FaceB")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "rigs.blend"))
    takes = []
    for k, name in enumerate(["a", "b", "c"]):
        make_video(tmp_path / f"{name}.mp4", T)
        _w, pts, _cam = make_landmarks(rig, T, seed=k + 1)
        write_landmarks_csv(tmp_path / f"{name}.csv", LandmarkTrack(np.arange(T), np.arange(T) / FPS, pts, 160, 120))
        takes.append({"video": f"{name}.mp4", "landmarks": f"{name}.csv"})
    (tmp_path / "c.csv").write_text("not,a,landmark,file\n")
    path = tmp_path / "jobs.json"
    path.write_text(json.dumps({"defaults": {"blend": "rigs.blend", "prior": "ridge", "outputs": ["blend", "quality"],
                                             "rigs": [{"object": "FaceA"}, {"object": "FaceB"}]},
                                "takes": takes}))
    return path


@pytest.mark.slow
def test_manifest_bakes_each_take_in_its_own_blend(manifest):
    r = _run("--manifest", str(manifest), "--workers", "2")
    assert r.returncode == 1, r.stdout + r.stderr       # one take failed, recorded
    out = manifest.parent / "jobs_out"
    with open(out / "facecap-report.blender.csv", newline="") as fh:
        rows = {row["take"]: row for row in csv.DictReader(fh)}
    assert [rows[t]["status"] for t in "abc"] == ["done", "done", "failed"]
    assert "c.csv" in rows["c"]["error"] and rows["a"]["frames"] == str(T) and rows["a"]["lost_frames"] == "0"
    assert set(rows["a"]["rigs"].replace("=", ";").split(";")[::2]) == {"a_FaceA", "a_FaceB"}
    assert (out / "a" / "a_FaceA.quality.csv").is_file() and not list(out.rglob(".*"))
    stamp = json.loads((out / "b" / "facecap-job.blender.json").read_text())
    assert stamp["status"] == "done" and "b.blend" in stamp["record"]["outputs"]
    bpy.ops.wm.open_mainfile(filepath=str(out / "b" / "b.blend"))
    assert {"b_FaceA", "b_FaceB"} <= {a.name for a in bpy.data.actions}

    again = _run("--manifest", str(manifest), "--workers", "2")
    assert "2 of 3 takes are done already" in again.stdout, again.stdout + again.stderr


def test_emit_commands_and_bad_manifest(manifest, tmp_path):
    r = _run("--manifest", str(manifest), "--emit-commands")
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and len(lines) == 3
    assert lines[0].endswith(f"-m facecap_addon.batch --manifest {manifest} --job a")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"takes": [{"landmarks": "a.csv", "rigs": [{"object": "FaceA"}], "prior": "ridge",
                                          "blend": "rigs.blend", "outputs": ["blend"]}]}))
    r = _run("--manifest", str(bad))
    assert r.returncode == 2 and r.stderr.strip().startswith("facecap batch: error: ")
    assert "take 1 (a): field 'video'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_blender_flag_runs_each_job_as_blender_b_P(manifest, tmp_path):
    """``--blender PATH``: each job is ``PATH -b --factory-startup -P batch.py -- --manifest …`` (a
    stand-in for Blender runs that as this Python running the script, as Blender would)."""
    fake = tmp_path / "blender"
    fake.write_text(f"#!/bin/sh\n[ \"$1 $2 $3\" = \"-b --factory-startup -P\" ] || exit 9\nshift 3\n"
                    f"exec {sys.executable} \"$@\"\n")
    fake.chmod(0o755)
    r = _run("--manifest", str(manifest), "--blender", str(fake), "--emit-commands")
    lines = r.stdout.splitlines()
    assert lines[0].startswith(f"{fake} -b --factory-startup -P {ROOT / 'facecap_addon' / 'batch.py'} -- --manifest ")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    job = subprocess.run(lines[0].split(), capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert job.returncode == 0, job.stdout + job.stderr
    assert "a: done" in job.stdout and (manifest.parent / "jobs_out" / "a" / "a.blend").is_file()
