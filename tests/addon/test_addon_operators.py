"""Add-on operators in headless bpy on a generated rig and a short generated video."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon, FPS, H, SHAPES, W, make_landmarks, make_rig, make_video  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import compat, keyframes, operators, rig_io, scene_io  # noqa: E402

T = 10


@pytest.fixture
def take(tmp_path):
    """Empty scene at 24 fps with the rig, a loaded 30 fps clip and its 68 landmark tracks."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = 24, 1.0, 1
    rig = make_rig()
    obj = rig_io.object_from_rig(rig, "Face")
    weights, pts, cam = make_landmarks(rig, T)
    video = make_video(tmp_path / "take01.mp4", T)
    assert bpy.ops.facecap.load_video(filepath=str(video)) == {"FINISHED"}
    clip = scene.facecap.clip
    scene_io.write_landmark_tracks(clip, np.arange(T), pts)
    scene.facecap.rig_object = obj
    return dict(scene=scene, obj=obj, rig=rig, pts=pts, cam=cam, clip=clip, video=video)


def _solver_reference(take, prior=None, neutral_frames=None, with_result=False):
    """What the solver itself gives on the same landmarks (the add-on must key exactly this): the
    capture session with the scene's settings (a whole take: fixed-interval smoothing) and, without a
    prior file, the bundled default prior."""
    import cv2

    from facecap_addon.settings import capture_settings
    from solver.session import CaptureSession
    from solver.take import TakeSource, build_prior

    rig = rig_io.rig_from_object(take["obj"], solver_names=scene_io.solve_selection(take["obj"])[1])
    _, pts = scene_io.read_landmark_tracks(take["clip"], T)            # what the add-on solves from
    np.testing.assert_allclose(pts, take["pts"], atol=1e-3)
    s = take["scene"].facecap
    settings = capture_settings(s, FPS)
    if prior is None and s.use_prior:
        prior = build_prior(rig, None, settings)
    cv2.setRNGSeed(0)
    source = TakeSource.from_arrays(pts, np.arange(T) / FPS, fps=FPS)
    source.neutral_frames = neutral_frames
    result = CaptureSession(rig, take["cam"], prior, settings).run(source)
    frames = [type("Frame", (), {"weights": w})() for w in result.weights]
    return (frames, result) if with_result else frames


def test_register_panels_and_operators():
    assert hasattr(bpy.types.Scene, "facecap") and hasattr(bpy.types.Object, "facecap")
    assert hasattr(bpy.types, "FACECAP_PT_VIEW3D_video")
    assert hasattr(bpy.types, "FACECAP_PT_CLIP_solve")
    assert bpy.types.FACECAP_PT_VIEW3D_video.bl_category == "FaceCap"


def test_clip_tracks_round_trip(take):
    clip = take["clip"]
    assert tuple(clip.size) == (W, H)
    tracks = scene_io.landmark_tracks(clip)
    assert tracks is not None and tracks[0].markers[0].frame == 1      # clip frame = index + 1
    co = tracks[30].markers.find_frame(3).co
    x, y = take["pts"][2, 30]
    assert co[0] == pytest.approx((x + 0.5) / W, abs=1e-6)
    assert co[1] == pytest.approx(1 - (y + 0.5) / H, abs=1e-6)        # y up from the bottom
    pts = take["pts"].copy()
    pts[4] = np.nan                                                    # a lost frame
    scene_io.write_landmark_tracks(clip, np.arange(T), pts)            # rewrite in place
    frames, back = scene_io.read_landmark_tracks(clip, T)
    assert np.isnan(back[4]).all()
    np.testing.assert_allclose(back[~np.isnan(pts[:, 0, 0])], pts[~np.isnan(pts[:, 0, 0])], atol=1e-3)


def test_solve_bake_keys_equal_solver_weights_at_true_time(take):
    import cv2

    cv2.setRNGSeed(0)
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    key = take["obj"].data.shape_keys
    action = key.animation_data.action
    assert action.name == "take01"                                    # named after the take
    if compat.layered_actions():
        assert key.animation_data.action_slot.name_display == "take01"
    ref, found = _solver_reference(take, with_result=True)
    ref_w = np.array([r.weights for r in ref])
    curves = keyframes.read_shape_key_curves(action, key)
    times = np.arange(T) / FPS
    expected_frames = 1 + times * 24.0                                 # 30 fps video, 24 fps scene
    keys_solved, solver_names = scene_io.solve_selection(take["obj"])
    for j, name in enumerate(keys_solved):
        fr, val = curves[name]
        np.testing.assert_allclose(fr, expected_frames, atol=1e-4)
        np.testing.assert_allclose(val, ref_w[:, j], atol=1e-4)
    assert take["scene"].facecap.last_error_px >= 0
    # the rest it found is told in clip frames (1-based), as Neutral Frames takes them
    from solver.options import parse_frame_list

    assert found.neutral_source not in (None, "marked frames") and len(found.rest_frames)
    told = take["scene"].facecap.status.split("at rest in clip frames ")[1].split(";")[0]
    assert parse_frame_list(told) == sorted(found.rest_frames + 1)
    # clip overlay: the solved landmarks, projected, as locked FaceCapFit tracks over the footage
    _, fit = scene_io.read_landmark_tracks(take["clip"], T, scene_io.FIT_PREFIX)
    assert np.median(np.linalg.norm(fit - take["pts"], axis=2)) < 2.0
    assert scene_io.landmark_tracks(take["clip"], scene_io.FIT_PREFIX)[0].lock


def test_marked_neutral_frames_are_marked_from_the_playhead_and_solved_with(take):
    import cv2

    s, scene = take["scene"].facecap, take["scene"]
    for frame in (take["clip"].frame_start, take["clip"].frame_start + 1, take["clip"].frame_start + 2):
        scene.frame_set(frame)
        assert bpy.ops.facecap.mark_neutral() == {"FINISHED"}
    assert s.neutral_frames == "1-3"                                    # clip frames, 1-based
    scene.frame_set(take["clip"].frame_start + 500)                     # off the clip: refused
    with pytest.raises(RuntimeError, match="outside the clip"):
        bpy.ops.facecap.mark_neutral()
    assert s.neutral_frames == "1-3"
    cv2.setRNGSeed(0)
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    key = take["obj"].data.shape_keys
    curves = keyframes.read_shape_key_curves(key.animation_data.action, key)
    ref_w = np.array([r.weights for r in _solver_reference(take, neutral_frames=[0, 1, 2])])  # video frames
    for j, name in enumerate(scene_io.solve_selection(take["obj"])[0]):
        np.testing.assert_allclose(curves[name][1], ref_w[:, j], atol=1e-4)
    assert "rest from marked frames" in s.status and "at rest in clip frames" not in s.status
    s.neutral_frames = "1-x"
    with pytest.raises(RuntimeError, match="Neutral Frames"):
        bpy.ops.facecap.solve_bake()


def test_a_rest_clip_is_the_takes_rest(take, tmp_path):
    import cv2

    from facecap_addon.settings import capture_settings
    from solver.session import CaptureSession
    from solver.take import TakeSource, build_prior

    s = take["scene"].facecap
    rest = bpy.data.movieclips.load(str(make_video(tmp_path / "rest.mp4", T)))
    rest_pts = take["pts"][[0] * T]                       # the take's first face, held still
    scene_io.write_landmark_tracks(rest, np.arange(T), rest_pts)
    s.rest_clip = rest
    cv2.setRNGSeed(0)
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    assert f"rest from the rest take {rest.name} (" in s.status
    # the keys are the solver's with that rest take
    rig = rig_io.rig_from_object(take["obj"], solver_names=scene_io.solve_selection(take["obj"])[1])
    settings = capture_settings(s, FPS)
    source = TakeSource.from_arrays(take["pts"], np.arange(T) / FPS, fps=FPS)
    source.rest_take = TakeSource.from_arrays(scene_io.read_landmark_tracks(rest, T)[1], np.arange(T) / FPS, fps=FPS)
    cv2.setRNGSeed(0)
    ref = CaptureSession(rig, take["cam"], build_prior(rig, None, settings), settings).run(source)
    key = take["obj"].data.shape_keys
    curves = keyframes.read_shape_key_curves(key.animation_data.action, key)
    for j, name in enumerate(scene_io.solve_selection(take["obj"])[0]):
        np.testing.assert_allclose(curves[name][1], ref.weights[:, j], atol=1e-4)
    s.neutral_frames = "1-2"
    with pytest.raises(RuntimeError, match="Neutral Frames mark this clip's own rest"):
        bpy.ops.facecap.solve_bake()
    s.neutral_frames, s.rest_clip = "", take["clip"]
    with pytest.raises(RuntimeError, match="is the clip being solved"):
        bpy.ops.facecap.solve_bake()


def test_match_scene_asks_then_sets_rate_and_range(take):
    scene = take["scene"]
    assert scene.render.fps == 24                                      # loading did not change it
    assert bpy.ops.facecap.match_scene(set_frame_rate=True, set_frame_range=True) == {"FINISHED"}
    assert scene.render.fps == 30 and scene.render.fps_base == 1.0
    assert (scene.frame_start, scene.frame_end) == (1, T)
    assert scene_io.fps_to_scene(30000 / 1001) == (30, pytest.approx(1.001))


def test_existing_actions_left_untouched(take):
    key = take["obj"].data.shape_keys
    mine = keyframes.bake_shape_keys(key, ["jawOpen"], [[0.1], [0.9]], [1.0, 50.0], "take01")
    before = keyframes.read_shape_key_curves(mine, key)["jawOpen"][1].copy()
    n_actions = len(bpy.data.actions)
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    new = key.animation_data.action
    assert new != mine and new.name.startswith("take01.")
    assert bpy.data.actions.get("take01") == mine and mine.use_fake_user
    np.testing.assert_array_equal(keyframes.read_shape_key_curves(mine)["jawOpen"][1], before)
    assert len(bpy.data.actions) == n_actions + 1


def test_cancelled_solve_leaves_nothing(take):
    obj = take["obj"]
    take["scene"].facecap.head_pose = "OBJECT"
    actions, cameras = len(bpy.data.actions), len(bpy.data.cameras)
    job = operators.make_solve_job(bpy.context)
    job.advance(0.0)                                                  # one step (frame) solved
    assert not job.done and job.progress.done >= 1
    job.cancel()                                                      # what Esc does
    assert len(bpy.data.actions) == actions and len(bpy.data.cameras) == cameras
    assert obj.data.shape_keys.animation_data is None and obj.animation_data is None
    # the same job run to the end does write (so the check above is not vacuous)
    operators.make_solve_job(bpy.context).run()
    assert len(bpy.data.actions) == actions + 2 and obj.animation_data.action is not None


@pytest.mark.parametrize("mode", ["OBJECT", "CAMERA"])
def test_head_pose_overlay_projects_onto_landmarks(take, mode):
    """Keyed head pose (head or camera) + the FaceCap camera with the clip as background put the
    landmark vertices on the tracked points."""
    from bpy_extras.object_utils import world_to_camera_view

    scene = take["scene"]
    scene.facecap.head_pose = mode
    scene.facecap.camera_sets_scene = True          # the render size must be the video's to line up
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    cam = scene.camera
    assert cam is scene.facecap.camera_object and cam.get(scene_io.CAMERA_TAG)
    assert cam is not None and cam.data.background_images[0].clip == take["clip"]
    obj = take["obj"]
    lmv = rig_io.get_landmark_vertices(obj)
    i = 6
    f = 1 + i / FPS * 24
    scene.frame_set(int(f), subframe=f - int(f))
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    co = np.array([ev.matrix_world @ ev.data.vertices[int(v)].co for v in lmv])
    uv = np.array([world_to_camera_view(scene, cam, type(ev.matrix_world.translation)(p))[:2] for p in co])
    px = np.c_[uv[:, 0] * W - 0.5, (1 - uv[:, 1]) * H - 0.5]
    err = np.linalg.norm(px - take["pts"][i], axis=1)
    assert np.median(err) < 3.0, err


def test_bad_input_object_without_shape_keys(take):
    mesh = bpy.data.meshes.new("plain")
    mesh.vertices.add(3)
    plain = bpy.data.objects.new("Plain", mesh)
    take["scene"].collection.objects.link(plain)
    take["scene"].facecap.rig_object = plain
    with pytest.raises(RuntimeError, match="Plain has no shape keys") as info:
        bpy.ops.facecap.solve_bake()
    assert "internal error" not in str(info.value)


def test_bad_input_landmarks_not_assigned(take):
    del take["obj"][rig_io.LANDMARK_PROP]
    with pytest.raises(RuntimeError, match="0/68 landmark vertices assigned: FaceCap ▸ Rig ▸ Load Landmark Vertices"):
        bpy.ops.facecap.solve_bake()
    assert take["obj"].data.shape_keys.animation_data is None


def test_bad_input_unreadable_video(take, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video at all")
    n = len(bpy.data.movieclips)
    with pytest.raises(RuntimeError, match="broken.mp4") as info:
        bpy.ops.facecap.load_video(filepath=str(bad))
    assert "internal error" not in str(info.value)
    assert len(bpy.data.movieclips) == n
    take["video"].unlink()                                             # the clip's file vanished
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.facecap.solve_bake()


def test_mapping_auto_and_override(take):
    obj = take["obj"]
    assert bpy.ops.facecap.refresh_mapping() == {"FINISHED"}
    rows = {m.key_name: m for m in obj.facecap.mapping}
    assert rows["eyeBlink_L"].solver_name == "eyeBlinkLeft"
    assert rows["jawOpen"].solver_name == "jawOpen"
    rows["browInnerUp"].include = False
    rows["mouthSmileLeft"].solver_name = "mySmile"
    bpy.ops.facecap.refresh_mapping()                                   # keeps the user's edits
    keys, names = scene_io.solve_selection(obj)
    assert "browInnerUp" not in keys and names[keys.index("mouthSmileLeft")] == "mySmile"
    rows = {m.key_name: m for m in obj.facecap.mapping}
    rows["eyeBlink_R"].solver_name = "eyeBlinkLeft"                     # duplicate → clear error
    with pytest.raises(RuntimeError, match="several shape keys map"):
        bpy.ops.facecap.solve_bake()
    bpy.ops.facecap.refresh_mapping(reset=True)
    assert len(scene_io.solve_selection(obj)[0]) == len(SHAPES)


def test_guided_landmark_assignment(take):
    obj = take["obj"]
    rig_io.set_landmark_vertices(obj, [-1] * 68)
    s = take["scene"].facecap
    s.landmark_step = 0
    assert bpy.ops.facecap.assign_landmark(vertex=12) == {"FINISHED"}
    assert rig_io.get_landmark_vertices(obj)[0] == 12 and s.landmark_step == 1
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    import bmesh

    bm = bmesh.from_edit_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    bm.verts[40].select = True
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.facecap.assign_landmark() == {"FINISHED"}           # the selected vertex
    bpy.ops.object.mode_set(mode="OBJECT")
    lmv = rig_io.get_landmark_vertices(obj)
    assert lmv[1] == 40 and s.landmark_step == 2 and (lmv[2:] == -1).all()
    assert "nose" in operators.landmark_description(28)


def test_camera_guess_and_blender_camera(take):
    s = take["scene"].facecap
    assert bpy.ops.facecap.camera_guess() == {"FINISHED"}
    assert s.camera_source == "MANUAL" and s.fx == pytest.approx(take["cam"].fx)
    assert bpy.ops.facecap.setup_camera() == {"FINISHED"}
    cam = s.camera_object.data
    assert cam.lens == pytest.approx(take["cam"].fx * 36.0 / W)
    assert cam.shift_x == pytest.approx(0.0, abs=1e-9) and cam.shift_y == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("head_pose", ["NONE", "OBJECT"])
def test_overlay_and_solve_leave_the_scene_camera_and_render_settings_alone(take, head_pose):
    """Issue 17: Camera Overlay and Solve (with head pose) set up a dedicated FaceCap camera, reused
    on every click; the scene's own camera (its lens) and the render settings only change with
    Set Scene Camera and Resolution."""
    scene = take["scene"]
    user_cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(user_cam)
    scene.camera, user_cam.data.lens = user_cam, 35.0
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080
    scene.facecap.head_pose = head_pose
    before = (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage,
              scene.render.pixel_aspect_x, scene.render.pixel_aspect_y)
    for _ in range(2):
        assert bpy.ops.facecap.setup_camera() == {"FINISHED"}
        assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    made = [o for o in bpy.data.objects if o.type == "CAMERA" and o is not user_cam]
    assert len(made) == 1 and made[0] is scene.facecap.camera_object and made[0].get(scene_io.CAMERA_TAG)
    assert made[0].data.lens == pytest.approx(take["cam"].fx * 36.0 / W)
    assert made[0].data.background_images[0].clip == take["clip"]
    assert scene.camera is user_cam and user_cam.data.lens == 35.0
    assert (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage,
            scene.render.pixel_aspect_x, scene.render.pixel_aspect_y) == before
    assert "Set Scene Camera and Resolution" in scene_io.camera_advice(scene, made[0], take["cam"])
    # with the user's consent: the FaceCap camera renders, at the video's size
    scene.facecap.camera_sets_scene = True
    assert bpy.ops.facecap.setup_camera() == {"FINISHED"}
    assert scene.camera is made[0] and (scene.render.resolution_x, scene.render.resolution_y) == (W, H)
    assert user_cam.data.lens == 35.0
    assert scene_io.camera_advice(scene, made[0], take["cam"]) == ""


def test_match_scene_changes_the_resolution_only_when_asked(take):
    scene = take["scene"]
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080
    assert bpy.ops.facecap.match_scene() == {"FINISHED"}
    assert (scene.render.resolution_x, scene.render.resolution_y) == (1920, 1080)
    assert bpy.ops.facecap.match_scene(set_resolution=True) == {"FINISHED"}
    assert (scene.render.resolution_x, scene.render.resolution_y) == (W, H)


def test_prior_from_actions_then_solve_with_it(take, tmp_path):
    pytest.importorskip("solver.prior.terms")
    key = take["obj"].data.shape_keys
    rng = np.random.default_rng(3)
    train = np.clip(rng.normal(0.3, 0.15, size=(300, len(SHAPES))), 0, 1)
    s = take["scene"].facecap
    s.prior_source = "ACTIONS"
    path = tmp_path / "prior.npz"
    with pytest.raises(RuntimeError, match="no shape-key Actions"):
        bpy.ops.facecap.train_prior(filepath=str(path))                 # capture not there yet
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}                 # a FaceCap solve: skipped
    keyframes.bake_shape_keys(key, SHAPES, train, np.arange(300) + 1.0, "capture")
    assert bpy.ops.facecap.train_prior(filepath=str(path)) == {"FINISHED"}
    assert path.exists() and s.prior_frames == 300 and s.prior_clusters > 0
    assert "clusters" in s.prior_summary
    s.prior_path = str(path)
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    from solver.prior.terms import load_prior

    rig = rig_io.rig_from_object(take["obj"], solver_names=scene_io.solve_selection(take["obj"])[1])
    ref = np.array([r.weights for r in _solver_reference(take, load_prior(path, rig))])
    curves = keyframes.read_shape_key_curves(key.animation_data.action, key)
    np.testing.assert_allclose(curves["jawOpen"][1], ref[:, 0], atol=1e-4)
    # packed into the .blend, the prior still works once its file is gone
    assert bpy.ops.facecap.pack_prior() == {"FINISHED"}
    path.unlink()
    s.prior_summary = ""
    assert bpy.ops.facecap.prior_info() == {"FINISHED"} and "clusters" in s.prior_summary
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    curves = keyframes.read_shape_key_curves(key.animation_data.action, key)
    np.testing.assert_allclose(curves["jawOpen"][1], ref[:, 0], atol=1e-4)
    bpy.data.texts.remove(bpy.data.texts[operators.PACKED_PRIOR_TEXT])
    with pytest.raises(RuntimeError, match="prior file not found"):
        bpy.ops.facecap.solve_bake()


def test_import_obj_set_picks_up_the_folders_landmark_file(tmp_path, monkeypatch):
    """Issue 17: an OBJ set with ICT-FaceKit's vertex_indices.json beside it comes in with its 68
    landmark vertices, and the report says so in one line; without one it says what to do."""
    import json

    from solver.rig import write_obj_set

    monkeypatch.setenv("FACECAP_CACHE", str(tmp_path / "cache"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = make_rig()
    folder = write_obj_set(rig, tmp_path / "set")
    assert bpy.ops.facecap.import_obj_set(directory=str(folder)) == {"FINISHED"}
    assert rig_io.get_landmark_vertices(bpy.context.scene.facecap.rig_object) is None
    lmv = (np.arange(68) * 1 + 10) % rig.n_vertices
    (folder / "vertex_indices.json").write_text(json.dumps({"idx_to_landmark_verts": lmv.tolist()}))
    assert bpy.ops.facecap.import_obj_set(directory=str(folder)) == {"FINISHED"}
    obj = bpy.context.scene.facecap.rig_object
    np.testing.assert_array_equal(rig_io.get_landmark_vertices(obj), lmv)
