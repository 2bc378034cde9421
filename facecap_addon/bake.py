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

from . import keyframes, livelink_io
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
                clip=None) -> dict:
    """Write a :class:`solver.result.TakeResult` into new Actions; returns what was written.

    The shape-key Action also keys the solved head pose as the Live Link Face channels
    ``HeadYaw/HeadPitch/HeadRoll`` (custom properties of the Key, the app's convention:
    :func:`solver.retarget.livelink.head_ypr_to_livelink`) and keeps the take's timing
    (:func:`.livelink_io.tag_action`), so it exports as a Live Link Face take with its head pose.
    With ``clip``, the solved landmarks projected into the image are also written as the
    ``FaceCapFit.*`` tracks (locked, orange): the fit drawn over the footage in the clip editor.

    Shape keys driven by a driver are not keyed (``out["skipped_driven"]`` lists them); a take with
    no solved frame, or whose every shape key is driven, creates nothing and raises
    :class:`solver.errors.FacecapError` (no empty Action is left behind).
    """
    from solver.errors import FacecapError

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
    action = keyframes.bake_shape_keys(obj.data.shape_keys, key_names, result.weights, frames,
                                       action_name, replace=replace, interpolation=interpolation,
                                       channels=take.channels)
    livelink_io.tag_action(action, take)   # tagged solved: prior training from Actions skips it
    store_quality(action, result, frames)
    out = {"action": action, "frames": frames, "skipped_driven": skipped}
    if head_pose in ("OBJECT", "CAMERA"):
        if cam_obj is None:
            cam_obj = setup_blender_camera(scene, result.camera)
        out["pose_action"] = bake_head_pose(scene, obj, cam_obj, result, frames, head_pose,
                                            f"{action_name}_head" if head_pose == "OBJECT"
                                            else f"{action_name}_camera", replace, interpolation)
    return out


def _with_columns(result, keep: list[int]):
    """``result`` with only the weight columns ``keep`` (the shapes that are baked)."""
    import dataclasses

    return dataclasses.replace(result, weights=result.weights[:, keep],
                               names=[result.names[j] for j in keep])


def bake_head_pose(scene, obj, cam_obj, result, frames, mode: str, name: str, replace: bool,
                   interpolation: str):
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
    target = obj if mode == "OBJECT" else cam_obj
    return keyframes.bake_transform(target, frames, locs, quats, name, replace=replace,
                                    interpolation=interpolation)
