"""Issue 8 in Blender: the "FaceCap Error" colour attribute on a copy of the rig holds the per-vertex
error against ground truth at the chosen frame, through the same gradient as the PNG heat maps."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import SHAPES, addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import keyframes, rig_io, scene_io  # noqa: E402


def test_error_layer_holds_the_per_vertex_error_at_the_frame(tmp_path):
    from solver.evaluation.evaluate import default_regions
    from solver.evaluation.heatmap import error_colors
    from solver.retarget.livelink import write_weights_csv

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.frame_start = 30, 1
    rig = make_rig()
    obj = rig_io.object_from_rig(rig, "Face")
    scene.facecap.rig_object = obj
    keys, names = scene_io.solve_selection(obj)
    T = 5
    solved = np.linspace(0.1, 0.5, T)[:, None] * np.ones(len(SHAPES))
    truth = solved.copy()
    truth[3, 0] += 0.4                                        # frame 4: jawOpen off by 0.4
    keyframes.bake_shape_keys(obj.data.shape_keys, keys, solved, np.arange(T) + 1.0, "take")
    write_weights_csv(tmp_path / "truth.csv", names, truth, np.arange(T) / 30.0)
    scene.frame_set(4)
    assert bpy.ops.facecap.error_heatmap(filepath=str(tmp_path / "truth.csv"), scale_cm=1.0) == {"FINISHED"}
    copy = bpy.data.objects["Face FaceCap Error"]
    assert copy.data is not obj.data and copy["facecap_error_of"] == "Face"
    rig_solver = rig_io.rig_from_object(obj, keys, names)
    face = default_regions(rig_solver)["face"]
    expect = np.full(rig.n_vertices, np.nan)
    expect[face] = np.linalg.norm(0.4 * rig_solver.deltas[0][face], axis=1)   # exact per-vertex norms
    rgba = np.empty(4 * rig.n_vertices, np.float32)
    copy.data.color_attributes["FaceCap Error"].data.foreach_get("color", rgba)
    np.testing.assert_allclose(rgba.reshape(-1, 4)[:, :3], error_colors(expect, 1.0)[:, ::-1], atol=1e-6)
    # a second heat map replaces our own copy, never the user's objects
    assert bpy.ops.facecap.error_heatmap(filepath=str(tmp_path / "truth.csv"), frame=1) == {"FINISHED"}
    assert sum(o.name.startswith("Face FaceCap Error") for o in bpy.data.objects) == 1
    with pytest.raises(RuntimeError, match="no ground-truth row"):
        bpy.ops.facecap.error_heatmap(filepath=str(tmp_path / "truth.csv"), frame=40)
