"""Behaviour pinned exactly: small solves through every entry point, compared with values recorded
before the capture-session restructure (issue 12) in ``tests/data/pinned.json``.

The cases go through the stable interfaces (``python -m solver solve``, ``train-prior``, the batch
CLI, the closed-loop bench), so any change of the numbers a user gets shows up here. To re-record
after a deliberate change of behaviour: ``FACECAP_RECORD_PINNED=1 .venv/bin/python -m pytest
tests/solver/test_behaviour_pinned.py`` — and say why in the commit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from solver.cli import main
from solver.landmarks.io import LandmarkTrack, write_landmarks_csv
from solver.retarget.livelink import read_livelink_csv, write_weights_csv
from solver.tracking.pose import project
from solver.rig import Rig

from tests.pinned_values import check_pinned

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["jawOpen", "mouthSmileLeft", "mouthSmileRight", "browInnerUp", "eyeBlinkLeft", "mouthClose"]
K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
FRONTAL = np.diag([1.0, -1.0, -1.0])
T = 40
FPS = 30.0


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A 200-vertex rig (.npz + landmark JSON), a camera, a noisy 40-frame landmark CSV with one lost
    frame and one outlier frame, and a training take for the prior."""
    d = tmp_path_factory.mktemp("pinned")
    rng = np.random.default_rng(7)
    u = rng.uniform(-1, 1, size=(200, 2))
    neutral = np.c_[7 * u[:, 0], 9 * u[:, 1], 3 * np.cos(1.5 * u[:, 0]) * np.cos(u[:, 1])]
    deltas = rng.normal(0, 0.5, (len(NAMES), 200, 3))
    lmv = np.arange(68) * 2 + 10
    rig = Rig(neutral, deltas, NAMES, lmv)
    rig.save(d / "rig.npz")
    (d / "lmv.json").write_text(json.dumps(lmv.tolist()))
    (d / "cam.json").write_text(json.dumps(dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)))
    t = np.arange(T) / FPS
    W = np.clip(0.4 + 0.35 * np.sin(t[:, None] * 4 + np.arange(len(NAMES))), 0, 1)
    pts = np.empty((T, 68, 2))
    for k in range(T):
        rvec = cv2.Rodrigues(FRONTAL @ cv2.Rodrigues(np.array([0.05 * np.cos(k / 7), 0.15 * np.sin(k / 6), 0.02]))[0])[0]
        pts[k] = project(rig.shape(W[k])[lmv], rvec.ravel(), np.array([0.5, -0.3, 55.0]), K)
    pts += rng.normal(0, 1.0, pts.shape)
    pts[17] = np.nan
    pts[25, 30] += 12.0
    write_landmarks_csv(d / "lm.csv", LandmarkTrack(np.arange(T), t, pts, 640, 480))
    train = np.clip(rng.beta(0.6, 2.0, (600, len(NAMES))), 0, 1)
    write_weights_csv(d / "train.csv", NAMES, train, np.arange(600) / FPS)
    assert main(["train-prior", "--rig", str(d / "rig.npz"), "--captures", str(d / "train.csv"),
                 "--out", str(d / "prior.npz")]) == 0
    return d


def _solve(d: Path, out: str, *extra) -> np.ndarray:
    argv = ["solve", "--rig", str(d / "rig.npz"), "--landmark-vertices", str(d / "lmv.json"),
            "--landmarks", str(d / "lm.csv"), "--camera", str(d / "cam.json"), "--out", str(d / out),
            "--quiet", *extra]
    assert main(argv) == 0
    take = read_livelink_csv(d / out)
    return np.column_stack([take.weights, take.head_ypr])


#: The pinned solves mark their rest: a rest *found* by neutral calibration is a choice among
#: candidates (solver.fitting.neutral), and a near-tie can go the other way with another numpy or
#: scipy release (weights then differ by ~0.05 instead of 1e-7); marked frames keep every number a
#: continuous function of the inputs. The found rest is tested in tests/solver/fitting/test_neutral.py.
REST = ["--neutral-frames", "0-4"]


@pytest.mark.parametrize("label, extra", [
    ("solve_default_prior", ["--prior", "prior.npz", *REST]),
    ("solve_ridge_fixed_jaw", ["--prior-method", "ridge", "--lambda", "5", "--jaw-mode", "fixed"]),
    ("solve_no_prior_downweight", ["--no-prior", "--jaw-mode", "downweight"]),
    ("solve_paper_prior", ["--prior", "prior.npz", "--prior-method", "paper", *REST]),
])
def test_solve_cli_pinned(case, label, extra):
    extra = [str(case / e) if e.endswith(".npz") else e for e in extra]
    check_pinned(label, _solve(case, f"{label}.csv", *extra))



@pytest.mark.blender
def test_batch_keys_pinned(case):
    pytest.importorskip("bpy")
    blend_script = (
        "import sys, numpy as np, bpy\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "from solver.rig import Rig\n"
        "import facecap_addon\n"
        "from facecap_addon import rig_io\n"
        "bpy.ops.wm.read_factory_settings(use_empty=True)\n"
        "rig_io.object_from_rig(Rig.load(sys.argv[2]), 'Face')\n"
        "bpy.context.scene.render.fps = 24\n"
        "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[3])\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    blend = case / "rig.blend"
    r = subprocess.run([sys.executable, "-c", blend_script, str(ROOT), str(case / "rig.npz"), str(blend)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    video = case / "take.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (640, 480))
    for _ in range(T):
        writer.write(np.full((480, 640, 3), 90, np.uint8))
    writer.release()
    out = case / "batch.blend"
    r = subprocess.run([sys.executable, "-m", "facecap_addon.batch", "--blend", str(blend), "--video", str(video),
                        "--landmarks", str(case / "lm.csv"), "--rig-object", "Face",
                        "--landmark-vertices", str(case / "lmv.json"), "--camera", str(case / "cam.json"),
                        "--prior", str(case / "prior.npz"), "--head-pose", "object", *REST, "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    dump = (
        "import sys, json, numpy as np, bpy\n"
        "bpy.ops.wm.open_mainfile(filepath=sys.argv[1])\n"
        "from facecap_addon import keyframes\n"
        "out = {}\n"
        "for act in sorted(bpy.data.actions, key=lambda a: a.name):\n"
        "    for fc in keyframes.iter_fcurves(act):\n"
        "        co = np.empty(2 * len(fc.keyframe_points), np.float32)\n"
        "        fc.keyframe_points.foreach_get('co', co)\n"
        "        out[f'{act.name}|{fc.data_path}|{fc.array_index}'] = co.tolist()\n"
        "print('JSON' + json.dumps(out))\n")
    r = subprocess.run([sys.executable, "-c", dump, str(out)], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    curves = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("JSON"))[4:])
    channels = {k for k in curves if k.split("|")[1].startswith('["')}
    assert sorted(k.split("|")[1] for k in channels) == ['["HeadPitch"]', '["HeadRoll"]', '["HeadYaw"]']
    curves = {k: v for k, v in curves.items() if k not in channels}   # (the head pose as Live Link channels)
    assert len(curves) == len(NAMES) + 7               # shape keys + location (3) + quaternion (4)
    check_pinned("batch_keys", np.concatenate([np.asarray(curves[k]) for k in sorted(curves)]))


@pytest.mark.slow
@pytest.mark.shared_data
def test_bench_figures_pinned(capsys):
    from tests.conftest import shared_path

    from solver.commands import bench_cmd as bench

    data = shared_path("captures", "livelinkface").parent.parent
    args = argparse.Namespace(data=str(data), frames=150, stride=1, tune_every=650, sigmas=["2"],
                              ridge_lambda=30.0, paper_lambda=1e-9, extra=[],
                              skip_timing=True, verbose=False)
    assert bench.run(args) == 0
    out = capsys.readouterr().out
    rows = []
    for label in ("(a) no prior", "(b) ridge", "(c) paper KDE", "(d) facecap default"):
        line = next(ln for ln in out.splitlines() if ln.startswith(label))
        nums = line[28:].split()
        rows.append([float(x) for x in nums[:5]])       # face, depth, mouth, w-RMSE, reproj (not fps)
    check_pinned("bench_150_sigma2", rows)
