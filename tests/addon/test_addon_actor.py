"""Fit Actor in headless bpy: the actor object (a copy of the rig with the actor's shapes) round
trips to the actor rig, the operator fits from the clip's tracks and from a scan, bad input gives
one clear error and creates nothing, the original rig is never changed."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.solver.actor.test_actor_video import CAM, face_rig, performer  # noqa: E402
from tests.solver.actor.test_actor_video import take as synthetic_take  # noqa: E402
from tests.addon.test_addon_helpers import addon  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import actor_io, rig_io, scene_io  # noqa: E402
from solver.geometry.align import umeyama  # noqa: E402
from solver.rig import Rig  # noqa: E402

pytestmark = pytest.mark.blender
N_FRAMES = 60


def snapshot(obj) -> dict:
    """Bytes of everything the fit must not change on the original: vertices, every key block,
    key values and relative keys, transform, custom properties."""
    n = len(obj.data.vertices)
    co = np.empty(3 * n, np.float32)
    obj.data.vertices.foreach_get("co", co)
    out = {"mesh": co.tobytes(), "matrix": np.array(obj.matrix_basis).tobytes(),
           "props": {k: list(obj[k]) for k in obj.keys() if k.startswith("facecap_")}}
    for kb in obj.data.shape_keys.key_blocks:
        kb.points.foreach_get("co", co)
        out[kb.name] = (co.tobytes(), kb.value, kb.relative_key.name)
    return out


def write_video(path, n_frames: int, size=(640, 480), fps: float = 30.0):
    import cv2

    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    img = np.zeros((h, w, 3), np.uint8)
    for i in range(n_frames):
        img[:] = (8 * i) % 256
        writer.write(img)
    writer.release()
    return path


def new_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def rig_object(rig, name="Face"):
    """The rig as Blender shows a centimetre rig: object scale 0.01, rotated +90° about X."""
    obj = rig_io.object_from_rig(rig, name, scale=0.01)
    bpy.context.scene.facecap.rig_object = obj
    bpy.context.view_layer.objects.active = obj
    return obj


@pytest.fixture
def clip_scene(tmp_path):
    """A 60-frame take of a performer whose face is the rig's plus a known 4 mm identity offset,
    as the clip's 68 FaceCap tracks; the camera and prior the solver tests use."""
    scene = new_scene()
    rig = face_rig()
    perf, off = performer(rig, mean_cm=0.4)
    pts, _t, _w = synthetic_take(perf, n=N_FRAMES)
    obj = rig_object(rig)
    video = write_video(tmp_path / "take.mp4", N_FRAMES)
    assert bpy.ops.facecap.load_video(filepath=str(video)) == {"FINISHED"}
    clip = scene.facecap.clip
    scene_io.write_landmark_tracks(clip, np.arange(N_FRAMES), pts)
    s = scene.facecap
    s.camera_source = "MANUAL"
    s.fx, s.fy, s.cx, s.cy, s.cam_width, s.cam_height = CAM.fx, CAM.fy, CAM.cx, CAM.cy, CAM.width, CAM.height
    s.jaw_mode = "fixed"                         # the take projects fixed vertices
    s.use_prior, s.prior_method, s.prior_lambda = True, "ridge", 2.0
    return dict(scene=scene, rig=rig, perf=perf, off=off, obj=obj, clip=clip, pts=pts, tmp=tmp_path)


def landmark_error(neutral, truth, lm):
    """Mean landmark distance (cm) after the best similarity (not identifiable from 2D)."""
    est = np.asarray(neutral, float)[lm]
    s, R, t = umeyama(est, truth[lm])
    return float(np.linalg.norm(s * est @ R.T + t - truth[lm], axis=1).mean())


def objects_and_meshes():
    return len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.shape_keys)


# ------------------------------------------------------------------- create_actor_object
def test_actor_object_round_trips_and_leaves_the_original_alone():
    new_scene()
    rig = face_rig(n_shapes=4)
    rig.vertex_regions = {"face": np.arange(0, rig.n_vertices, 2)}
    obj = rig_object(rig)
    key = obj.data.shape_keys
    # a corrective relative to another key, and a key the solver does not use (unmapped)
    key.key_blocks["shape3"].relative_key = key.key_blocks["shape1"]
    extra = obj.shape_key_add(name="extra", from_mix=False)
    co = np.empty(3 * rig.n_vertices, np.float32)
    extra.points.foreach_get("co", co)
    extra.points.foreach_set("co", co + 0.3)
    extra.value = 0.0
    scene_io.refresh_mapping(obj)
    next(m for m in obj.facecap.mapping if m.key_name == "extra").include = False
    mat = bpy.data.materials.new("Skin")
    obj.data.materials.append(mat)
    obj.modifiers.new("Smooth", "SMOOTH")
    coll = bpy.data.collections.new("Heads")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(obj)

    base, keys = scene_io.rig_for_object(obj)
    assert "extra" not in keys and len(keys) == 4
    rng = np.random.default_rng(5)
    actor = Rig(base.neutral + rng.normal(0, 0.3, base.neutral.shape),
                base.deltas + rng.normal(0, 0.1, base.deltas.shape), base.names, base.landmark_vertices,
                face_indices=base.face_indices, face_offsets=base.face_offsets)
    before = snapshot(obj)
    new = actor_io.create_actor_object(bpy.context, obj, actor, keys)

    assert snapshot(obj) == before and new.data is not obj.data
    assert new.data.shape_keys != obj.data.shape_keys
    assert new.name == "Face Actor" and new.data.name == "Face Actor"
    back = rig_io.rig_from_object(new, keys, base.names)
    np.testing.assert_allclose(back.neutral, actor.neutral, atol=1e-5)
    np.testing.assert_allclose(back.deltas, actor.deltas, atol=1e-5)      # shape3: from its relative key
    np.testing.assert_array_equal(back.landmark_vertices, rig.landmark_vertices)
    np.testing.assert_array_equal(back.vertex_regions["face"], rig.vertex_regions["face"])
    np.testing.assert_array_equal(back.face_indices, base.face_indices)
    # the unmapped key keeps its offset on the new basis
    extra_new = rig_io.rig_from_object(new, ["extra"])
    np.testing.assert_allclose(extra_new.deltas[0], 0.3, atol=1e-5)
    assert new.data.shape_keys.key_blocks["shape3"].relative_key.name == "shape1"
    # the same transform (scale 0.01, +Y up), materials, modifiers, collections, mapping; values 0
    np.testing.assert_array_equal(np.array(new.matrix_basis), np.array(obj.matrix_basis))
    assert tuple(new.scale) == pytest.approx((0.01,) * 3)
    assert new.data.materials[0] == mat and [m.type for m in new.modifiers] == ["SMOOTH"]
    assert set(new.users_collection) == set(obj.users_collection)
    assert [m.key_name for m in new.facecap.mapping] == [m.key_name for m in obj.facecap.mapping]
    assert all(kb.value == 0.0 for kb in new.data.shape_keys.key_blocks)
    # world space: the new neutral is the actor's in the object's frame
    co = np.empty(3 * rig.n_vertices, np.float32)
    new.data.vertices.foreach_get("co", co)
    np.testing.assert_allclose(co.reshape(-1, 3), actor.neutral, atol=1e-6)
    assert actor_io.create_actor_object(bpy.context.scene, obj, actor, keys).name == "Face Actor.001"


def test_actor_object_refuses_a_rig_of_another_size():
    new_scene()
    rig = face_rig(n_shapes=2)
    obj = rig_object(rig)
    small = Rig(rig.neutral[:10], rig.deltas[:, :10], rig.names)
    n = objects_and_meshes()
    with pytest.raises(rig_io.RigError, match="vertices"):
        actor_io.create_actor_object(bpy.context, obj, small, rig.names)
    assert objects_and_meshes() == n


# ------------------------------------------------------------------------- the operator
def test_fit_actor_from_clip_moves_the_neutral_to_the_performer(clip_scene):
    obj, rig, perf = clip_scene["obj"], clip_scene["rig"], clip_scene["perf"]
    before = snapshot(obj)
    n = objects_and_meshes()
    assert bpy.ops.facecap.fit_actor(source="CLIP", neutral_frames="") == {"FINISHED"}
    s = clip_scene["scene"].facecap
    new = s.rig_object                                                # Use for Capture (default)
    assert new is not None and new != obj and new.name == "Face Actor"
    assert bpy.context.view_layer.objects.active == new and new.select_get() and not obj.select_get()
    assert objects_and_meshes() == (n[0] + 1, n[1] + 1, n[2] + 1)
    assert snapshot(obj) == before
    actor = rig_io.rig_from_object(new)
    lm = rig.landmark_vertices
    generic = landmark_error(rig.neutral, perf.neutral, lm)
    fitted = landmark_error(actor.neutral, perf.neutral, lm)
    assert fitted < 0.3 * generic, f"landmarks {fitted:.3f} cm from the performer's (generic rig {generic:.3f})"
    np.testing.assert_allclose(actor.deltas, rig.deltas, atol=1e-5)   # expressions carried over
    assert "created Face Actor" in s.status


def test_fit_actor_neutral_frames_are_clip_frames(clip_scene):
    from facecap_addon.operators.actor import neutral_rows

    pts = clip_scene["pts"].copy()
    np.testing.assert_array_equal(neutral_rows("1, 3-4", pts), [0, 2, 3])
    assert neutral_rows("  ", pts) is None
    pts[9] = np.nan
    from solver.errors import FacecapError
    with pytest.raises(FacecapError, match=r"clip frames \[10\] have no landmarks"):
        neutral_rows("10", pts)
    with pytest.raises(FacecapError, match="outside the clip"):
        neutral_rows("0", pts)


@pytest.fixture(scope="module")
def scan_case(tmp_path_factory):
    """The synthetic scan case of test_scan_fit (the rig deformed by a smooth field, 5 % larger,
    re-meshed, in mm, turned and moved) written as an OBJ and a JSON landmark list."""
    from solver.actor.scan_synthetic import face_triangles, remesh_surface, smooth_field, synthetic_face_rig

    rig, face = synthetic_face_rig()
    rig.vertex_regions = {"face": face}
    truth = 1.05 * (rig.neutral + smooth_field(rig.neutral, amplitude=0.4, wavelength=14.0, seed=1))
    verts, tris = remesh_surface(truth[face], face_triangles(rig, face), 1500, seed=2)
    a = np.radians(20)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    to_scan = lambda p: 10.0 * p @ R.T + [30.0, -50.0, 200.0]   # noqa: E731
    folder = tmp_path_factory.mktemp("scan")
    obj_path = folder / "scan.obj"
    obj_path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in to_scan(verts))
                        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris))
    lm_path = folder / "scan_landmarks.json"
    lm_path.write_text(json.dumps(to_scan(truth[rig.landmark_vertices]).tolist()))
    return dict(rig=rig, face=face, truth=truth, obj_path=obj_path, lm_path=lm_path, folder=folder)


def test_fit_actor_from_scan(scan_case):
    from solver.geometry.meshes import SurfaceQuery
    from solver.actor.scan_synthetic import face_triangles

    new_scene()
    rig, face, truth = scan_case["rig"], scan_case["face"], scan_case["truth"]
    obj = rig_object(rig)
    before = snapshot(obj)
    assert bpy.ops.facecap.fit_actor_scan(scan_path=str(scan_case["obj_path"]),
                                     scan_landmarks_path=str(scan_case["lm_path"]), scan_units="mm",
                                     use_for_capture=False) == {"FINISHED"}
    s = bpy.context.scene.facecap
    new = bpy.context.view_layer.objects.active
    assert s.rig_object == obj and new != obj and new.name == "Face Actor"     # Use for Capture off
    assert snapshot(obj) == before
    actor = rig_io.rig_from_object(new)
    surface = SurfaceQuery(truth[face], face_triangles(rig, face))

    lm = rig.landmark_vertices

    def distance_to_truth(neutral):     # of the face region, after the landmarks' best similarity
        neutral = np.asarray(neutral, float)
        sc, R, t = umeyama(neutral[lm], truth[lm])
        return np.median(surface.closest(sc * neutral[face] @ R.T + t).distances)

    fitted, generic = distance_to_truth(actor.neutral), distance_to_truth(rig.neutral)
    assert fitted < 0.02 and fitted < 0.2 * generic, (fitted, generic)
    assert np.abs(actor.deltas - rig.deltas).max() > 1e-3      # expressions were transferred


# -------------------------------------------------------------------------- bad input
def _fails(match, **props):
    n = objects_and_meshes()
    with pytest.raises(RuntimeError, match=match) as info:
        if props.pop("source", "CLIP") == "SCAN":
            bpy.ops.facecap.fit_actor_scan(**props)
        else:
            bpy.ops.facecap.fit_actor(**props)
    assert "internal error" not in str(info.value) and "Traceback" not in str(info.value)
    assert objects_and_meshes() == n


def test_bad_input_from_clip_creates_nothing(clip_scene, tmp_path):
    s = clip_scene["scene"].facecap
    obj = clip_scene["obj"]
    before = snapshot(obj)
    pts = clip_scene["pts"].copy()
    pts[20:] = np.nan                                                 # 20 tracked frames
    scene_io.write_landmark_tracks(clip_scene["clip"], np.arange(N_FRAMES), pts)
    _fails("at least 30 frames", source="CLIP")
    _fails("not a frame number", source="CLIP", neutral_frames="one")
    video = write_video(tmp_path / "other.mp4", 5)
    assert bpy.ops.facecap.load_video(filepath=str(video)) == {"FINISHED"}
    s.clip = bpy.data.movieclips["other.mp4"]
    _fails("has no FaceCap landmark tracks", source="CLIP")
    assert s.rig_object == obj and snapshot(obj) == before


def test_bad_input_from_scan_creates_nothing(scan_case):
    new_scene()
    obj = rig_object(scan_case["rig"])
    folder = scan_case["folder"]
    scan, lm = str(scan_case["obj_path"]), str(scan_case["lm_path"])
    _fails("needs its 68 iBUG landmarks", source="SCAN", scan_path=scan)
    _fails("no scan OBJ chosen", source="SCAN", scan_landmarks_path=lm)
    _fails("missing.obj: scan OBJ not found", source="SCAN", scan_path=str(folder / "missing.obj"),
           scan_landmarks_path=lm)
    short = folder / "67.json"
    short.write_text(json.dumps(json.loads(scan_case["lm_path"].read_text())[:67]))
    _fails("67 landmarks, expected 68", source="SCAN", scan_path=scan, scan_landmarks_path=str(short))
    assert not bpy.ops.facecap.fit_actor.poll()            # no clip: only the scan button is there
    assert bpy.ops.facecap.fit_actor_scan.poll()
    del obj[rig_io.LANDMARK_PROP]
    assert not bpy.ops.facecap.fit_actor_scan.poll()                  # poll says why
    assert bpy.context.scene.facecap.rig_object == obj


def test_fit_actor_button_in_the_rig_panel():
    from tests.addon.test_addon_ui import FakeLayout

    from facecap_addon import panels

    new_scene()
    rig_object(face_rig(n_shapes=2))
    calls = []
    panels.draw_rig(FakeLayout(calls), bpy.context)     # checks poll, tooltip, properties
    assert ("operator", "facecap.fit_actor") in calls


def test_fit_actor_is_undoable():
    from facecap_addon.operators.actor import FACECAP_OT_fit_actor

    assert {"REGISTER", "UNDO"} <= FACECAP_OT_fit_actor.bl_options
    if not bpy.ops.ed.undo.poll():
        pytest.skip("bpy.ops.ed.undo cannot run in the headless bpy module (no window, so no undo "
                    "stack: its poll is False); the operator has bl_options UNDO")
    new_scene()
    rig = face_rig(n_shapes=2)
    obj = rig_object(rig)
    base, keys = scene_io.rig_for_object(obj)
    bpy.ops.ed.undo_push(message="before")
    actor_io.create_actor_object(bpy.context, obj, base, keys)
    bpy.ops.ed.undo()
    assert "Face Actor" not in bpy.data.objects


def test_cancelled_fit_creates_nothing_and_the_worker_stops(clip_scene):
    """What Esc does (StepJob.cancel): the worker thread stops at its next progress report and
    nothing is created; the same job run to the end does create the object."""
    import threading
    import time

    from facecap_addon.operators.actor import make_actor_job

    obj = clip_scene["obj"]
    n = objects_and_meshes()
    job = make_actor_job(bpy.context, "CLIP")
    job.advance(0.0)                                                  # the worker has started
    assert not job.done and job.label == "Fitting the actor to Face"
    job.cancel()
    deadline = time.monotonic() + 20.0
    while any(t.name.startswith("facecap: ") for t in threading.enumerate()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(t.name.startswith("facecap: ") for t in threading.enumerate())
    assert objects_and_meshes() == n and clip_scene["scene"].facecap.rig_object == obj
    job = make_actor_job(bpy.context, "CLIP", use_for_capture=False)
    fractions = []
    while not job.advance(0.05):
        fractions.append(job.progress.done / job.progress.total)
    new = job.finish()
    assert objects_and_meshes() == (n[0] + 1, n[1] + 1, n[2] + 1) and new.name == "Face Actor"
    assert clip_scene["scene"].facecap.rig_object == obj
    assert fractions == sorted(fractions) and 0.0 < fractions[-1] <= 1.0


@pytest.mark.slow
def test_fit_actor_from_the_james_scan_onto_ict():
    """Real data: ICT (shown at object scale 0.01, as Import OBJ Set does) fitted to the menpo3d
    james scan (mm, found from its landmarks) through the operator: the new object's face lies
    on the scan (median < 0.5 mm after the landmarks' similarity, whose scale says mm → cm),
    much closer than the template's; the template object is unchanged. About 40 s."""
    from tests.conftest import shared_path

    from solver.geometry.meshes import SurfaceQuery
    from solver.rig import load_rig
    from solver.actor.scan import read_scan
    from solver.actor.scan_landmarks import read_scan_landmarks

    james = shared_path("scans", "menpo3d_james")
    ict = shared_path("rigs", "ict_facekit")
    new_scene()
    rig = load_rig(ict, ict / "vertex_indices.json")
    rig.vertex_regions.setdefault(
        "face", np.array(json.loads((ict / "vertex_indices.json").read_text())["idx_to_fitting_verts"]))
    obj = rig_object(rig, "ICT")
    before = snapshot(obj)
    assert bpy.ops.facecap.fit_actor_scan(scan_path=str(james / "james.obj"),
                                     scan_landmarks_path=str(james / "james.ljson")) == {"FINISHED"}
    new = bpy.context.scene.facecap.rig_object
    assert new != obj and new.name == "ICT Actor" and snapshot(obj) == before
    assert tuple(new.scale) == pytest.approx((0.01,) * 3)
    scan = read_scan(james / "james.obj")
    scan_lm = read_scan_landmarks(james / "james.ljson", scan.vertices)
    surface = SurfaceQuery(scan.vertices, scan.triangles)
    face, lm = rig.vertex_region("face"), rig.landmark_vertices

    def distance_to_scan(neutral):      # rig units (cm), after the landmarks' similarity
        neutral = np.asarray(neutral, float)
        s, R, t = umeyama(neutral[lm], scan_lm)
        hit = surface.closest(s * neutral[face] @ R.T + t)
        return float(np.median(hit.distances[~hit.on_boundary])) / s, s

    fitted, scale = distance_to_scan(rig_io.rig_from_object(new).neutral)
    generic, _ = distance_to_scan(rig.neutral)
    print(f"james → ICT actor: face median {10 * fitted:.2f} mm from the scan (template {10 * generic:.2f} mm), "
          f"scale {scale:.3f} scan units per rig unit")
    assert 8.0 < scale < 12.0                                          # scan mm per rig cm
    assert fitted < 0.05 and fitted < 0.3 * generic, (fitted, generic)


# ------------------------------------------------------------------- Solve with actor calibration
@pytest.mark.parametrize("mode", ["online", "take"])
def test_solve_with_actor_calibration_keys_the_rig_and_fits_better(clip_scene, mode):
    """Solve and Bake with Actor Calibration: keys on the rig (the animation), solved on the
    performer's face (a lower reprojection error than without), the rig object untouched."""
    s = clip_scene["scene"].facecap
    obj = clip_scene["obj"]
    before = snapshot(obj)
    s.actor_calibration = "off"
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    plain = s.last_error_px
    s.actor_calibration, s.actor_seconds = mode, 1.5
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    assert "performer's face" in s.status, s.status
    assert 0 <= s.last_error_px < 0.7 * plain
    shape_keys = obj.data.shape_keys
    assert shape_keys.animation_data.action is not None
    after = snapshot(obj)                     # the rig's geometry untouched (key values are animated now)
    assert after["mesh"] == before["mesh"]
    assert all(after[kb.name][0] == before[kb.name][0] for kb in shape_keys.key_blocks)
