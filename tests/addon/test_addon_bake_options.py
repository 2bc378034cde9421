"""Issue 17: keys on whole scene frames when the take's rate differs, optional key reduction, and
the solved weights as ARKit-named control properties that drivers on other meshes read."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon  # noqa: E402,F401 (autouse fixture)
from tests.addon.test_addon_livelink import _scene, _small_rig, _take_result  # noqa: E402

from facecap_addon import bake, controls, keyframes  # noqa: E402

NAMES = ["jawOpen", "eyeBlinkLeft", "mouthSmile_L"]


def _curves(action, id_data=None):
    shapes, props = keyframes.read_fcurves(action, id_data)
    return ({n: keyframes.fcurve_keys(fc) for n, fc in shapes.items()},
            {n: keyframes.fcurve_keys(fc) for n, fc in props.items()})


# ------------------------------------------------------------------ resampling onto scene frames
def test_whole_frame_samples_interpolate_the_true_time_keys():
    frames = 1 + np.arange(10) * 24 / 30                     # a 30 fps take in a 24 fps scene
    values = np.c_[frames * 0.1, np.sin(frames)]
    whole, out = keyframes.whole_frame_samples(frames, values)
    np.testing.assert_array_equal(whole, np.arange(1, 9))    # every scene frame the take spans
    np.testing.assert_allclose(out[:, 0], whole * 0.1)       # exact for a linear curve
    np.testing.assert_allclose(out[:, 1], [np.interp(f, frames, values[:, 1]) for f in whole])


def test_whole_frame_samples_keep_lost_frames_lost_and_whole_frames_unchanged():
    frames = np.array([1.0, 1.8, 2.6, 3.4, 4.2])
    values = np.array([0.0, 1.0, np.nan, 3.0, 4.0])
    whole, out = keyframes.whole_frame_samples(frames, values)
    assert whole.tolist() == [1, 2, 3, 4]
    assert out[0] == 0 and np.isnan(out[1]) and np.isnan(out[2]) and out[3] == pytest.approx(3.75)
    same_f, same_v = keyframes.whole_frame_samples(np.arange(1.0, 6.0), values)
    np.testing.assert_array_equal(same_f, np.arange(1.0, 6.0))
    np.testing.assert_array_equal(same_v, values)


def test_bake_on_scene_frames_keys_whole_frames_at_the_true_time_values():
    scene = _scene(24)
    obj = _small_rig(NAMES, "Face")
    result = _take_result(n=12, lost=())
    out = bake.bake_result(scene, obj, NAMES, result, "resampled", timing="SCENE_FRAMES")
    shapes, props = _curves(out["action"], obj.data.shape_keys)
    true_frames = keyframes.scene_frames(scene, result.times)
    for j, name in enumerate(NAMES):
        f, v = shapes[name]
        np.testing.assert_array_equal(f, np.arange(1, int(true_frames[-1]) + 1))
        np.testing.assert_allclose(v, np.interp(f, true_frames, result.weights[:, j]), atol=1e-6)
    assert set(props) >= {"HeadYaw", "HeadPitch", "HeadRoll"}
    assert np.all(props["HeadYaw"][0] == np.round(props["HeadYaw"][0]))
    # next to it, today's true-time keys
    out = bake.bake_result(scene, obj, NAMES, result, "true_time")
    f, _ = _curves(out["action"], obj.data.shape_keys)[0]["jawOpen"]
    np.testing.assert_allclose(f, true_frames, atol=1e-5)


def test_head_pose_on_scene_frames_is_keyed_on_whole_frames():
    scene = _scene(24)
    obj = _small_rig(NAMES, "Face")
    from solver.geometry.camera import Camera

    result = _take_result(n=12, lost=())
    result.camera = Camera.guess(640, 480)
    out = bake.bake_result(scene, obj, NAMES, result, "pose", head_pose="OBJECT", timing="SCENE_FRAMES")
    fcs = list(keyframes.iter_fcurves(out["pose_action"], obj))
    assert fcs
    for fc in fcs:
        f, _ = keyframes.fcurve_keys(fc)
        assert np.all(f == np.round(f))
    q = np.array([[fc.evaluate(5.0) for fc in fcs if fc.data_path == "rotation_quaternion"]])
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-5)


# ------------------------------------------------------------------ key reduction
def test_reduce_keys_keeps_every_dropped_key_within_the_tolerance():
    rng = np.random.default_rng(0)
    frames = np.arange(400.0)
    values = np.clip(0.5 + 0.4 * np.sin(frames / 25) + rng.normal(0, 0.002, 400), 0, 1)
    for tol in (0.001, 0.01, 0.05):
        keep = keyframes.reduce_keys(frames, values, tol)
        assert keep[0] and keep[-1]
        again = np.interp(frames, frames[keep], values[keep])
        assert np.abs(again - values).max() <= tol + 1e-12
    assert keyframes.reduce_keys(frames, values, 0.05).sum() < 0.2 * frames.size
    assert keyframes.reduce_keys(frames, values, 0.0).all()


def test_bake_with_reduction_writes_fewer_keys_that_reproduce_the_solve():
    scene = _scene(30)
    obj = _small_rig(NAMES, "Face")
    result = _take_result(n=60, lost=(20, 21))
    t = result.times
    result.weights[:, 0] = np.where(result.lost, np.nan, 0.5 + 0.4 * np.sin(t * 3))   # smooth
    result.weights[:, 1] = np.where(result.lost, np.nan, 0.25)                          # constant
    out = bake.bake_result(scene, obj, NAMES, result, "reduced", tolerance=0.01)
    shapes, _ = _curves(out["action"], obj.data.shape_keys)
    frames = keyframes.scene_frames(scene, result.times)
    ok = ~result.lost
    for j, name in enumerate(NAMES):
        f, v = shapes[name]
        assert len(f) <= ok.sum()
        again = np.interp(frames[ok], f, v)
        assert np.abs(again - result.weights[ok, j]).max() <= 0.01 + 1e-6, name
    assert len(shapes["eyeBlinkLeft"][0]) <= 4            # a constant: its ends (and the gap's)
    assert len(shapes["jawOpen"][0]) < 0.5 * ok.sum()


# ------------------------------------------------------------------ control properties and drivers
def test_control_properties_carry_the_shape_key_curves():
    scene = _scene(30)
    obj = _small_rig(NAMES, "Face")
    result = _take_result(n=10, lost=(4,))
    out = bake.bake_result(scene, obj, NAMES, result, "take", controls=controls.CONTROLS_NAME)
    ctrl = out["controls"]
    assert ctrl.type == "EMPTY" and ctrl.name == "FaceCap Controls" and ctrl.name in scene.objects
    assert ctrl.animation_data.action == out["controls_action"]
    shapes, _ = _curves(out["action"], obj.data.shape_keys)
    _, props = _curves(out["controls_action"], ctrl)
    # the rig's names in ARKit spelling: mouthSmile_L → mouthSmileLeft
    for rig_name, arkit in [("jawOpen", "jawOpen"), ("eyeBlinkLeft", "eyeBlinkLeft"),
                            ("mouthSmile_L", "mouthSmileLeft")]:
        np.testing.assert_array_equal(props[arkit][0], shapes[rig_name][0])
        np.testing.assert_allclose(props[arkit][1], shapes[rig_name][1])
    assert {"HeadYaw", "HeadPitch", "HeadRoll"} <= set(props)


def test_a_driven_shape_key_follows_the_control_property_after_a_frame_change():
    scene = _scene(30)
    face = _small_rig(NAMES, "Face")
    other = _small_rig(["JawOpen", "mouthSmileLeft", "browInnerUp_L", "Unrelated"], "Other")
    result = _take_result(n=10, lost=())
    ctrl = bake.bake_result(scene, face, NAMES, result, "take", controls=controls.CONTROLS_NAME)["controls"]
    ctrl["browInnerUp"] = 0.3                 # a single-sided channel drives both split shapes
    driven, skipped = controls.add_drivers_by_name(other, ctrl)
    assert sorted(driven) == ["JawOpen", "browInnerUp_L", "mouthSmileLeft"] and skipped == ["Unrelated"]
    kb = other.data.shape_keys.key_blocks
    for i in (2, 7):
        frame = int(round(keyframes.scene_frames(scene, result.times[i:i + 1])[0]))
        scene.frame_set(frame)
        assert kb["JawOpen"].value == pytest.approx(result.weights[i, 0], abs=1e-5)
        assert kb["mouthSmileLeft"].value == pytest.approx(result.weights[i, 2], abs=1e-5)
        assert kb["browInnerUp_L"].value == pytest.approx(0.3, abs=1e-5)
    again, _ = controls.add_drivers_by_name(other, ctrl)           # idempotent: one driver each
    assert sorted(again) == sorted(driven)
    assert len(other.data.shape_keys.animation_data.drivers) == 3


def test_add_drivers_operator_reports_what_it_drove():
    scene = _scene(30)
    face = _small_rig(NAMES, "Face")
    other = _small_rig(["jawOpen", "Nothing"], "Other")
    assert not bpy.ops.facecap.add_drivers.poll()                  # no control object yet
    bake.bake_result(scene, face, NAMES, _take_result(), "take", controls=controls.CONTROLS_NAME)
    scene.facecap.driven_object = other
    assert bpy.ops.facecap.add_drivers() == {"FINISHED"}
    assert "1 shape keys driven" in scene.facecap.status
