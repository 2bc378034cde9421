"""Retargeting in Blender (bpy module): a take from an ICT-named rig, a mapping JSON or a Live Link
Face CSV onto the sample head and onto a rig with split/merged shapes; mapping JSON and presets;
the batch's --apply-to / --apply-mapping / --export-llf end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import FPS, ROOT, addon, make_landmarks, make_rig, make_video  # noqa: E402,F401

from facecap_addon import keyframes, livelink_io, panels_retarget, retarget_io, rig_io, scene_io  # noqa: E402
from solver.retarget.livelink import LIVELINK_SHAPES, read_livelink_csv, write_livelink_csv  # noqa: E402
from solver.retarget.mapping import Mapping, load_mapping  # noqa: E402
from solver.names import ARKIT_NAMES  # noqa: E402
from solver.rig import Rig  # noqa: E402

ICT_NAMES = load_mapping("ict").targets
T = 20
DIRECTIONS = {"jawLeft", "jawRight", "mouthLeft", "mouthRight"}


@pytest.fixture(scope="module")
def sample_rig():
    from sample_scenes.sample_rig import make_sample_rig

    return make_sample_rig()


def _mesh(names, name, seed=0, n_vertices=16):
    rng = np.random.default_rng(seed)
    rig = Rig(rng.normal(size=(n_vertices, 3)), rng.normal(size=(len(names), n_vertices, 3)) * 0.1, list(names))
    return rig_io.object_from_rig(rig, name)


def _curves(action, obj):
    return keyframes.read_shape_key_curves(action, obj.data.shape_keys)


def _snapshot(action):
    return {(fc.data_path, fc.array_index): keyframes.fcurve_keys(fc) for fc in keyframes.iter_fcurves(action)}


def _ict_sources(arkit: str) -> list[str]:
    """ICT-FaceKit shapes that carry an ARKit channel (written out independently of solver.names)."""
    if arkit in ("browInnerUp", "cheekPuff"):
        return [f"{arkit}_L", f"{arkit}_R"]
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if arkit.endswith(side) and arkit not in DIRECTIONS:
            return [arkit[:-len(side)] + suffix]
    return [arkit] if arkit in ICT_NAMES else []


def _ease(x):
    x = np.clip(x, 0, 1)
    return x * x * (3 - 2 * x)


def _set(obj, key, **fields):
    row = next(m for m in obj.facecap.mapping if m.key_name == key)
    for f, v in fields.items():
        setattr(row, f, v)
    return row


@pytest.fixture
def scene3(sample_rig):
    """An ICT-named source rig with a take Action, the sample head and a "toon" rig with split and
    merged shapes, their rules set."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    src = _mesh(ICT_NAMES, "ICT")
    rng = np.random.default_rng(7)
    weights = rng.uniform(0, 1.2, (T, len(ICT_NAMES)))
    frames = 1 + np.arange(T) * 1.25
    head_yaw = np.linspace(-0.2, 0.2, T)
    action = keyframes.bake_shape_keys(src.data.shape_keys, ICT_NAMES, weights, frames, "perf",
                                       channels={"HeadYaw": head_yaw})
    scene.facecap.rig_object = src
    head = rig_io.object_from_rig(sample_rig, "Head")
    scene_io.refresh_mapping(head)
    _set(head, "jawOpen", gain=1.5, offset=-0.1)
    _set(head, "eyeBlinkLeft", clamp=False)
    head.data.shape_keys.key_blocks["eyeWideLeft"].slider_max = 0.5
    toon = _mesh(["Smile", "Blink_L", "browInnerUp_L", "browInnerUp_R", "Jaw", "MouthWide", "Pow", "Unused"],
                 "Toon", seed=2)
    scene_io.refresh_mapping(toon)
    _set(toon, "Smile", sources="mouthSmile_L, mouthSmile_R", combine="MAX")
    _set(toon, "Blink_L", solver_name="eyeBlinkLeft")
    _set(toon, "Jaw", sources="jawOpen", gain=2.0, curve="EASE")
    toon.data.shape_keys.key_blocks["Jaw"].slider_max = 1.5
    _set(toon, "MouthWide", sources="mouthStretch_L,mouthStretch_R", combine="SUM", offset=0.1)
    kb = toon.data.shape_keys.key_blocks["MouthWide"]
    kb.slider_min, kb.slider_max = -0.5, 0.8
    _set(toon, "Pow", sources="jawOpen", curve="POWER", power=3.0, gain=1.2, clamp=False)
    col = {n: weights[:, i].astype(np.float32).astype(np.float64) for i, n in enumerate(ICT_NAMES)}
    bpy.context.view_layer.update()                # new objects join the view layer (selection works)
    return dict(scene=scene, src=src, action=action, head=head, toon=toon, col=col, frames=frames,
                head_yaw=head_yaw)


def _expected_head(c, head):
    out = {}
    for name in ARKIT_NAMES:
        srcs = _ict_sources(name)
        if not srcs:
            continue
        x = np.mean([c[s] for s in srcs], axis=0)
        gain, offset = (1.5, -0.1) if name == "jawOpen" else (1.0, 0.0)
        kb = head.data.shape_keys.key_blocks[name]
        v = gain * x + offset
        out[name] = v if name == "eyeBlinkLeft" else np.clip(v, kb.slider_min, kb.slider_max)
    return out


def _expected_toon(c):
    return {"Smile": np.clip(np.maximum(c["mouthSmile_L"], c["mouthSmile_R"]), 0, 1),
            "Blink_L": np.clip(c["eyeBlink_L"], 0, 1),
            "browInnerUp_L": np.clip(c["browInnerUp_L"], 0, 1),
            "browInnerUp_R": np.clip(c["browInnerUp_R"], 0, 1),
            "Jaw": np.clip(2.0 * _ease(c["jawOpen"]), 0, 1.5),
            "MouthWide": np.clip(c["mouthStretch_L"] + c["mouthStretch_R"] + 0.1, -0.5, 0.8),
            "Pow": 1.2 * np.clip(c["jawOpen"], 0, 1) ** 3}


def test_retarget_action_onto_two_rigs(scene3):
    s3 = scene3
    before = _snapshot(s3["action"])
    for o in bpy.context.view_layer.objects:
        o.select_set(o.name in ("Head", "Toon", "ICT"))                # the source rig is skipped
    assert bpy.ops.facecap.retarget.poll()
    assert bpy.ops.facecap.retarget() == {"FINISHED"}
    after = _snapshot(s3["action"])
    assert after.keys() == before.keys()
    for k in before:                                                   # the source Action is untouched
        np.testing.assert_array_equal(after[k][0], before[k][0])
        np.testing.assert_array_equal(after[k][1], before[k][1])
    assert s3["src"].data.shape_keys.animation_data.action == s3["action"]

    head, toon = s3["head"], s3["toon"]
    head_act = head.data.shape_keys.animation_data.action
    assert head_act.name == "perf_Head"
    curves = _curves(head_act, head)
    expected = _expected_head(s3["col"], head)
    assert set(curves) == set(expected) and "tongueOut" not in curves
    for name, values in expected.items():
        np.testing.assert_allclose(curves[name][0], s3["frames"], atol=1e-5)
        np.testing.assert_allclose(curves[name][1], values, atol=1e-6, err_msg=name)
    assert curves["eyeBlinkLeft"][1].max() > 1.0 and curves["eyeWideLeft"][1].max() == pytest.approx(0.5)
    _, props = keyframes.read_fcurves(head_act, head.data.shape_keys)
    np.testing.assert_allclose(keyframes.fcurve_keys(props["HeadYaw"])[1], s3["head_yaw"], atol=1e-6)
    assert "nothing drives tongueOut" in head.facecap.retarget_report

    toon_act = toon.data.shape_keys.animation_data.action
    curves = _curves(toon_act, toon)
    expected = _expected_toon(s3["col"])
    assert set(curves) == set(expected)                                # "Unused" is not keyed
    for name, values in expected.items():
        np.testing.assert_allclose(curves[name][1], values, atol=1e-6, err_msg=name)
    assert expected["MouthWide"].min() < expected["MouthWide"].max() <= 0.8
    assert "nothing drives Unused" in toon.facecap.retarget_report

    bpy.ops.facecap.retarget()                                         # again: new Actions, never over
    assert head.data.shape_keys.animation_data.action.name == "perf_Head.001"
    assert bpy.data.actions["perf_Head"].use_fake_user

    calls = []
    from tests.addon.test_addon_ui import FakeLayout

    panels_retarget.draw_retarget(FakeLayout(calls), bpy.context)
    labels = [c[2].get("text", "") for c in calls if c[0] == "label"]
    assert any("nothing drives Unused" in t for t in labels)           # the panel line


def test_retarget_reports_and_changes_nothing_when_a_target_matches_nothing(scene3):
    _mesh(["Foo", "Bar"], "Alien")
    bpy.context.view_layer.update()
    n = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match="Alien: no source channel drives any target") as info:
        bpy.ops.facecap.retarget(targets="Toon, Alien")
    assert "internal error" not in str(info.value)
    assert len(bpy.data.actions) == n and scene3["toon"].data.shape_keys.animation_data is None
    for o in bpy.context.view_layer.objects:
        o.select_set(o.name == "ICT")
    with pytest.raises(RuntimeError, match="no target: select the meshes"):   # only the source is selected
        bpy.ops.facecap.retarget()
    scene3["src"].data.shape_keys.animation_data.action = None
    assert not bpy.ops.facecap.retarget.poll()                          # no take to retarget


def test_mapping_json_round_trip_and_presets(scene3, tmp_path):
    toon, head = scene3["toon"], scene3["head"]
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = toon
    path = tmp_path / "toon.json"
    assert bpy.ops.facecap.save_mapping(filepath=str(path)) == {"FINISHED"}
    data = json.loads(path.read_text())
    assert data["format"] == "facecap-shape-mapping" and data["name"] == "Toon"
    assert data["rules"]["Smile"] == {"sources": ["mouthSmile_L", "mouthSmile_R"], "combine": "max", "range": [0, 1]}
    assert data["rules"]["Jaw"] == {"sources": ["jawOpen"], "gain": 2.0, "curve": "ease", "range": [0, 1.5]}
    assert data["rules"]["Pow"]["curve"] == 3.0 and data["rules"]["Pow"]["range"] is None
    assert data["rules"]["Blink_L"]["sources"] == ["eyeBlinkLeft"]
    saved = Mapping.load(path)

    scene_io.refresh_mapping(toon, keep_user_edits=False)                # forget every rule …
    toon.data.shape_keys.key_blocks["Jaw"].slider_max = 1.0
    assert retarget_io.mapping_from_object(toon) != saved
    assert bpy.ops.facecap.load_mapping(filepath=str(path)) == {"FINISHED"}
    restored = retarget_io.mapping_from_object(toon)                   # … and get them back from the JSON
    assert restored == saved
    assert toon.data.shape_keys.key_blocks["Jaw"].slider_max == pytest.approx(1.5)
    assert _set(toon, "Blink_L").sources == "eyeBlinkLeft"             # solver name reset; source kept

    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facecap.apply_mapping_preset(preset="ict-facekit", only_listed=True) == {"FINISHED"}
    jaw = _set(head, "jawOpen")
    assert (jaw.gain, jaw.offset, jaw.clamp) == (1.0, 0.0, True)        # preset rules: the defaults
    assert not _set(head, "tongueOut").include and _set(head, "browInnerUp").include
    assert head.data.shape_keys.key_blocks["eyeWideLeft"].slider_max == pytest.approx(0.5)  # implicit range
    with pytest.raises(RuntimeError, match="not a facecap shape mapping"):
        bad = tmp_path / "bad.json"
        bad.write_text('{"format": "something else"}')
        bpy.ops.facecap.load_mapping(filepath=str(bad))


def test_retarget_a_live_link_csv_file(scene3, tmp_path):
    scene, head = scene3["scene"], scene3["head"]
    scene.frame_start = 5
    rng = np.random.default_rng(1)
    w = rng.uniform(0, 1.2, (9, 52))
    times = 100.0 + np.arange(9) / 60.0
    path = tmp_path / "llf.csv"
    write_livelink_csv(path, LIVELINK_SHAPES, w, times, None, rng.uniform(-0.2, 0.2, (9, 6)))
    take = read_livelink_csv(path)
    scene.facecap.retarget_source = "FILE"
    scene.facecap.retarget_file = str(path)
    assert bpy.ops.facecap.retarget(targets="Head") == {"FINISHED"}
    act = head.data.shape_keys.animation_data.action
    assert act.name == "llf_Head" and scene3["action"].name == "perf"
    curves = _curves(act, head)
    np.testing.assert_allclose(curves["mouthSmileLeft"][0], 5 + (times - times[0]) * 24, atol=1e-4)
    np.testing.assert_allclose(curves["mouthSmileLeft"][1],
                               np.clip(take.weights[:, take.names.index("MouthSmileLeft")], 0, 1), atol=1e-6)
    out = tmp_path / "back.csv"                                        # and it exports as the same take
    livelink_io.export_livelink_csv(act, out, head, scene)
    back = read_livelink_csv(out)
    np.testing.assert_allclose(back.times, take.times, atol=1e-3)
    np.testing.assert_allclose(back.eye_ypr, take.eye_ypr, atol=1e-6)


@pytest.mark.slow
def test_retarget_from_the_real_ict_rig(sample_rig):
    from tests.conftest import shared_path

    folder = shared_path("rigs", "ict_facekit")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ict = rig_io.import_obj_set(folder)
    head = rig_io.object_from_rig(sample_rig, "Head")
    names = rig_io.shape_key_names(ict)
    rng = np.random.default_rng(4)
    w = rng.uniform(0, 1, (30, len(names)))
    action = keyframes.bake_shape_keys(ict.data.shape_keys, names, w, np.arange(30) + 1.0, "ict_take")
    take = livelink_io.take_from_action(action, ict)
    (out,) = retarget_io.retarget_onto(take, [head])
    curves = _curves(out.action, head)
    c = {n: w[:, i] for i, n in enumerate(names)}
    np.testing.assert_allclose(curves["eyeBlinkLeft"][1], c["eyeBlink_L"], atol=1e-6)
    np.testing.assert_allclose(curves["browInnerUp"][1], (c["browInnerUp_L"] + c["browInnerUp_R"]) / 2, atol=1e-6)
    assert out.report.undriven_targets == ["tongueOut"]


# ------------------------------------------------------------------------------------- batch
def _run(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "facecap_addon.batch", *args], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)


@pytest.fixture(scope="module")
def batch_case(tmp_path_factory):
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    tmp = tmp_path_factory.mktemp("batch_retarget")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = make_rig(seed=0)
    rig_io.object_from_rig(rig, "FaceA")
    _mesh(["jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "browInnerUp", "tongueOut"], "Head", 1)
    _mesh(["Jaw", "browInnerUp_L", "browInnerUp_R"], "Toon", 2)
    bpy.context.scene.render.fps = 24
    blend = tmp / "rigs.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    _w, pts, _cam = make_landmarks(rig, 8, seed=1)
    lm = tmp / "a.csv"
    write_landmarks_csv(lm, LandmarkTrack(np.arange(8), np.arange(8) / FPS, pts, 160, 120))
    Mapping(targets=["Jaw"], rules={"Jaw": {"sources": ["jawOpen"], "gain": 0.5}}, name="toon").save(tmp / "toon.json")
    return dict(tmp=tmp, blend=blend, video=make_video(tmp / "a.mp4", 8), landmarks=lm)


def test_batch_apply_to_and_export_llf(batch_case):
    c = batch_case
    out, llf = c["tmp"] / "out.blend", c["tmp"] / "llf"
    r = _run("--blend", str(c["blend"]), "--video", str(c["video"]), "--landmarks", str(c["landmarks"]),
             "--rig-object", "FaceA", "--apply-to", "Head", "Toon", "--apply-mapping", "arkit52",
             str(c["tmp"] / "toon.json"), "--export-llf", str(llf), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "retargeted: Head" in r.stdout and "nothing drives tongueOut" in r.stdout
    csv = llf / "a_FaceA.csv"
    assert csv.exists() and not list(llf.glob("*.tmp"))
    bpy.ops.wm.open_mainfile(filepath=str(out))
    face, head, toon = (bpy.data.objects[n] for n in ("FaceA", "Head", "Toon"))
    solved = face.data.shape_keys.animation_data.action
    assert solved.name == "a" and solved[livelink_io.SOLVED_TAG]
    src = _curves(solved, face)
    got = _curves(head.data.shape_keys.animation_data.action, head)
    assert head.data.shape_keys.animation_data.action.name == "a_Head"
    pairs = [("jawOpen", "jawOpen"), ("eyeBlinkLeft", "eyeBlink_L"), ("browInnerUp", "browInnerUp")]
    for target, source in pairs:
        np.testing.assert_array_equal(got[target][0], src[source][0])
        np.testing.assert_allclose(got[target][1], np.clip(src[source][1], 0, 1), atol=1e-6)
    toon_curves = _curves(toon.data.shape_keys.animation_data.action, toon)
    np.testing.assert_allclose(toon_curves["Jaw"][1], np.clip(0.5 * src["jawOpen"][1], 0, 1), atol=1e-6)
    np.testing.assert_allclose(toon_curves["browInnerUp_R"][1], np.clip(src["browInnerUp"][1], 0, 1), atol=1e-6)
    back = read_livelink_csv(csv)                                      # rows at the app's 60/s, true times
    times = (src["jawOpen"][0] - 1) / 24
    assert len(times) == 8 and back.n_frames == 16                    # 8 frames at 30 fps last 8/30 s
    np.testing.assert_allclose(back.times, np.arange(16) / 60, atol=1e-3)
    np.testing.assert_allclose(back.weights[:, back.names.index("JawOpen")],
                               np.interp(back.times, times, src["jawOpen"][1]), atol=1e-6)
    assert np.abs(back.head_ypr).max() > 0                              # the solved head pose


@pytest.mark.parametrize("args, message", [
    (["--apply-to", "Nope"], "no mesh with shape keys named 'Nope'"),
    (["--apply-to", "FaceA"], "already solved"),
    (["--apply-to", "Head", "--apply-mapping", "nosuchpreset"], "unknown mapping preset"),
    (["--apply-mapping", "arkit52"], "--apply-mapping needs --apply-to"),
])
def test_batch_bad_retarget_flags_exit_2_with_one_line(batch_case, args, message):
    c = batch_case
    out = c["tmp"] / "bad.blend"
    r = _run("--blend", str(c["blend"]), "--video", str(c["video"]), "--landmarks", str(c["landmarks"]),
             "--rig-object", "FaceA", *args, "--out", str(out))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_every_new_property_has_a_tooltip():
    from facecap_addon.operators import livelink as llf_ops
    from facecap_addon.operators import retarget as rt_ops
    from facecap_addon.properties import FACECAP_PG_rig, FACECAP_PG_scene, FACECAP_PG_shape_map

    for cls in (*llf_ops.CLASSES, *rt_ops.CLASSES):
        assert cls.__doc__ and cls.bl_options >= {"REGISTER"}
        mod, name = cls.bl_idname.split(".")
        for prop in getattr(getattr(bpy.ops, mod), name).get_rna_type().properties:
            if prop.identifier != "rna_type" and not prop.is_hidden:
                assert prop.description, f"{cls.bl_idname}.{prop.identifier} has no tooltip"
        assert "poll" in cls.__dict__ or any("poll" in b.__dict__ for b in cls.__mro__[1:-2])
    changes = {"facecap.import_livelink", "facecap.retarget", "facecap.load_mapping", "facecap.apply_mapping_preset"}
    assert all("UNDO" in c.bl_options for c in (*llf_ops.CLASSES, *rt_ops.CLASSES) if c.bl_idname in changes)
    new = {FACECAP_PG_shape_map: scene_io.RULE_FIELDS, FACECAP_PG_rig: ("retarget_report",),
           FACECAP_PG_scene: ("source_action", "retarget_source", "retarget_file")}
    for cls, fields in new.items():
        for f in fields:
            assert cls.bl_rna.properties[f].description, f"{cls.__name__}.{f} has no tooltip"
    items = bpy.ops.facecap.apply_mapping_preset.get_rna_type().properties["preset"].enum_items
    from solver.retarget.mapping import PRESETS

    assert {i.identifier for i in items} == set(PRESETS)                # every built-in preset offered


def test_retarget_a_facecap_weights_csv_keeps_lost_frames_out(scene3, tmp_path):
    from solver.retarget.livelink import head_ypr_to_livelink, write_weights_csv

    scene, toon = scene3["scene"], scene3["toon"]
    w = np.tile(np.linspace(0.1, 0.9, 6)[:, None], (1, 3))
    w[2] = np.nan                                                      # a lost frame
    head = np.tile([0.1, -0.2, 0.05], (6, 1))
    path = tmp_path / "solve.csv"
    write_weights_csv(path, ["jawOpen", "mouthSmile_L", "browInnerUp_L"], w, np.arange(6) / 30.0, head)
    scene.facecap.retarget_source, scene.facecap.retarget_file = "FILE", str(path)
    assert bpy.ops.facecap.retarget(targets="Toon") == {"FINISHED"}
    act = toon.data.shape_keys.animation_data.action
    assert act[livelink_io.SOLVED_TAG]                                  # a solve's output stays tagged
    curves = _curves(act, toon)
    ok = np.arange(6) != 2
    np.testing.assert_allclose(curves["Jaw"][0], 1 + np.arange(6)[ok] / 30.0 * 24, atol=1e-4)
    np.testing.assert_allclose(curves["Jaw"][1], np.clip(2 * _ease(w[ok, 0]), 0, 1.5), atol=1e-6)
    _, props = keyframes.read_fcurves(act, toon.data.shape_keys)
    np.testing.assert_allclose(keyframes.fcurve_keys(props["HeadYaw"])[1], head_ypr_to_livelink(head)[ok, 0],
                               atol=1e-6)                              # facecap signs → Live Link's
