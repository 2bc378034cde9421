"""The one-command demo end to end (bpy module, in subprocesses so the test session stays clean)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import has_task_model, shared_path
from tests.pinned_values import check_pinned

pytest.importorskip("bpy")
cv2 = pytest.importorskip("cv2")
pytest.importorskip("skimage")
pytest.importorskip("dlib")
# find_spec, not import: the package's __init__ needs pkg_resources (gone from setuptools on 3.13),
# which the solver never needs (solver.landmarks.detectors.dlib_model_path).
if importlib.util.find_spec("face_recognition_models") is None:
    pytest.skip("face_recognition_models not installed", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[2]

# Opens a .blend and prints what the demo baked, as JSON.
INSPECT_BLEND = r"""
import json, sys
import bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
from facecap_addon import keyframes
out = {"objects": {}, "actions": {}, "clips": {}}
for ob in bpy.data.objects:
    keys = ob.data.shape_keys if ob.type == "MESH" else None
    out["objects"][ob.name] = {"type": ob.type,
                               "n_keys": len(keys.key_blocks) - 1 if keys else 0,
                               "landmarks": list(ob.get("facecap_landmark_vertices", []))}
for act in bpy.data.actions:
    curves = {}
    for fc in keyframes.iter_fcurves(act):
        co = [0.0] * (2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        curves[f"{fc.data_path}[{fc.array_index}]"] = co
    out["actions"][act.name] = curves
for clip in bpy.data.movieclips:
    out["clips"][clip.name] = [t.name for t in clip.tracking.tracks]
print("JSON" + json.dumps(out))
"""



def scores_key(key: str) -> str:
    """The pinned key of a solve that reads MediaPipe's blendshape scores (the network term): an
    install without their model (``face_landmarker.task``) solves without them, pinned apart."""
    return key if has_task_model() else key + "_no_scores"

def run_demo(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "sample_scenes.demo", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def inspect_blend(path: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", INSPECT_BLEND, str(path)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("JSON"))
    return json.loads(line[4:])


def shape_curves(action: dict) -> dict[str, np.ndarray]:
    """``{shape key name: (K, 2) keyframe (frame, value)}`` of an inspected Action."""
    out = {}
    for path, co in action.items():
        if path.startswith('key_blocks["'):
            name = path.split('"')[1]
            out[name] = np.array(co).reshape(-1, 2)
    return out


def check_contact_sheet(path: Path) -> None:
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 600
    assert img.std() > 20                                  # a picture, not a blank canvas


@pytest.mark.slow
def test_demo_runs_the_whole_job_on_the_embedded_default(tmp_path):
    from solver.retarget.livelink import read_livelink_csv

    n = 30
    proc = run_demo("--out", tmp_path, "--frames", n)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    blend, sheet = tmp_path / "demo.blend", tmp_path / "contact_sheet.png"
    assert blend.exists() and sheet.exists()
    check_contact_sheet(sheet)
    assert not list(tmp_path.glob(".*"))                  # atomic writes leave no temp files

    info = inspect_blend(blend)
    head = info["objects"]["SampleHead"]
    assert head["n_keys"] == 52 and len(head["landmarks"]) == 68
    tracks = info["clips"]["astronaut_take.mp4"]
    assert sum(t.startswith("FaceCap.") for t in tracks) == 68   # detected into 68 tracks
    curves = shape_curves(info["actions"]["astronaut_take"])
    assert len(curves) == 52
    for name, co in curves.items():
        np.testing.assert_array_equal(co[:, 0], np.arange(1, n + 1))   # one key per video frame
        assert np.isfinite(co[:, 1]).all() and co[:, 1].min() >= -1e-6 and co[:, 1].max() <= 1 + 1e-6
    assert "astronaut_take_head" in info["actions"]        # head pose keyed on the object

    # the baked keys follow the synthetic take's true weights
    truth = read_livelink_csv(tmp_path / "astronaut_take_true_weights.csv")
    names = list(curves)
    baked = np.column_stack([curves[k][:, 1] for k in names])
    true = np.column_stack([truth.weights[:, truth.names.index(k)] for k in names])
    mae = np.abs(baked - true).mean()
    assert mae < 0.12, mae
    check_pinned(scores_key("demo_sample_30_baked"), baked, atol=1e-6)    # float32 keys
    assert "solved vs true weights: mean abs error" in proc.stdout


def test_demo_bad_input_is_one_line_and_exit_2(tmp_path):
    proc = run_demo("--out", tmp_path, "--video", tmp_path / "missing.mp4", timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facecap demo: error:") and "missing.mp4" in lines[0]
    proc = run_demo("--out", tmp_path, "--import-rig", tmp_path, timeout=120)
    assert proc.returncode == 2 and "needs --video" in proc.stderr


@pytest.mark.slow
def test_demo_on_ict_facekit_and_the_real_video(tmp_path):
    shared_path("rigs", "ict_facekit", "vertex_indices.json")
    shared_path("videos", "single_face.mp4")
    proc = run_demo("--rig", "ict", "--out", tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    check_contact_sheet(tmp_path / "contact_sheet.png")
    info = inspect_blend(tmp_path / "demo.blend")
    curves = shape_curves(info["actions"]["single_face"])
    assert len(curves) == 53
    assert all(len(co) == 72 for co in curves.values())   # every frame of the 72-frame video
    smile = curves["mouthSmile_L"][:, 1]
    check_pinned(scores_key("demo_ict_baked"), np.column_stack([curves[k][:, 1] for k in sorted(curves)]), atol=1e-6)
    assert smile.max() > 0.2                               # the performer smiles in this take
