"""Keyframe writer and rig conversion in the bpy module (headless Blender 5.0 layered actions)."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from facecap_addon import compat, keyframes, rig_io  # noqa: E402
from solver.rig import Rig  # noqa: E402

NAMES = ["jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmile_L", 'odd"name\\x']


@pytest.fixture
def rig():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rng = np.random.default_rng(1)
    n_v = 120
    return Rig(rng.normal(size=(n_v, 3)), rng.normal(size=(len(NAMES), n_v, 3)) * 0.1, NAMES,
               np.arange(68) + 10,
               face_indices=np.array([0, 1, 2, 2, 3, 4, 5], np.int32),
               face_offsets=np.array([0, 3, 7], np.int32))


def test_rig_round_trip(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    assert all(obj.data.shape_keys.key_blocks[n].value == 0.0 for n in NAMES)
    back = rig_io.rig_from_object(obj)
    assert back.names == NAMES
    np.testing.assert_allclose(back.neutral, rig.neutral, atol=1e-6)
    np.testing.assert_allclose(back.deltas, rig.deltas, atol=1e-5)
    np.testing.assert_array_equal(back.landmark_vertices, rig.landmark_vertices)
    np.testing.assert_array_equal(back.face_offsets, rig.face_offsets)
    np.testing.assert_array_equal(back.face_indices, rig.face_indices)
    sub = rig_io.rig_from_object(obj, shape_names=["eyeBlinkRight", "jawOpen"],
                                 solver_names=["eyeBlinkRight", "jawOpen"])
    np.testing.assert_allclose(sub.deltas[1], rig.deltas[0], atol=1e-5)


def test_relative_key_deltas(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    kbs = obj.data.shape_keys.key_blocks
    kbs["eyeBlinkLeft"].relative_key = kbs["jawOpen"]
    back = rig_io.rig_from_object(obj)
    np.testing.assert_allclose(back.deltas[1], rig.deltas[1] - rig.deltas[0], atol=1e-5)


def test_rig_errors(rig):
    mesh = bpy.data.meshes.new("plain")
    mesh.vertices.add(3)
    plain = bpy.data.objects.new("Plain", mesh)
    with pytest.raises(rig_io.RigError, match="no shape keys"):
        rig_io.rig_from_object(plain)
    obj = rig_io.object_from_rig(rig.with_landmarks(None), "NoLmk")
    with pytest.raises(rig_io.RigError, match="landmark vertices are not assigned"):
        rig_io.rig_from_object(obj)
    lmv = np.arange(68)
    lmv[5] = -1
    rig_io.set_landmark_vertices(obj, lmv)
    with pytest.raises(rig_io.RigError, match="not assigned yet"):
        rig_io.rig_from_object(obj)


def test_times_to_frames_mismatched_rates():
    t = np.arange(4) / 30.0
    np.testing.assert_allclose(keyframes.times_to_frames(t, 24, 1.0, 1), 1 + t * 24)
    np.testing.assert_allclose(keyframes.times_to_frames(t, 30000, 1001, 0), t * 30000 / 1001)


def test_bake_round_trip_layered(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    key = obj.data.shape_keys
    rng = np.random.default_rng(2)
    w = rng.uniform(size=(40, len(NAMES)))
    w[7, 2] = np.nan                                   # a lost frame on one channel
    frames = keyframes.times_to_frames(np.arange(40) / 30.0, 24.0, 1.0, 1)
    action = keyframes.bake_shape_keys(key, NAMES, w, frames, "take_A")
    assert action.name == "take_A"
    assert key.animation_data.action == action
    if compat.layered_actions():
        slot = key.animation_data.action_slot
        assert slot is not None and slot.target_id_type == "KEY"
        assert len(action.layers) == 1 and len(action.layers[0].strips) == 1
    curves = keyframes.read_shape_key_curves(action, key)
    assert set(curves) == set(NAMES)
    for j, name in enumerate(NAMES):
        fr, val = curves[name]
        keep = ~np.isnan(w[:, j])
        np.testing.assert_allclose(fr, frames[keep], atol=1e-4)
        np.testing.assert_allclose(val, w[keep, j], atol=1e-6)
    # evaluated by Blender at fractional frames: exact at the keys
    for i in (0, 5, 39):
        f = frames[i]
        bpy.context.scene.frame_set(int(np.floor(f)), subframe=float(f - np.floor(f)))
        assert key.key_blocks["jawOpen"].value == pytest.approx(w[i, 0], abs=1e-5)


def test_existing_action_untouched(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    key = obj.data.shape_keys
    frames = np.arange(5, dtype=float) + 1
    first = keyframes.bake_shape_keys(key, NAMES[:2], np.full((5, 2), 0.25), frames, "take")
    before = keyframes.read_shape_key_curves(first, key)
    second = keyframes.bake_shape_keys(key, NAMES[:2], np.full((5, 2), 0.75), frames, "take")
    assert second.name != "take" and first.name == "take"
    assert first.use_fake_user                     # kept in the file although now unassigned
    after = keyframes.read_shape_key_curves(first)
    for name in before:
        np.testing.assert_array_equal(before[name][1], after[name][1])
    third = keyframes.bake_shape_keys(key, NAMES[:2], np.full((5, 2), 0.5), frames, "take",
                                      replace=True)
    assert third.name == "take" and bpy.data.actions.get("take") == third


def test_bake_transform(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    frames = np.array([1.0, 2.5, 4.0])
    q = np.array([[1, 0, 0, 0], [-0.99, -0.1, 0, 0], [0.98, 0.2, 0, 0]], float)
    loc = np.array([[0, 0, 0], [np.nan, 0, 0], [1, 2, 3]], float)
    act = keyframes.bake_transform(obj, frames, loc, q, "head")
    paths = {(fc.data_path, fc.array_index): len(fc.keyframe_points)
             for fc in keyframes.iter_fcurves(act, obj)}
    assert paths[("location", 0)] == 2 and paths[("rotation_quaternion", 3)] == 3
    bpy.context.scene.frame_set(2, subframe=0.5)
    assert obj.rotation_quaternion[0] > 0          # sign-continuous (no flip through zero)


def test_bad_values_shape(rig):
    obj = rig_io.object_from_rig(rig, "Face")
    with pytest.raises(ValueError, match="expected values of shape"):
        keyframes.bake_shape_keys(obj.data.shape_keys, NAMES, np.zeros((3, 2)), [1, 2, 3], "x")
    with pytest.raises(ValueError, match="increase"):
        keyframes.bake_shape_keys(obj.data.shape_keys, NAMES[:1], np.zeros((2, 1)), [2, 1], "x")
