"""The solved gaze keyed onto eye objects and bones (headless bpy), and into the take's Live Link
eye channels."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import bake, keyframes, livelink_io, rig_io  # noqa: E402
from solver.errors import FacecapError  # noqa: E402
from solver.tracking.gaze import ypr_direction  # noqa: E402

GAZE = np.radians([[[0.0, 0.0], [0.0, 0.0]], [[20.0, -10.0], [15.0, -10.0]], [[np.nan, np.nan]] * 2,
                   [[-25.0, 12.0], [-30.0, 12.0]]])
FRAMES = np.array([1.0, 2.25, 3.5, 4.75])     # true times on a 24 fps scene (not whole frames)


def _rot(m) -> np.ndarray:
    return np.array(m.to_quaternion().to_matrix())


@pytest.fixture
def scene():
    from mathutils import Euler

    bpy.ops.wm.read_factory_settings(use_empty=True)
    face = rig_io.object_from_rig(make_rig(), "Face")           # +90° about X: the rig stands up
    face.rotation_euler = Euler((math.radians(90), 0, math.radians(30)))
    eye = bpy.data.objects.new("EyeR", None)                    # an empty, parented and turned
    bpy.context.scene.collection.objects.link(eye)
    parent = bpy.data.objects.new("Head", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.rotation_euler = Euler((0.2, -0.3, 0.5))
    eye.parent = parent
    eye.rotation_euler = Euler((0.4, 0.1, -0.7))
    arm_data = bpy.data.armatures.new("Rig")
    arm = bpy.data.objects.new("Rig", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    root = arm_data.edit_bones.new("head")
    root.head, root.tail = (0, 0, 0), (0, 0, 1)
    bone = arm_data.edit_bones.new("eye.L")
    bone.head, bone.tail, bone.parent = (0.3, -0.5, 1.2), (0.3, -0.9, 1.25), root
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.rotation_euler = Euler((0.1, 0.0, -0.4))
    arm.pose.bones["head"].rotation_mode = "XYZ"
    arm.pose.bones["head"].rotation_euler = Euler((0.0, 0.2, 0.1))
    bpy.context.view_layer.update()
    return SimpleNamespace(face=face, eye=eye, arm=arm)


def _forward_check(world_now, world_rest, head, gaze_e):
    """The eye's axis that looked along the head's forward at rest looks along the gaze now."""
    f_local = world_rest.T @ head @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(world_now @ f_local, head @ ypr_direction(*gaze_e), atol=1e-4)


def test_eyes_are_keyed_at_true_times_along_the_gaze(scene):
    result = SimpleNamespace(gaze=GAZE)
    head = _rot(scene.face.matrix_world)
    eye_rest = _rot(scene.eye.matrix_world)
    bone_rest = _rot(scene.arm.matrix_world) @ _rot(scene.arm.pose.bones["eye.L"].matrix)
    actions = bake.bake_eyes(bpy.context.scene, scene.face, result, FRAMES,
                             [(scene.eye, ""), (scene.arm, "eye.L")], "take01", False, "LINEAR")
    assert sorted(a.name for a in actions) == ["take01_eyes_EyeR", "take01_eyes_Rig"]
    curves = {(fc.data_path, fc.array_index): keyframes.fcurve_keys(fc)
              for a, o in zip(actions, (scene.eye, scene.arm)) for fc in keyframes.iter_fcurves(a, o)}
    fr, _ = curves[("rotation_quaternion", 0)]
    np.testing.assert_allclose(fr, FRAMES[[0, 1, 3]], atol=1e-5)     # the frame without gaze: no key
    assert ('pose.bones["eye.L"].rotation_quaternion', 3) in curves
    for k in (0, 1, 3):
        bpy.context.scene.frame_set(int(FRAMES[k]), subframe=float(FRAMES[k] % 1))
        bpy.context.view_layer.update()
        _forward_check(_rot(scene.eye.matrix_world), eye_rest, head, GAZE[k, 0])
        bone_now = _rot(scene.arm.matrix_world) @ _rot(scene.arm.pose.bones["eye.L"].matrix)
        _forward_check(bone_now, bone_rest, head, GAZE[k, 1])


def test_a_missing_bone_is_one_clear_error_and_no_gaze_keys_nothing(scene):
    with pytest.raises(FacecapError, match="no bone 'eye.X'"):
        bake.bake_eyes(bpy.context.scene, scene.face, SimpleNamespace(gaze=GAZE), FRAMES,
                       [(None, ""), (scene.arm, "eye.X")], "take", False, "LINEAR")
    assert bake.bake_eyes(bpy.context.scene, scene.face, SimpleNamespace(gaze=None), FRAMES,
                          [(scene.eye, ""), (None, "")], "take", False, "LINEAR") == []


def test_a_solve_with_gaze_keys_the_live_link_eye_channels(scene):
    from solver.tracking.gaze import livelink_eye_ypr

    T = len(GAZE)
    result = SimpleNamespace(names=["jawOpen"], weights=np.zeros((T, 1)), times=np.arange(T) / 30.0,
                             label="take", gaze=GAZE, head_ypr=lambda: np.zeros((T, 3)),
                             livelink_eye_ypr=lambda: livelink_eye_ypr(GAZE))
    take = livelink_io.take_from_result(result, FRAMES, bpy.context.scene)
    np.testing.assert_allclose(take.channels["LeftEyeYaw"], -GAZE[:, 1, 0])
    np.testing.assert_allclose(take.channels["RightEyePitch"], GAZE[:, 0, 1])


def _tracked_clip(tmp_path, T: int):
    """(scene, clip): a new scene with a T-frame video clip whose landmark tracks are filled."""
    from tests.addon.test_addon_helpers import make_landmarks, make_video

    from facecap_addon import scene_io

    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.facecap.load_video(filepath=str(make_video(tmp_path / "t.mp4", T))) == {"FINISHED"}
    scene = bpy.context.scene
    _w, pts, _cam = make_landmarks(make_rig(), T)
    scene_io.write_landmark_tracks(scene.facecap.clip, np.arange(T), pts)
    return scene, scene.facecap.clip


def test_iris_tracks_round_trip_and_feed_the_clip_take(tmp_path):
    from facecap_addon import scene_io
    from facecap_addon.operators.common import checked_reader
    from facecap_addon.operators.solve import take_for_clip

    T = 6
    scene, clip = _tracked_clip(tmp_path, T)
    assert scene_io.read_iris_tracks(clip, T) is None           # a clip tracked before gaze: none
    eyes = np.full((T, 2, 3), np.nan)
    eyes[:, 0] = np.c_[40 + np.arange(T), 50.5 + np.zeros(T), np.full(T, 0.8)]
    eyes[1:4, 1] = [[100.25, 48.0, 1.0]] * 3
    scene_io.write_iris_tracks(clip, np.arange(T), eyes)
    back = scene_io.read_iris_tracks(clip, T)
    np.testing.assert_allclose(back[:, :, :2], eyes[:, :, :2], atol=1e-3)
    assert np.isnan(back[0, 1]).all() and back[2, 0, 2] == 1.0
    eyes[:, 0] = np.nan                                        # rewrite: the right eye lost
    eyes[0, 0] = (10.0, 10.0, 1.0)
    scene_io.write_iris_tracks(clip, np.arange(T), eyes)
    back = scene_io.read_iris_tracks(clip, T)
    assert np.isfinite(back[0, 0]).all() and np.isnan(back[1:, 0]).all()
    scene.facecap.use_clip_tracks = True
    take = take_for_clip(clip, scene.facecap, checked_reader(clip))
    assert sorted(take.eyes) == [0, 1, 2, 3]
    np.testing.assert_allclose(take.eyes[2][1, :2], [100.25, 48.0], atol=1e-3)


def test_network_scores_kept_with_the_clip_feed_the_clip_take(tmp_path):
    """The blendshape scores Detect Landmarks keeps with the clip (scene_io.store_network_scores)
    survive a save and reload and feed a solve from the clip's tracks; an edited property is not
    trusted."""
    from facecap_addon import scene_io
    from facecap_addon.operators.common import checked_reader
    from facecap_addon.operators.solve import take_for_clip
    from solver.landmarks.scores import TakeScores

    T = 6
    scene, clip = _tracked_clip(tmp_path, T)
    assert scene_io.network_scores(clip) is None
    scores = TakeScores()
    for f in (0, 2, 5):
        scores.add(f, ["cheekPuff", "jawOpen"], np.array([0.1 * f, 0.5]))
    scene_io.store_network_scores(clip, scores)
    path = tmp_path / "kept.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    clip = scene.facecap.clip
    scene.facecap.use_clip_tracks = True
    take = take_for_clip(clip, scene.facecap, checked_reader(clip))
    assert take.scores.names == ["cheekPuff", "jawOpen"] and sorted(take.scores.by_frame) == [0, 2, 5]
    np.testing.assert_allclose(take.scores.by_frame[5], [0.5, 0.5])
    clip[scene_io.SCORES_PROPERTY] = [0.0, 1.0, 2.0]            # edited by hand: wrong length
    assert scene_io.network_scores(clip) is None
    scene_io.store_network_scores(clip, None)                    # forgotten
    assert scene_io.SCORE_NAMES_PROPERTY not in clip and scene_io.network_scores(clip) is None
