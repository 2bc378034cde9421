"""The headless batch CLI end to end on a tiny case (bpy module in a subprocess)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import FPS, ROOT, make_landmarks, make_rig, make_video  # noqa: E402

T = 8


def _run(*args, script=False, cwd=None):
    cmd = [sys.executable, str(ROOT / "facecap_addon" / "batch.py"), "--", *args] if script \
        else [sys.executable, "-m", "facecap_addon.batch", *args]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd or ROOT, env=env, timeout=300)


def _landmark_file(path, pts):
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    write_landmarks_csv(path, LandmarkTrack(np.arange(len(pts)), np.arange(len(pts)) / FPS, pts, 160, 120))
    return path


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A .blend with two rigs, two takes (videos + landmark files)."""
    from facecap_addon import rig_io

    tmp = tmp_path_factory.mktemp("batch")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig_a, rig_b = make_rig(seed=0), make_rig(seed=5)
    rig_io.object_from_rig(rig_a, "FaceA")
    rig_io.object_from_rig(rig_b, "FaceB")
    bpy.context.scene.render.fps = 24
    blend = tmp / "rigs.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    takes = []
    for k, name in enumerate(["a", "b"]):
        _w, pts, _cam = make_landmarks(rig_a, T, seed=k + 1)
        takes.append((make_video(tmp / f"{name}.mp4", T), _landmark_file(tmp / f"{name}.csv", pts)))
    return dict(tmp=tmp, blend=blend, takes=takes)


def test_two_takes_two_rigs(case):
    out = case["tmp"] / "result.blend"
    (va, la), (vb, lb) = case["takes"]
    r = _run("--blend", str(case["blend"]), "--video", str(va), str(vb), "--landmarks", str(la), str(lb),
             "--rig-object", "FaceA", "FaceB", "--out", str(out))
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("facecap: ")]
    assert any("solving" in ln for ln in lines) and any("wrote" in ln for ln in lines)
    assert sum("baked" in ln for ln in lines) == 4
    # no --prior: the bundled default prior, said once per rig (the batch never solves without one silently)
    assert sum("prior: facecap default (Live Link Face ROM takes, MIT)" in ln for ln in lines) == 2
    assert out.exists() and not list(out.parent.glob(".*.tmp.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(out))
    from facecap_addon import keyframes

    names = {a.name for a in bpy.data.actions}
    assert {"a_FaceA", "a_FaceB", "b_FaceA", "b_FaceB"} <= names
    curves = keyframes.read_shape_key_curves(bpy.data.actions["b_FaceB"])
    frames, values = curves["jawOpen"]
    np.testing.assert_allclose(frames, 1 + np.arange(T) / FPS * 24, atol=1e-4)   # true time, 24 fps
    assert np.isfinite(values).all()
    key_a = bpy.data.objects["FaceA"].data.shape_keys
    assert key_a.animation_data.action.name == "b_FaceA"               # last take assigned
    assert bpy.data.actions["a_FaceA"].use_fake_user                    # earlier take kept
    assert len(bpy.data.movieclips) == 2


def test_a_rest_take_is_every_takes_rest(case):
    out = case["tmp"] / "rest.blend"
    (va, la), (vb, lb) = case["takes"]
    r = _run("--blend", str(case["blend"]), "--video", str(va), str(vb), "--landmarks", str(la), str(lb),
             "--rig-object", "FaceA", "--rest-take", str(la), "--rest-frames", "0-3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("facecap: ")]
    assert sum(f"rest take {la}: {T} frames" in ln for ln in lines) == 1          # read once
    assert sum(f"the rest take {la} (marked frames)" in ln for ln in lines) == 2, lines
    assert out.exists()


def _obj_set(tmp_path):
    """The test rig as an OBJ-set folder and its landmark-vertex JSON."""
    rig = make_rig(seed=0)
    folder = tmp_path / "objset"
    (folder / "expressions").mkdir(parents=True)

    def write_obj(path, verts):
        faces = rig.faces()
        text = "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in verts)
        text += "".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in faces)
        path.write_text(text)
    write_obj(folder / "neutral.obj", rig.neutral)
    for j, name in enumerate(rig.names):
        write_obj(folder / "expressions" / f"{name}.obj", rig.neutral + rig.deltas[j])
    lmv = tmp_path / "lmv.json"
    lmv.write_text(json.dumps({"idx_to_landmark_verts": list(range(68))}))
    return rig, folder, lmv


def test_no_prior_is_explicit_and_said(case, tmp_path):
    (va, la), _ = case["takes"]
    r = _run("--blend", str(case["blend"]), "--video", str(va), "--landmarks", str(la), "--rig-object", "FaceA",
             "--no-prior", "--out", str(tmp_path / "np.blend"))
    assert r.returncode == 0, r.stderr
    assert "facecap: FaceA: prior: none (--no-prior)" in r.stdout


def test_script_mode_import_rig(case, tmp_path):
    """``blender -b -P batch.py -- …`` style (script path, args after --) with --import-rig."""
    rig, folder, lmv = _obj_set(tmp_path)
    (va, la), _ = case["takes"]
    out = tmp_path / "imported.blend"
    r = _run("--import-rig", str(folder), "--landmark-vertices", str(lmv), "--video", str(va),
             "--landmarks", str(la), "--match-scene", "--out", str(out), script=True,
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    obj = bpy.data.objects["objset"]
    assert len(obj.data.shape_keys.key_blocks) == 1 + len(rig.names)
    assert bpy.context.scene.render.fps == 30                           # --match-scene
    action = obj.data.shape_keys.animation_data.action
    assert action.name == "a"


def test_new_scene_takes_the_video_rate_and_an_image_folder_is_a_video(case, tmp_path):
    """No --blend: the new scene takes the first take's frame rate and range (no --match-scene
    needed); --video may be a folder of numbered images, as the help says."""
    import cv2

    _rig, folder, lmv = _obj_set(tmp_path)
    frames = tmp_path / "frames"
    frames.mkdir()
    cap = cv2.VideoCapture(str(case["takes"][0][0]))
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        cv2.imwrite(str(frames / f"frame_{n:04d}.png"), img)
        n += 1
    assert n == T
    out = tmp_path / "folder.blend"
    r = _run("--import-rig", str(folder), "--landmark-vertices", str(lmv), "--video", str(frames),
             "--landmarks", str(case["takes"][0][1]), "--out", str(out))
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert scene.render.fps == 30 and scene.frame_end - scene.frame_start + 1 == T   # image folders: 30 fps
    clip = bpy.data.movieclips[0]
    assert clip.source == "SEQUENCE" and clip.frame_duration == T
    from facecap_addon import keyframes

    frames_keyed, _ = next(iter(keyframes.read_shape_key_curves(bpy.data.actions["frames"]).values()))
    np.testing.assert_allclose(frames_keyed, 1 + np.arange(T), atol=1e-4)          # one key per frame


@pytest.mark.parametrize("args, message", [
    (["--rig-object", "Nope"], "no object named 'Nope'"),
    (["--rig-object", "FaceA", "--prior", "/nonexistent/prior.npz"], "prior.npz"),
    (["--rig-object", "FaceA", "--landmarks"], "expected at least one argument"),
    (["--rig-object", "FaceA", "--neutral-frames", "0-x"], "--neutral-frames: '0-x' is not a frame number"),
    (["--rig-object", "FaceA", "--rest-frames", "0-3"], "--rest-frames marks the rest take's frames"),
    (["--rig-object", "FaceA", "--rest-take", "/nonexistent/rest.csv"], "rest.csv: rest take not found"),
    (["--rig-object", "FaceA", "--rest-take", "REST", "--neutral-frames", "0"], "give one of them"),
    (["--rig-object", "FaceA", "--rest-take", "REST", "--rest-frames", "0-x"], "--rest-frames: '0-x' is not"),
])
def test_bad_input_exits_nonzero_with_one_line(case, args, message):
    out = case["tmp"] / "bad.blend"
    (va, la), _ = case["takes"]
    extra = [] if "--landmarks" in args else ["--landmarks", str(la)]
    args = [str(la) if a == "REST" else a for a in args]
    r = _run("--blend", str(case["blend"]), "--video", str(va), *extra, *args, "--out", str(out))
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_unreadable_video(case, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"garbage")
    r = _run("--blend", str(case["blend"]), "--video", str(bad), "--rig-object", "FaceA",
             "--out", str(tmp_path / "x.blend"))
    assert r.returncode == 2 and "broken.mp4" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_ict_facekit_real_video(tmp_path):
    """The documented real-data command: ICT-FaceKit OBJ set + single_face.mp4, dlib detection."""
    pytest.importorskip("dlib")
    from tests.conftest import shared_path

    rig = shared_path("rigs", "ict_facekit")
    video = shared_path("videos", "single_face.mp4")
    out = tmp_path / "ict_take.blend"
    r = _run("--import-rig", str(rig), "--landmark-vertices", str(rig / "vertex_indices.json"),
             "--video", str(video), "--head-pose", "object", "--match-scene", "--out", str(out))
    assert r.returncode == 0, r.stderr
    baked = [ln for ln in r.stdout.splitlines() if "baked" in ln]
    assert baked and "72 frames" in baked[0] and "0 lost" in baked[0]
    err = float(baked[0].split("mean reprojection ")[1].split(" px")[0])
    assert err < 4.0, baked[0]
    bpy.ops.wm.open_mainfile(filepath=str(out))
    from facecap_addon import keyframes

    curves = keyframes.read_shape_key_curves(bpy.data.actions["single_face"])
    assert len(curves) == 53 and all(len(f) == 72 for f, _v in curves.values())
    assert "single_face_head" in bpy.data.actions
    # gaze (on by default): iris tracks in the clip, the Live Link eye channels on the Action
    from facecap_addon import scene_io

    eyes = scene_io.read_iris_tracks(bpy.data.movieclips[0], 72)
    assert eyes is not None and np.isfinite(eyes[:, :, 0]).mean() > 0.9
    yaw = [fc for fc in keyframes.iter_fcurves(bpy.data.actions["single_face"]) if fc.data_path == '["LeftEyeYaw"]']
    assert yaw and np.ptp(keyframes.fcurve_keys(yaw[0])[1]) > 0


def test_camera_file_passes_through(case, tmp_path):
    """``--camera`` intrinsics (calibrated at twice the video size) are rescaled and used."""
    from solver.geometry.camera import Camera

    Camera(400.0, 400.0, 159.5, 119.5, 320, 240).save(tmp_path / "cam.json")
    (va, la), _ = case["takes"]
    out = tmp_path / "cam.blend"
    r = _run("--blend", str(case["blend"]), "--video", str(va), "--landmarks", str(la),
             "--rig-object", "FaceA", "--camera", str(tmp_path / "cam.json"), "--head-pose", "camera",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    cam = next(o for o in bpy.data.objects if o.get("facecap_camera"))   # the dedicated FaceCap camera:
    assert bpy.context.scene.camera is not cam                            # a user's scene keeps its own
    assert cam.data.lens == pytest.approx(200.0 * 36.0 / 160.0, rel=1e-6)
    assert cam.animation_data.action.name == "a_camera"


@pytest.fixture(scope="module")
def performer_case(tmp_path_factory):
    """A .blend with the face rig of tests/solver/actor/test_actor_video.py; a 90-frame take of someone else."""
    import cv2

    from facecap_addon import rig_io
    from tests.solver.actor.test_actor_video import face_rig, performer, take

    tmp = tmp_path_factory.mktemp("batch_actor")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = face_rig()
    rig_io.object_from_rig(rig, "Face")
    blend = tmp / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    perf, _ = performer(rig, mean_cm=0.4)
    pts, t, _ = take(perf, n=90)
    video = tmp / "p.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (640, 480))
    for i in range(len(pts)):
        writer.write(np.full((480, 640, 3), 40 + i, np.uint8))
    writer.release()
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    write_landmarks_csv(tmp / "p.csv", LandmarkTrack(np.arange(len(pts)), t, pts, 640, 480))
    return dict(tmp=tmp, blend=blend, video=video, landmarks=tmp / "p.csv", rig=rig)


def test_fit_actor_bakes_onto_a_new_actor_copy(performer_case):
    c = performer_case
    out = c["tmp"] / "actor.blend"
    r = _run("--blend", str(c["blend"]), "--video", str(c["video"]), "--landmarks", str(c["landmarks"]),
             "--rig-object", "Face", "--jaw-mode", "fixed", "--fit-actor", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "actor object 'Face p Actor'" in r.stdout, r.stdout
    bpy.ops.wm.open_mainfile(filepath=str(out))
    from facecap_addon import rig_io

    face, actor = bpy.data.objects["Face"], bpy.data.objects["Face p Actor"]
    assert face.data.shape_keys.animation_data is None or face.data.shape_keys.animation_data.action is None
    assert actor.data.shape_keys.animation_data.action.name == "p"
    lm = c["rig"].landmark_vertices
    generic = rig_io.rig_from_object(face)
    fitted = rig_io.rig_from_object(actor)
    np.testing.assert_allclose(generic.neutral, c["rig"].neutral, atol=1e-4)     # the rig untouched
    assert np.linalg.norm(fitted.neutral[lm] - generic.neutral[lm], axis=1).mean() > 0.2


def test_fit_actor_conflicting_flags_is_one_error_line(performer_case):
    c = performer_case
    r = _run("--blend", str(c["blend"]), "--video", str(c["video"]), "--landmarks", str(c["landmarks"]),
             "--rig-object", "Face", "--fit-actor", "--actor-calibration", "online",
             "--out", str(c["tmp"] / "x.blend"))
    assert r.returncode == 2 and "cannot go with --actor-calibration online" in r.stderr, r.stderr
    assert not (c["tmp"] / "x.blend").exists()


def test_frame_range_scene_frames_reduction_and_controls(case):
    """Issue 17: ``--start/--end`` solve part of the take at its true times, ``--keys-on-scene-frames``
    keys whole 24 fps scene frames, ``--reduce-keys`` drops keys, ``--controls`` keys the control
    properties; a range outside the take is one error line."""
    out = case["tmp"] / "range.blend"
    (va, la), _ = case["takes"]
    r = _run("--blend", str(case["blend"]), "--video", str(va), "--landmarks", str(la), "--rig-object",
             "FaceA", "--start", "2", "--end", "6", "--keys-on-scene-frames", "--reduce-keys", "0.001",
             "--controls", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "baked 5 frames" in r.stdout
    bpy.ops.wm.open_mainfile(filepath=str(out))
    from facecap_addon import keyframes

    frames, values = keyframes.read_shape_key_curves(bpy.data.actions["a"])["jawOpen"]
    true_frames = 1 + np.arange(2, 7) / FPS * 24
    assert np.all(frames == np.round(frames))                          # whole scene frames
    assert frames[0] >= np.ceil(true_frames[0]) and frames[-1] <= np.floor(true_frames[-1])
    ctrl = bpy.data.objects["FaceCap Controls"]
    props = keyframes.read_fcurves(ctrl.animation_data.action, ctrl)[1]
    assert "jawOpen" in props and "eyeBlinkLeft" in props            # eyeBlink_L in ARKit spelling
    r = _run("--blend", str(case["blend"]), "--video", str(va), "--landmarks", str(la), "--rig-object",
             "FaceA", "--start", "50", "--out", str(case["tmp"] / "bad.blend"))
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "outside the take (frames 0–7)" in err[0], r.stderr


def test_frame_range_detects_only_those_frames(case):
    """Without landmark files the batch detects only the frames of ``--start/--end``."""
    (va, _la), _ = case["takes"]
    r = _run("--blend", str(case["blend"]), "--video", str(va), "--rig-object", "FaceA", "--start", "2",
             "--end", "4", "--no-clips", "--out", str(case["tmp"] / "range_detect.blend"))
    assert r.returncode == 0, r.stderr
    assert f"{va.name}: 3 frames, face found on 0" in r.stdout       # a gradient video: no face
