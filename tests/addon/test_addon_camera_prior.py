"""Camera calibration from a checkerboard clip and prior training from Live Link Face CSVs,
through the add-on operators (headless bpy)."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import rig_io, scene_io  # noqa: E402


def _board_video(path, n=6):
    import cv2

    try:
        from tests.solver.geometry.test_camera import board_views       # H1's checkerboard renderer (true fx = 700)
    except ImportError:
        pytest.skip("tests/solver/geometry/test_camera.py board renderer not available")
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for img in board_views(n, seed=3):
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


def test_calibrate_from_checkerboard_clip(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    clip = scene_io.load_clip(str(_board_video(tmp_path / "board.avi")))
    s.calib_clip, s.calib_cols, s.calib_rows, s.calib_square = clip, 9, 6, 2.5
    assert bpy.ops.facecap.camera_calibrate() == {"FINISHED"}
    assert s.camera_source == "MANUAL"
    assert s.fx == pytest.approx(700.0, rel=0.02) and s.calib_views >= 3
    assert 0 <= s.calib_rms < 1.0
    cam = scene_io.camera_from_settings(s, 320, 240)                   # rescaled to another video
    assert cam.fx == pytest.approx(s.fx / 2, rel=1e-6) and cam.width == 320
    s.calib_clip = None
    with pytest.raises(RuntimeError, match="(?i)checkerboard clip"):
        bpy.ops.facecap.camera_calibrate()


def test_prior_from_livelink_csv(tmp_path):
    from solver.retarget.livelink import write_weights_csv
    from solver.prior.kde import KDEPrior

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = rig_io.object_from_rig(make_rig(), "Face")
    s = bpy.context.scene.facecap
    s.rig_object = obj
    rng = np.random.default_rng(0)
    llf_names = ["JawOpen", "EyeBlinkLeft", "EyeBlinkRight", "MouthSmileLeft", "BrowInnerUp", "CheekPuff"]
    w = np.clip(rng.normal(0.3, 0.1, size=(200, len(llf_names))), 0, 1)
    w[:, 0] = np.linspace(0, 1, 200)
    for k in range(2):
        write_weights_csv(tmp_path / f"take{k}.csv", llf_names, w, np.arange(200) / 60.0)
    s.prior_source = "LIVELINK"
    s.prior_inputs = str(tmp_path)                                     # a folder of CSVs
    out = tmp_path / "prior.npz"
    assert bpy.ops.facecap.train_prior(filepath=str(out)) == {"FINISHED"}
    assert s.prior_frames == 400 and s.prior_clusters > 0
    kde = KDEPrior.load(out)
    keys, solver_names = scene_io.solve_selection(obj)
    assert list(kde.shape_names_) == solver_names                      # trained for this rig
    assert kde.mean_[solver_names.index("jawOpen")] == pytest.approx(0.5, abs=1e-6)
    assert bpy.ops.facecap.prior_info() == {"FINISHED"}
    s.prior_inputs = str(tmp_path / "missing_folder")
    with pytest.raises(RuntimeError, match="missing_folder"):
        bpy.ops.facecap.train_prior(filepath=str(out))


@pytest.mark.slow
def test_prior_from_marker_files_on_ict(tmp_path):
    """Real optical marker capture (AnimFace jaw take) → weights on ICT-FaceKit → prior."""
    pytest.importorskip("solver.prior.markers")
    from tests.conftest import shared_path

    from solver.paths import PROJECT_ROOT
    from solver.prior.kde import KDEPrior

    rig_dir = shared_path("rigs", "ict_facekit")
    full = shared_path("mocap", "animface_markers", "JawMoCap.markers.csv")
    take = tmp_path / "jaw_first200.csv"                # a 200-frame excerpt keeps the test short
    take.write_text("".join(full.read_text().splitlines(keepends=True)[:201]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = rig_io.import_obj_set(rig_dir, rig_dir / "vertex_indices.json")
    s = bpy.context.scene.facecap
    s.rig_object, s.prior_source, s.prior_inputs = obj, "MARKERS", str(take)
    s.marker_map_path = str(PROJECT_ROOT / "solver" / "data" / "animface_ict_marker_map.json")
    out = tmp_path / "prior_markers.npz"
    assert bpy.ops.facecap.train_prior(filepath=str(out)) == {"FINISHED"}
    kde = KDEPrior.load(out)
    assert s.prior_frames == 200 and s.prior_clusters > 0
    names = list(kde.shape_names_)
    assert len(names) == 53
    assert kde.mean_[names.index("jawOpen")] > kde.mean_[names.index("eyeBlinkLeft")]  # a jaw take
