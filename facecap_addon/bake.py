"""Writing a solved take into Blender: shape-key Actions, the head pose, the fit overlay tracks.

Only :func:`bake_result` touches Blender data, after a solve has finished (so a cancelled solve
leaves nothing behind). The solver's pose is OpenCV's (x right, y down, z forward); a Blender
camera looks down −Z with +Y up, hence the flip ``diag(1, −1, −1)`` in
:func:`camera_from_rig_matrices`.
"""

from __future__ import annotations

import bpy
import cv2
import numpy as np

from solver.errors import FacecapError

from . import compat, keyframes, livelink_io
from .livelink_io import SOLVED_TAG  # noqa: F401  (part of this module's API)
from .scene_io import FIT_COLOR, FIT_PREFIX, setup_blender_camera, write_landmark_tracks


# Per-frame quality columns kept on a solved Action (solver.evaluation.quality.quality_table), as custom
# properties "facecap_q_<column>": the Solve panel lists the frames above the thresholds from them.
QUALITY_COLUMNS = ("reprojection_mean_px", "reprojection_max_px", "pose_jump_deg", "pose_jump_cm",
                   "prior_energy", "lost", "recovered")
QUALITY_PREFIX = "facecap_q_"


def store_quality(action, result, scene_frames) -> None:
    """Keep the take's per-frame quality on its Action (scene frame of each row included)."""
    from solver.evaluation.quality import quality_table

    table = quality_table(result)
    action[QUALITY_PREFIX + "scene_frame"] = [float(f) for f in scene_frames]
    for col in QUALITY_COLUMNS:
        action[QUALITY_PREFIX + col] = [float(v) for v in np.asarray(table[col], np.float64)]


def stored_quality(action) -> dict[str, np.ndarray] | None:
    """The quality columns kept on a solved Action, or None when it has none."""
    if action is None or QUALITY_PREFIX + "scene_frame" not in action:
        return None
    return {key[len(QUALITY_PREFIX):]: np.array(list(action[key]), np.float64)
            for key in action.keys() if key.startswith(QUALITY_PREFIX)}


def flagged_scene_frames(quality: dict, reprojection_px: float, jump_deg: float, jump_cm: float) -> np.ndarray:
    """Scene frames of solved rows above any threshold (NaN compares false: lost rows never flag)."""
    with np.errstate(invalid="ignore"):
        bad = ((quality["reprojection_mean_px"] > reprojection_px) | (quality["pose_jump_deg"] > jump_deg)
               | (quality["pose_jump_cm"] > jump_cm)) & (quality["lost"] == 0)
    return quality["scene_frame"][bad]


def camera_from_rig_matrices(rvecs: np.ndarray, tvecs: np.ndarray, unit_scale: float = 1.0) -> np.ndarray:
    """(T, 4, 4) matrices mapping rig-local points to *Blender* camera-local coordinates (NaN rows
    on lost frames); ``unit_scale`` converts rig units to scene units for the translation (the
    object's own scale carries the mesh)."""
    T = len(rvecs)
    out = np.full((T, 4, 4), np.nan)
    flip = np.diag([1.0, -1.0, -1.0])
    for i in range(T):
        if np.isnan(rvecs[i]).any():
            continue
        R, _ = cv2.Rodrigues(np.asarray(rvecs[i], float).reshape(3, 1))
        out[i] = np.eye(4)
        out[i, :3, :3] = flip @ R
        out[i, :3, 3] = flip @ (np.asarray(tvecs[i], float) * unit_scale)
    return out


def driven_shape_keys(key, names) -> list[str]:
    """The shape keys among ``names`` whose value a driver sets: a keyframe on them has no effect
    (the driver overrides it every frame), so they are skipped and reported, their drivers left alone."""
    ad = key.animation_data if key is not None else None
    if ad is None:
        return []
    driven = {fc.data_path for fc in ad.drivers}
    return [n for n in names if keyframes.shape_key_path(n) in driven]


def driven_warning(obj, skipped: list[str]) -> list[str]:
    """The one-line warning about shape keys not baked because a driver sets them (or none)."""
    if not skipped:
        return []
    shown = ", ".join(skipped[:5]) + (f" and {len(skipped) - 5} more" if len(skipped) > 5 else "")
    return [f"{obj.name}: {len(skipped)} shape key(s) driven by a driver were not keyed (a key would have "
            f"no effect; their drivers are left alone): {shown}"]


def bake_result(scene, obj, key_names, result, action_name: str, replace: bool = False,
                interpolation: str = "LINEAR", head_pose: str = "NONE", cam_obj=None,
                clip=None, timing: str = "TRUE_TIME", tolerance: float = 0.0,
                controls: str | None = None, eye_targets=None) -> dict:
    """Write a :class:`solver.result.TakeResult` into new Actions; returns what was written.

    The shape-key Action also keys the solved head pose as the Live Link Face channels
    ``HeadYaw/HeadPitch/HeadRoll`` (custom properties of the Key, the app's convention:
    :func:`solver.retarget.livelink.head_ypr_to_livelink`) and keeps the take's timing
    (:func:`.livelink_io.tag_action`), so it exports as a Live Link Face take with its head pose.
    With ``clip``, the solved landmarks projected into the image are also written as the
    ``FaceCapFit.*`` tracks (locked, orange): the fit drawn over the footage in the clip editor.

    ``timing`` "TRUE_TIME" keys each video frame at its true time (fractional scene frames when
    the rates differ); "SCENE_FRAMES" keys every whole scene frame the take spans, interpolated
    from the true-time solve (:func:`.keyframes.whole_frame_samples`). ``tolerance`` > 0 drops the
    shape-key and channel keys linear interpolation reproduces within it
    (:func:`.keyframes.reduce_keys`). ``controls``: also key the weights as ARKit-named custom
    properties of the control Empty of that name (:mod:`.controls`; Action ``<take>_controls``).
    With ``eye_targets`` (:func:`bake_eyes`) and a solve with gaze, the eyes are keyed too.

    Shape keys driven by a driver are not keyed (``out["skipped_driven"]`` lists them); a take with
    no solved frame, or whose every shape key is driven, creates nothing and raises
    :class:`solver.errors.FacecapError` (no empty Action is left behind).
    """
    from solver.errors import FacecapError

    if timing not in keyframes.KEY_TIMINGS:    # before anything is written
        raise ValueError(f"timing must be one of {keyframes.KEY_TIMINGS}, got {timing!r}")
    if result.n_frames == 0 or result.n_lost == result.n_frames:
        raise FacecapError(f"{action_name}: nothing to bake: no frame was solved (no face found in the take)")
    key_names = list(key_names)
    skipped = driven_shape_keys(obj.data.shape_keys, key_names)
    if skipped and len(skipped) == len(key_names):
        raise FacecapError(f"{obj.name}: every shape key is driven by a driver; keys on them would have "
                           "no effect, so nothing was baked (remove the drivers or solve another rig)")
    if skipped:
        keep = [j for j, n in enumerate(key_names) if n not in skipped]
        result = _with_columns(result, keep)
        key_names = [key_names[j] for j in keep]
    frames = keyframes.scene_frames(scene, result.times)
    if clip is not None and result.projected is not None:
        write_landmark_tracks(clip, result.frames, result.projected, FIT_PREFIX, FIT_COLOR)
    take = livelink_io.take_from_result(result, frames, scene, action_name)
    key_frames, weights, channels = frames, result.weights, take.channels
    if timing == "SCENE_FRAMES":
        key_frames, weights = keyframes.whole_frame_samples(frames, result.weights)
        channels = {n: keyframes.whole_frame_samples(frames, v)[1] for n, v in channels.items()}
    action = keyframes.bake_shape_keys(obj.data.shape_keys, key_names, weights, key_frames,
                                       action_name, replace=replace, interpolation=interpolation,
                                       channels=channels, tolerance=tolerance)
    livelink_io.tag_action(action, take)   # tagged solved: prior training from Actions skips it
    store_quality(action, result, frames)
    out = {"action": action, "frames": key_frames, "skipped_driven": skipped}
    if controls:
        from .controls import bake_controls

        out["controls"], out["controls_action"] = bake_controls(
            scene, result.names, weights, key_frames, f"{action_name}_controls", channels, replace,
            interpolation, tolerance, controls)
    if head_pose in ("OBJECT", "CAMERA"):
        if cam_obj is None:
            cam_obj = setup_blender_camera(scene, result.camera)
        out["pose_action"] = bake_head_pose(scene, obj, cam_obj, result, frames, head_pose,
                                            f"{action_name}_head" if head_pose == "OBJECT"
                                            else f"{action_name}_camera", replace, interpolation,
                                            timing == "SCENE_FRAMES")
    if eye_targets and result.gaze is not None:
        out["eye_actions"] = bake_eyes(scene, obj, result, frames, eye_targets, action_name, replace,
                                       interpolation)
    return out


def gaze_rotations(gaze: np.ndarray, head_world: np.ndarray, eye_world: np.ndarray,
                   space_from_world: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations, in a target's channel space, that turn one eye from its current pose by
    the solved gaze ``(T, 2)`` yaw/pitch (a row of :attr:`solver.result.TakeResult.gaze`; NaN
    rows stay NaN).

    The gaze rotation ``G = Ry(yaw)·Rx(pitch)`` is in the rig's mesh frame (the solver's frame is
    the mesh's local one; with neutral calibration it is the performer's head, which the model may
    hold a few degrees pitched: :func:`solver.fitting.neutral.rest_head_rotation`, so that eyes
    looking ahead at rest stay ahead in the mesh, as the eyeLook shapes do); ``head_world`` (3, 3)
    is the rig object's world rotation, ``eye_world`` (3, 3) the eye's current world rotation and
    ``space_from_world`` (3, 3) the rotation from world to the space its rotation channels live in
    (the object's parent, or the bone's parent pose space). The eye's new world rotation is
    ``H·G·Hᵀ · eye_world``, expressed in that space.
    """
    out = np.full((len(gaze), 3, 3), np.nan)
    H = head_world
    for k, (yaw, pitch) in enumerate(np.asarray(gaze, np.float64)):
        if not (np.isfinite(yaw) and np.isfinite(pitch)):
            continue
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        G = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        out[k] = space_from_world @ (H @ G @ H.T) @ eye_world
    return out


def _rotation(m) -> np.ndarray:
    """The pure rotation (3, 3) of a Blender 4×4 / 3×3 matrix (scale removed)."""
    return np.array(m.to_quaternion().to_matrix())


def bake_eyes(scene, rig_obj, result, frames, targets, name: str, replace: bool, interpolation: str) -> list:
    """Key the solved gaze onto eye objects or bones: ``targets`` = ``[(object, bone name or ""),
    (…)]`` for the performer's right and left eye (object None: that eye is skipped). Each target's
    ``rotation_quaternion`` is keyed at the take's true ``frames`` (its current pose is the rest the
    gaze turns it from), into a new Action per target object (``<name>_eyes``); returns them."""
    from mathutils import Matrix

    if result.gaze is None:
        return []
    bpy.context.view_layer.update()
    head = _rotation(rig_obj.matrix_world)
    by_object: dict = {}
    for e, (obj, bone) in enumerate(targets):
        if obj is None:
            continue
        if bone:
            pb = obj.pose.bones.get(bone)
            if pb is None:
                raise FacecapError(f"{obj.name} has no bone {bone!r} to key the eye on")
            arm = _rotation(obj.matrix_world)
            eye_world = arm @ _rotation(pb.matrix)
            # basis = (pose matrix without basis)⁻¹ · pose matrix: the bone's parent pose space
            rest_space = _rotation(pb.matrix) @ _rotation(pb.matrix_basis).T
            space = rest_space.T @ arm.T
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].rotation_quaternion'
            pb.rotation_mode = "QUATERNION"
        else:
            eye_world = _rotation(obj.matrix_world)
            basis = _rotation(obj.matrix_basis)
            space = basis @ eye_world.T          # world → the space of the object's own channels
            path = "rotation_quaternion"
            obj.rotation_mode = "QUATERNION"
        R = gaze_rotations(result.gaze[:, e], head, eye_world, space)
        quats = np.full((len(R), 4), np.nan)
        for k in np.flatnonzero(np.isfinite(R[:, 0, 0])):
            quats[k] = Matrix(R[k].tolist()).to_quaternion()
        by_object.setdefault(obj, []).append((path, keyframes._continuous_quaternions(quats)))
    actions = []
    for obj, channels in by_object.items():
        action = keyframes.new_action(f"{name}_eyes" if len(by_object) == 1 else f"{name}_eyes_{obj.name}",
                                      replace=replace)
        container, slot = compat.fcurve_container(action, "OBJECT", action.name)
        for path, q in channels:
            keep = np.isfinite(q).all(axis=1)
            for i in range(4):
                keyframes.write_fcurve(container, path, np.asarray(frames, np.float64)[keep], q[keep, i],
                                       index=i, group="FaceCap Gaze", interpolation=interpolation)
        keyframes.assign_action(obj, action, slot)
        actions.append(action)
    return actions


def _with_columns(result, keep: list[int]):
    """``result`` with only the weight columns ``keep`` (the shapes that are baked)."""
    import dataclasses

    return dataclasses.replace(result, weights=result.weights[:, keep],
                               names=[result.names[j] for j in keep])


def bake_head_pose(scene, obj, cam_obj, result, frames, mode: str, name: str, replace: bool,
                   interpolation: str, whole_frames: bool = False):
    """Key the head (``mode="OBJECT"``) or the camera (``"CAMERA"``) so the solved pose is seen.

    ``M`` maps the rig object's local coordinates to camera-local ones; the object's scale
    converts rig units to scene units. OBJECT: head_world = cam_world · M;
    CAMERA: cam_world = head_world · M⁻¹ (the head stays where it is).
    """
    from mathutils import Matrix

    bpy.context.view_layer.update()        # matrix_world of a just-made camera is stale until then
    s = float(obj.matrix_world.to_scale()[0])
    mats = camera_from_rig_matrices(result.rvecs, result.tvecs, unit_scale=s)
    scale = np.diag([s, s, s, 1.0])
    cam_world = np.array(cam_obj.matrix_world)
    head_world = np.array(obj.matrix_world)
    locs = np.full((len(mats), 3), np.nan)
    quats = np.full((len(mats), 4), np.nan)
    for i, M in enumerate(mats):
        if np.isnan(M).any():
            continue
        M = M @ scale
        world = cam_world @ M if mode == "OBJECT" else head_world @ np.linalg.inv(M)
        loc, rot, _ = Matrix(world.tolist()).decompose()
        locs[i] = loc
        quats[i] = rot
    if whole_frames:                       # keys on whole scene frames, interpolated
        quats = keyframes._continuous_quaternions(quats)
        _, locs = keyframes.whole_frame_samples(frames, locs)
        frames, quats = keyframes.whole_frame_samples(frames, quats)
        quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    target = obj if mode == "OBJECT" else cam_obj
    return keyframes.bake_transform(target, frames, locs, quats, name, replace=replace,
                                    interpolation=interpolation)
