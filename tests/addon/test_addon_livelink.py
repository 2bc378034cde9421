"""Live Link Face CSV in and out of Blender (bpy module): real takes round-trip through an Action,
rows land at their true time in any scene frame rate, solved takes export with their head pose."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.conftest import shared_path  # noqa: E402
from tests.addon.test_addon_helpers import addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import bake, keyframes, livelink_io, rig_io  # noqa: E402
from solver.retarget.livelink import (EYE_COLUMNS, HEAD_COLUMNS, LIVELINK_SHAPES, head_ypr_to_livelink,  # noqa: E402
                             read_livelink_csv, write_livelink_csv)
from solver.rig import Rig  # noqa: E402

TAKES = {"jmtechart": ("jmtechart", "MySlate_3_Jason_Millers_iPhone.csv"),
         "alex": ("alexdjulin_rom", "alex_rom_3.csv")}


@pytest.fixture(scope="module")
def sample_rig():
    from sample_scenes.sample_rig import make_sample_rig

    return make_sample_rig()


def _scene(fps: int = 24, fps_base: float = 1.0, frame_start: int = 1):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = fps, fps_base, frame_start
    return scene


def _head(rig, fps: int = 24, frame_start: int = 1):
    """The sample head (52 ARKit shape keys) as the scene's face rig."""
    scene = _scene(fps, frame_start=frame_start)
    obj = rig_io.object_from_rig(rig, "Head")
    scene.facecap.rig_object = obj
    return scene, obj


def _take_file(tmp_path, which: str, spelling: str):
    """The real take, or a copy whose header spells the count column ``BlendshapeCount``."""
    src = shared_path("captures", "livelinkface", *TAKES[which])
    if spelling == "BlendShapeCount":
        return src
    text = src.read_text()
    assert text.startswith("Timecode,BlendShapeCount,")
    dst = tmp_path / src.name
    dst.write_text(text.replace("BlendShapeCount", spelling, 1))
    return dst


def _assert_same_take(path_in, path_out):
    a, b = read_livelink_csv(path_in), read_livelink_csv(path_out)
    head_in = path_in.read_text().splitlines()[0].split(",")
    assert path_out.read_text().splitlines()[0].split(",") == [head_in[0], "BlendshapeCount", *head_in[2:]]
    assert len(head_in) == 63                                        # all 63 columns, today's app's spelling
    assert a.names == b.names == LIVELINK_SHAPES and b.count_column == "BlendshapeCount"
    assert b.n_frames == a.n_frames
    np.testing.assert_allclose(b.times, a.times, rtol=0, atol=1e-3)             # 1 ms
    np.testing.assert_allclose(b.weights, a.weights, rtol=0, atol=1e-6)         # float32 keys
    np.testing.assert_allclose(b.head_ypr, a.head_ypr, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.eye_ypr, a.eye_ypr, rtol=0, atol=1e-6)
    counts = {ln.split(",")[1] for ln in path_out.read_text().splitlines()[1:]}
    assert counts == {"61"}


@pytest.mark.parametrize("spelling", ["BlendShapeCount", "BlendshapeCount"])
@pytest.mark.parametrize("which", ["jmtechart", pytest.param("alex", marks=pytest.mark.slow)])
def test_real_take_round_trip_through_an_action(which, spelling, sample_rig, tmp_path):
    path = _take_file(tmp_path, which, spelling)
    scene, obj = _head(sample_rig, fps=24)
    assert bpy.ops.facecap.import_livelink(filepath=str(path)) == {"FINISHED"}
    action = obj.data.shape_keys.animation_data.action
    assert action.name == path.stem and scene.facecap.source_action == action
    shapes, props = keyframes.read_fcurves(action, obj.data.shape_keys)
    assert len(shapes) == 52 and set(props) == set(HEAD_COLUMNS + EYE_COLUMNS)
    scene.render.fps = 50                   # the Action keeps its own timing: a later rate change is harmless
    out = tmp_path / "out.csv"
    # a 60 fps take is already at the app's rate: the default export writes its rows as they are
    rate = "APP" if which == "jmtechart" else "SOURCE"
    assert bpy.ops.facecap.export_livelink(filepath=str(out), rate=rate) == {"FINISHED"}
    _assert_same_take(path, out)
    assert not list(tmp_path.glob("*.tmp"))                          # atomic write left nothing


def test_60fps_take_in_a_24fps_scene_keys_rows_at_their_true_time(sample_rig, tmp_path):
    path = shared_path("captures", "livelinkface", *TAKES["jmtechart"])
    take = read_livelink_csv(path)
    assert take.fps == 60
    scene, obj = _head(sample_rig, fps=24, frame_start=10)
    res = livelink_io.import_livelink_csv(path, obj, scene)
    expected = (take.times - take.times[0]) * 24 + 10
    curves = keyframes.read_shape_key_curves(res.action, obj.data.shape_keys)
    frames, values = curves["jawOpen"]
    np.testing.assert_allclose(frames, expected, rtol=0, atol=1e-3)
    np.testing.assert_allclose(values, take.weights[:, take.names.index("JawOpen")], atol=1e-6)
    _, props = keyframes.read_fcurves(res.action, obj.data.shape_keys)
    eye = keyframes.fcurve_keys(props["LeftEyePitch"])[1]
    np.testing.assert_allclose(eye, take.eye_ypr[:, 1], atol=1e-6)
    assert res.action[livelink_io.START_PROP] == pytest.approx(take.times[0], abs=1e-9)
    assert res.action[livelink_io.RATE_PROP] == 24 and not res.unkeyed
    assert "HeadYaw" in obj.data.shape_keys.keys()                    # the channel's property exists


ICT_LIKE = ["browInnerUp_L", "browInnerUp_R", "cheekPuff_L", "cheekPuff_R", "eyeBlink_L", "jawOpen", "Custom"]


def _small_rig(names, name="Small"):
    rng = np.random.default_rng(3)
    rig = Rig(rng.normal(size=(20, 3)), rng.normal(size=(len(names), 20, 3)) * 0.1, list(names))
    return rig_io.object_from_rig(rig, name)


def _synthetic_take(path, n=12, fps=30.0, seed=0, head=None):
    rng = np.random.default_rng(seed)
    w = rng.uniform(0, 1, (n, 52))
    t = 3600.0 + np.arange(n) / fps
    eyes = rng.uniform(-0.3, 0.3, (n, 6))
    write_livelink_csv(path, LIVELINK_SHAPES, w, t, head, eyes, fps=None)  # a take at `fps`
    return read_livelink_csv(path)


def test_import_maps_names_and_never_overwrites_unless_asked(tmp_path):
    scene = _scene(30)
    obj = _small_rig(ICT_LIKE)
    scene.facecap.rig_object = obj
    take = _synthetic_take(tmp_path / "take.csv")
    res = livelink_io.import_livelink_csv(tmp_path / "take.csv", obj, scene)
    assert res.unkeyed == ["Custom"] and "Custom" in res.summary()
    curves = keyframes.read_shape_key_curves(res.action)
    col = {n: take.weights[:, i] for i, n in enumerate(take.names)}
    for key, src in [("browInnerUp_L", "BrowInnerUp"), ("browInnerUp_R", "BrowInnerUp"),
                     ("cheekPuff_R", "CheekPuff"), ("eyeBlink_L", "EyeBlinkLeft"), ("jawOpen", "JawOpen")]:
        np.testing.assert_allclose(curves[key][1], col[src], atol=1e-6)
    np.testing.assert_allclose(curves["jawOpen"][0], 1 + np.arange(12), atol=1e-4)
    first = res.action
    before = keyframes.read_shape_key_curves(first)["jawOpen"][1].copy()
    again = livelink_io.import_livelink_csv(tmp_path / "take.csv", obj, scene)
    assert again.action.name == "take.001" and bpy.data.actions.get("take") == first
    np.testing.assert_array_equal(keyframes.read_shape_key_curves(first)["jawOpen"][1], before)
    assert first.use_fake_user                                          # kept although unassigned
    n = len(bpy.data.actions)
    bpy.ops.facecap.import_livelink(filepath=str(tmp_path / "take.csv"), action_name="take", replace=True)
    assert len(bpy.data.actions) == n and obj.data.shape_keys.animation_data.action.name == "take"


def test_import_errors_are_one_line(tmp_path):
    scene = _scene()
    obj = _small_rig(["foo", "bar"])
    scene.facecap.rig_object = obj
    bad = tmp_path / "notes.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(RuntimeError, match="no 'Timecode' column") as info:
        bpy.ops.facecap.import_livelink(filepath=str(bad))
    assert "internal error" not in str(info.value)
    _synthetic_take(tmp_path / "take.csv")
    with pytest.raises(RuntimeError, match="matches a shape key of Small"):
        bpy.ops.facecap.import_livelink(filepath=str(tmp_path / "take.csv"))
    assert obj.data.shape_keys.animation_data is None
    assert not bpy.ops.facecap.export_livelink.poll()                   # no Action yet
    scene.facecap.rig_object = None
    assert not bpy.ops.facecap.import_livelink.poll()


def test_head_rotation_option_keys_the_object(tmp_path):
    scene = _scene(30)
    obj = _small_rig(["jawOpen"], "Face")
    obj.rotation_euler = (0, 0, 0)
    scene.facecap.rig_object = obj
    head = np.zeros((12, 3))
    head[:, 0] = 0.3                                                   # Live Link HeadYaw
    _synthetic_take(tmp_path / "take.csv", head=head)
    assert bpy.ops.facecap.import_livelink(filepath=str(tmp_path / "take.csv"), head_rotation=True) == {"FINISHED"}
    act = obj.animation_data.action
    assert act.name == "take_head"
    q = [keyframes.fcurve_keys(fc)[1][0] for fc in sorted(keyframes.iter_fcurves(act, obj),
                                                            key=lambda f: f.array_index)]
    # facecap yaw = −HeadYaw, about the rig's +y: q = (cos(−0.15), 0, sin(−0.15), 0)
    np.testing.assert_allclose(q, [np.cos(-0.15), 0, np.sin(-0.15), 0], atol=1e-6)
    from mathutils import Quaternion

    res = livelink_io.import_livelink_csv(tmp_path / "take.csv", obj, scene, head_rotation=True)
    again = [keyframes.fcurve_keys(fc)[1][0] for fc in sorted(keyframes.iter_fcurves(res.head_action, obj),
                                                                key=lambda f: f.array_index)]
    np.testing.assert_allclose(again, q, atol=1e-7)                    # a second take: the same rest, no drift
    up = _small_rig(["jawOpen"], "Upright")
    up.rotation_euler, up.scale = (np.pi / 2, 0, 0), (0.01, 0.01, 0.01)   # a Y-up rig in cm, stood up
    bpy.context.view_layer.update()
    res = livelink_io.import_livelink_csv(tmp_path / "take.csv", up, scene, head_rotation=True)
    q = [keyframes.fcurve_keys(fc)[1][0] for fc in sorted(keyframes.iter_fcurves(res.head_action, up),
                                                            key=lambda f: f.array_index)]
    expected = Quaternion((1, 0, 0), np.pi / 2) @ Quaternion((0, 1, 0), -0.3)      # rest · head
    np.testing.assert_allclose(q, list(expected), atol=1e-6)


def _take_result(n=8, lost=(3,), seed=0):
    import cv2

    from solver.result import TakeResult

    rng = np.random.default_rng(seed)
    names = ["jawOpen", "eyeBlinkLeft", "mouthSmile_L"]
    w = rng.uniform(0, 1, (n, 3))
    rvecs = np.array([cv2.Rodrigues(cv2.Rodrigues(np.array([0.1 * np.sin(i), 0.2, 0.05 * i]))[0])[0].ravel()
                      for i in range(n)])
    lost_mask = np.zeros(n, bool)
    lost_mask[list(lost)] = True
    w[lost_mask] = np.nan
    rvecs[lost_mask] = np.nan
    nan = np.full(n, np.nan)
    return TakeResult(names=names, frames=np.arange(n), times=np.arange(n) / 30.0, weights=w, lost=lost_mask,
                      recovered=np.zeros(n, bool), rvecs=rvecs, tvecs=np.tile([0, 0, 60.0], (n, 1)),
                      quaternions=np.full((n, 4), np.nan), reprojection_error_px=nan,
                      reprojection_max_px=nan, prior_energy=nan, prior_log_density=nan,
                      landmark_confidence=nan)


def test_solved_take_exports_with_its_head_pose(tmp_path):
    scene = _scene(24)
    obj = _small_rig(["jawOpen", "eyeBlink_L", "mouthSmile_L"], "Face")
    result = _take_result()
    out = bake.bake_result(scene, obj, ["jawOpen", "eyeBlink_L", "mouthSmile_L"], result, "solved")
    assert out["action"][bake.SOLVED_TAG]
    path = tmp_path / "solved.csv"
    take, mapping = livelink_io.export_livelink_csv(out["action"], path, obj, scene, fps=None)
    back = read_livelink_csv(path)
    ok = ~result.lost                                                  # lost frames have no keys
    assert back.n_frames == ok.sum()
    np.testing.assert_allclose(back.times, result.times[ok], atol=1e-3)
    np.testing.assert_allclose(back.head_ypr, head_ypr_to_livelink(result.head_ypr())[ok], atol=1e-6)
    assert np.abs(back.head_ypr).max() > 0.1
    for name, src in [("JawOpen", 0), ("EyeBlinkLeft", 1), ("MouthSmileLeft", 2)]:
        np.testing.assert_allclose(back.weights[:, back.names.index(name)], result.weights[ok, src], atol=1e-6)
    assert "TongueOut" in mapping.unmapped_targets


def test_export_samples_every_frame_when_curves_have_different_keys(tmp_path):
    scene = _scene(25)
    obj = _small_rig(["jawOpen", "eyeBlinkLeft"], "Face")
    key = obj.data.shape_keys
    for f, v in [(1, 0.0), (5, 0.8), (9, 0.4)]:
        key.key_blocks["jawOpen"].value = v
        key.key_blocks["jawOpen"].keyframe_insert("value", frame=f)
    for f, v in [(3, 0.2), (9, 1.0)]:
        key.key_blocks["eyeBlinkLeft"].value = v
        key.key_blocks["eyeBlinkLeft"].keyframe_insert("value", frame=f)
    for fc in keyframes.iter_fcurves(key.animation_data.action, key):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    path = tmp_path / "hand.csv"
    livelink_io.export_livelink_csv(key.animation_data.action, path, obj, scene, fps=None)
    back = read_livelink_csv(path)
    frames = np.arange(1, 10)
    np.testing.assert_allclose(back.times, (frames - 1) / 25.0, atol=1e-3)
    np.testing.assert_allclose(back.weights[:, back.names.index("JawOpen")],
                               np.interp(frames, [1, 5, 9], [0.0, 0.8, 0.4]), atol=1e-6)
    np.testing.assert_allclose(back.weights[:, back.names.index("EyeBlinkLeft")],
                               np.interp(frames, [3, 9], [0.2, 1.0]), atol=1e-6)   # held before its first key


@pytest.mark.parametrize("copy", [True, False])
def test_bake_with_channels_same_keys_with_or_without_fcurve_copy(copy, monkeypatch):
    from facecap_addon import compat

    if not copy:
        monkeypatch.setattr(compat, "COPY_FCURVE", (999, 0, 0))       # the pre-5.0 path
    assert compat.copy_fcurve(None, None, "x", version=(4, 5, 0)) is None
    _scene()
    names = ["jawOpen", "eyeBlinkLeft", "mouthSmileLeft"]
    obj = _small_rig(names, "Face")
    rng = np.random.default_rng(2)
    w = rng.uniform(0, 1, (15, 3))
    w[4, 1] = np.nan                                                   # one lost cell: its own frames
    frames = 1 + np.arange(15) * 0.8
    yaw = rng.uniform(-1, 1, 15)
    act = keyframes.bake_shape_keys(obj.data.shape_keys, names, w, frames, "t", channels={"HeadYaw": yaw})
    shapes, props = keyframes.read_fcurves(act, obj.data.shape_keys)
    for j, name in enumerate(names):
        f, v = keyframes.fcurve_keys(shapes[name])
        ok = ~np.isnan(w[:, j])
        np.testing.assert_allclose(f, frames[ok], atol=1e-6)
        np.testing.assert_allclose(v, w[ok, j], atol=1e-6)
        assert shapes[name].group.name == "Shape Keys"
    np.testing.assert_allclose(keyframes.fcurve_keys(props["HeadYaw"])[1], yaw, atol=1e-6)
    assert props["HeadYaw"].group.name == keyframes.CHANNEL_GROUP
    for fc in keyframes.iter_fcurves(act):
        assert {kp.interpolation for kp in fc.keyframe_points} == {"LINEAR"}


def test_export_writes_60_rows_per_second_at_true_times_unless_told(tmp_path):
    """Live Link players stream rows at 60/s: a 30 fps solve is written at 60 rows/s by default,
    each row the take at its true time; the operator's rate chooses another."""
    scene = _scene(24)
    obj = _small_rig(["jawOpen", "eyeBlink_L", "mouthSmile_L"], "Face")
    scene.facecap.rig_object = obj
    result = _take_result(lost=())
    bake.bake_result(scene, obj, ["jawOpen", "eyeBlink_L", "mouthSmile_L"], result, "solved")
    path = tmp_path / "solved.csv"
    assert bpy.ops.facecap.export_livelink(filepath=str(path)) == {"FINISHED"}
    back = read_livelink_csv(path)
    assert back.n_frames == 2 * result.n_frames and back.count_column == "BlendshapeCount"
    t = back.times - back.times[0]
    np.testing.assert_allclose(t, np.arange(back.n_frames) / 60, atol=1e-4)   # 8 frames at 30 fps = 16 rows
    np.testing.assert_allclose(back.weights[:, back.names.index("JawOpen")],
                               np.interp(t, result.times, result.weights[:, 0]), atol=1e-6)
    yaw = head_ypr_to_livelink(result.head_ypr())[:, 0]
    np.testing.assert_allclose(back.head_ypr[:, 0], np.interp(t, result.times, yaw), atol=1e-6)
    assert bpy.ops.facecap.export_livelink(filepath=str(path), rate="CUSTOM", custom_fps=30) == {"FINISHED"}
    back = read_livelink_csv(path)
    np.testing.assert_allclose(back.times - back.times[0], result.times, atol=1e-4)
    np.testing.assert_allclose(back.weights[:, back.names.index("JawOpen")], result.weights[:, 0], atol=1e-6)


def test_driven_shape_key_is_reported_and_skipped_when_baking():
    """A driver sets eyeBlink_L: a keyframe on it would have no effect, so it is not keyed, it is
    listed, and its driver is left alone (issue 18)."""
    from facecap_addon import compat

    scene = _scene(24)
    names = ["jawOpen", "eyeBlink_L", "mouthSmile_L"]
    obj = _small_rig(names, "Driven")
    fc = obj.data.shape_keys.key_blocks["eyeBlink_L"].driver_add("value")
    fc.driver.expression = "0.5"
    out = bake.bake_result(scene, obj, names, _take_result(), "driven")
    paths = {c.data_path for c in compat.iter_fcurves(out["action"])}
    assert out["skipped_driven"] == ["eyeBlink_L"]
    assert keyframes.shape_key_path("eyeBlink_L") not in paths
    assert keyframes.shape_key_path("jawOpen") in paths and keyframes.shape_key_path("mouthSmile_L") in paths
    assert len(obj.data.shape_keys.animation_data.drivers) == 1          # the driver untouched
    assert "eyeBlink_L" in bake.driven_warning(obj, out["skipped_driven"])[0]


def test_take_with_nothing_solved_creates_no_action():
    from solver.errors import FacecapError

    scene = _scene(24)
    names = ["jawOpen", "eyeBlink_L", "mouthSmile_L"]
    obj = _small_rig(names, "Empty")
    before = set(bpy.data.actions.keys())
    with pytest.raises(FacecapError, match="nothing to bake"):
        bake.bake_result(scene, obj, names, _take_result(n=4, lost=range(4)), "empty")
    assert set(bpy.data.actions.keys()) == before


def test_export_never_replaces_a_file_the_scene_reads(tmp_path):
    """Exporting the Live Link CSV over the clip's own video (named .csv here, as a mistyped path
    might be) or over the saved .blend is refused; the files stay byte-identical (issue 18)."""
    from facecap_addon import scene_io
    from tests.addon.test_addon_helpers import make_video

    scene = _scene(24)
    names = ["jawOpen", "eyeBlink_L", "mouthSmile_L"]
    obj = _small_rig(names, "Face")
    scene.facecap.rig_object = obj
    bake.bake_result(scene, obj, names, _take_result(), "solved")
    video = make_video(tmp_path / "take.mp4", 6)
    link = tmp_path / "take.csv"
    link.symlink_to(video)                       # another spelling of the clip's file
    scene_io.load_clip(str(video), scene)
    before = video.read_bytes()
    with pytest.raises(RuntimeError, match="is also an input"):    # the operator's ERROR report
        bpy.ops.facecap.export_livelink(filepath=str(link))
    assert video.read_bytes() == before
    assert bpy.ops.facecap.export_livelink(filepath=str(tmp_path / "ok.csv")) == {"FINISHED"}
