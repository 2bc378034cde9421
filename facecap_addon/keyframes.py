"""Bulk keyframe writing: solved weights (T, N) → a new Action on a mesh's shape keys.

Blender 4.4+ stores animation in *layered* actions (Action → slots, layers → strips →
channelbags → F-curves); 5.0 removed the legacy ``Action.fcurves``; 4.2–4.3 have only the legacy
path. Every such difference lives in :mod:`.compat`.

Keys are written in bulk (``keyframe_points.add(n)`` + ``foreach_set``): one
``keyframe_insert`` per frame would take minutes for a 10,000-frame take
(``benchmarks/bench_keyframes.py`` measures the bulk path).

Besides shape keys, a take can carry scalar *channels* (Live Link Face's head and eye angles): they
are custom properties of the Key datablock (``key["HeadYaw"]``) keyed in the same Action, so one
Action holds the whole take (:func:`bake_shape_keys` ``channels=``, :func:`read_fcurves`).

Frame timing: a video frame at time ``t`` seconds lands on scene frame
``t · fps / fps_base + frame_start`` (fractional frames allowed), so a 30 fps take in a 24 fps
scene keeps its real timing (:func:`times_to_frames`).
"""

from __future__ import annotations

from typing import Sequence

import bpy
import numpy as np

from . import compat
from .compat import iter_fcurves  # noqa: F401  (part of this module's API)

_INTERPOLATION = {i.identifier: i.value
                  for i in bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items}
_HANDLE = {i.identifier: i.value
           for i in bpy.types.Keyframe.bl_rna.properties["handle_left_type"].enum_items}


def times_to_frames(times, fps: float, fps_base: float = 1.0, frame_start: float = 1.0) -> np.ndarray:
    """Scene frames (float) for video times in seconds: ``t · fps / fps_base + frame_start``."""
    return np.asarray(times, dtype=np.float64) * (float(fps) / float(fps_base)) + float(frame_start)


def scene_frames(scene: bpy.types.Scene, times) -> np.ndarray:
    """:func:`times_to_frames` with the scene's frame rate and start frame."""
    return times_to_frames(times, scene.render.fps, scene.render.fps_base, scene.frame_start)


def shape_key_path(name: str) -> str:
    """F-curve data path of a shape key's value (quotes and backslashes escaped)."""
    return f'key_blocks["{bpy.utils.escape_identifier(name)}"].value'


def property_path(name: str) -> str:
    """F-curve data path of an ID's custom property ``name`` (``'["HeadYaw"]'``)."""
    return f'["{bpy.utils.escape_identifier(name)}"]'


def _unescape(text: str) -> str:
    return text.replace('\\"', '"').replace("\\\\", "\\")


def shape_key_name(data_path: str) -> str | None:
    """The shape key an F-curve data path animates (``key_blocks["jawOpen"].value`` → ``jawOpen``), else None."""
    if data_path.startswith('key_blocks["') and data_path.endswith('"].value'):
        return _unescape(data_path[len('key_blocks["'):-len('"].value')])
    return None


def property_name(data_path: str) -> str | None:
    """The custom property an F-curve data path animates (``["HeadYaw"]`` → ``HeadYaw``), else None."""
    if data_path.startswith('["') and data_path.endswith('"]') and len(data_path) > 4:
        return _unescape(data_path[2:-2])
    return None


#: Where keys go: each video frame's true time (fractional scene frames when the rates differ), or
#: whole scene frames interpolated from the true-time solve.
KEY_TIMINGS = ("TRUE_TIME", "SCENE_FRAMES")


def whole_frame_samples(frames, values) -> tuple[np.ndarray, np.ndarray]:
    """``values`` (T, N) keyed at increasing, possibly fractional ``frames`` (T,), resampled at
    every whole frame they span by linear interpolation between the two nearest samples.

    A whole frame next to a NaN sample (a lost frame) is NaN, unless it falls exactly on a finite
    sample: lost stays lost, and a take already on whole frames comes back unchanged.

    >>> f, v = whole_frame_samples([1.0, 2.25, 3.5], np.array([[0.0], [1.0], [np.nan]]))
    >>> f.tolist(), v.ravel().round(3).tolist()
    ([1.0, 2.0, 3.0], [0.0, 0.8, nan])
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    values = np.asarray(values, dtype=np.float64)
    flat = values.ndim == 1
    values = values.reshape(len(frames), -1)
    if frames.size == 0:
        return frames, values.reshape((0,) if flat else (0, values.shape[1]))
    eps = 1e-6                         # float32 keys: 12.000001 is frame 12
    whole = np.arange(np.ceil(frames[0] - eps), np.floor(frames[-1] + eps) + 1.0)
    left = np.clip(np.searchsorted(frames, whole + eps, side="right") - 1, 0, len(frames) - 1)
    right = np.minimum(left + 1, len(frames) - 1)
    span = frames[right] - frames[left]
    alpha = np.where(span > 0, (whole - frames[left]) / np.where(span > 0, span, 1.0), 0.0)
    on_sample = np.abs(whole - frames[left]) <= eps
    a = alpha[:, None]
    out = (1.0 - a) * values[left] + a * values[right]
    out[on_sample] = values[left[on_sample]]
    return whole, out.ravel() if flat else out


def reduce_keys(frames, values, tolerance: float) -> np.ndarray:
    """Which keys to keep (bool mask) so that linear interpolation between the kept keys
    reproduces every dropped key within ``tolerance`` (in the value's unit): a
    Ramer–Douglas–Peucker pass with the error measured along the value axis, not perpendicular
    to the chord (frames and weights have no common unit). First and last keys are always kept.

    Hand-written: SciPy and OpenCV have no such pass for functions of time (``cv2.approxPolyDP``
    measures perpendicular distance in the plane), and this is a few lines of NumPy.

    >>> reduce_keys(np.arange(5.0), np.array([0.0, 0.1, 0.2, 0.3, 1.0]), 0.01).tolist()
    [True, False, False, True, True]
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    values = np.asarray(values, dtype=np.float64).ravel()
    keep = np.zeros(frames.size, dtype=bool)
    if frames.size <= 2 or not tolerance > 0:
        keep[:] = True
        return keep
    keep[0] = keep[-1] = True
    stack = [(0, frames.size - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        t = (frames[i + 1:j] - frames[i]) / (frames[j] - frames[i])
        err = np.abs(values[i + 1:j] - (values[i] + t * (values[j] - values[i])))
        k = int(np.argmax(err))
        if err[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return keep


# ------------------------------------------------------------------------------- actions
def new_action(name: str, replace: bool = False) -> bpy.types.Action:
    """A fresh Action called ``name``.

    An existing Action of that name is left alone (Blender names the new one ``name.001``)
    unless ``replace`` is true — the user's explicit choice — in which case it is removed first.
    """
    old = bpy.data.actions.get(name)
    if old is not None and replace:
        bpy.data.actions.remove(old)
    return bpy.data.actions.new(name)


def assign_action(id_data: bpy.types.ID, action: bpy.types.Action, slot=None) -> bpy.types.Action | None:
    """Make ``action`` (and ``slot``) the active animation of ``id_data``.

    Returns the Action that was assigned before, if any. It is given a fake user so it is not
    dropped from the file on save once nothing else uses it: the user's earlier animation
    is never lost by baking a new take.
    """
    ad = id_data.animation_data or id_data.animation_data_create()
    previous = ad.action
    if previous is not None and previous != action:
        previous.use_fake_user = True
    ad.action = action
    compat.assign_slot(ad, slot)
    return previous


def write_fcurve(container, data_path: str, frames: np.ndarray, values: np.ndarray, index: int = 0,
                 group: str = "", interpolation: str = "LINEAR", template=None) -> bpy.types.FCurve:
    """One F-curve in ``container`` (:func:`.compat.fcurve_container`) with a key at each
    ``(frame, value)``, written with ``foreach_set``.

    ``template``: an F-curve of the same container written by this function with the same
    ``frames`` and ``interpolation``; where Blender can copy F-curves (:func:`.compat.copy_fcurve`)
    the new curve starts as its copy, so only the values are written (about half the work).
    """
    n = len(frames)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    co[:, 1] = values
    if template is not None and index == 0:
        fc = compat.copy_fcurve(container, template, data_path, group)
        if fc is not None:
            fc.keyframe_points.foreach_set("co", co.ravel())
            if interpolation == "BEZIER":
                fc.update()
            return fc
    fc = compat.new_fcurve(container, data_path, index, group)
    kp = fc.keyframe_points
    kp.add(n)
    flat = co.ravel()
    kp.foreach_set("co", flat)
    kp.foreach_set("interpolation", np.full(n, _INTERPOLATION[interpolation], dtype=np.int32))
    if interpolation == "BEZIER":
        # Automatic handles, computed by fc.update(). LINEAR/CONSTANT keys never use handles, and
        # Blender recomputes auto handles whenever the curve is next edited, so they are not set
        # there (each foreach_set pass costs about as much as writing the keys).
        kp.foreach_set("handle_left_type", np.full(n, _HANDLE["AUTO_CLAMPED"], dtype=np.int32))
        kp.foreach_set("handle_right_type", np.full(n, _HANDLE["AUTO_CLAMPED"], dtype=np.int32))
        fc.update()
    return fc


def _check(frames, values, n_channels: int) -> tuple[np.ndarray, np.ndarray]:
    frames = np.asarray(frames, dtype=np.float64).ravel()
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape != (frames.size, n_channels):
        raise ValueError(f"expected values of shape ({frames.size}, {n_channels}), got {values.shape}")
    if frames.size and np.any(np.diff(frames) <= 0):
        raise ValueError("keyframe times must increase strictly")
    return frames, values


CHANNEL_GROUP = "FaceCap Channels"


def bake_shape_keys(key: bpy.types.Key, names: Sequence[str], weights, frames, action_name: str,
                    replace: bool = False, interpolation: str = "LINEAR",
                    skip_nan: bool = True, channels: dict | None = None,
                    tolerance: float = 0.0) -> bpy.types.Action:
    """Key ``weights`` (T, N) onto shape keys ``names`` of ``key`` at scene ``frames`` (T,).

    Creates a new Action (slot named after the take on 4.4+) and assigns it to the Key
    datablock; the previously assigned Action is kept (fake user). Frames whose weights are
    NaN (lost tracking) are skipped per channel when ``skip_nan``. ``channels`` (name → (T,)
    values) are keyed too, as custom properties of ``key`` (created at 0 when missing).
    ``tolerance`` > 0 drops the keys linear interpolation reproduces within it (:func:`reduce_keys`).
    """
    action = new_action(action_name, replace=replace)
    container, slot = compat.fcurve_container(action, "KEY", action_name)
    write_columns(container, key, names, weights, frames, channels, interpolation, skip_nan, tolerance)
    assign_action(key, action, slot)
    return action


def write_columns(container, id_data, names: Sequence[str], weights, frames, channels: dict | None,
                  interpolation: str = "LINEAR", skip_nan: bool = True, tolerance: float = 0.0,
                  shape_keys: bool = True) -> None:
    """The F-curves of :func:`bake_shape_keys` in ``container``: ``names`` as shape keys of
    ``id_data`` (a Key; ``shape_keys=False``: as its custom properties) and ``channels`` as its
    custom properties."""
    frames, weights = _check(frames, weights, len(names))
    if shape_keys:
        missing = [n for n in names if n not in id_data.key_blocks]
        if missing:
            raise ValueError(f"shape keys {missing} not found on {id_data.name}")
        columns = [(shape_key_path(n), weights[:, j], "Shape Keys") for j, n in enumerate(names)]
    else:
        columns = []
        channels = {**{n: weights[:, j] for j, n in enumerate(names)}, **(channels or {})}
    for name, values in (channels or {}).items():
        values = np.asarray(values, dtype=np.float64).ravel()
        if values.shape != frames.shape:
            raise ValueError(f"channel {name!r} has {values.size} values for {frames.size} frames")
        if name not in id_data.keys():
            id_data[name] = 0.0
        columns.append((property_path(name), values, CHANNEL_GROUP))
    template = None                    # the first curve keyed on every frame (copied for the rest)
    for path, col, group in columns:
        complete = not (skip_nan and np.isnan(col).any())
        keep = np.ones(frames.size, bool) if complete else ~np.isnan(col)
        if tolerance > 0:              # each curve keeps its own keys: nothing to copy
            keep[keep] = reduce_keys(frames[keep], col[keep], tolerance)
            complete = False
        fc = write_fcurve(container, path, frames[keep], col[keep], group=group,
                          interpolation=interpolation, template=template if complete else None)
        if complete and template is None:
            template = fc


def bake_transform(obj: bpy.types.ID, frames, locations=None, quaternions=None, action_name: str = "",
                   replace: bool = False, interpolation: str = "LINEAR") -> bpy.types.Action:
    """Key ``location`` (T, 3) and ``rotation_quaternion`` (T, 4, wxyz) of an object or camera.

    Sets the object's rotation mode to quaternion. Rows with NaN (lost frames) are skipped.
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    action = new_action(action_name or obj.name, replace=replace)
    container, slot = compat.fcurve_container(action, "OBJECT", action.name)
    channels = []
    if locations is not None:
        channels.append(("location", np.asarray(locations, dtype=np.float64), "Object Transforms"))
    if quaternions is not None:
        q = np.asarray(quaternions, dtype=np.float64)
        channels.append(("rotation_quaternion", _continuous_quaternions(q), "Object Transforms"))
        obj.rotation_mode = "QUATERNION"
    for path, arr, group in channels:
        _, arr = _check(frames, arr, arr.shape[1] if arr.ndim == 2 else -1)
        keep = ~np.isnan(arr).any(axis=1)
        for i in range(arr.shape[1]):
            write_fcurve(container, path, frames[keep], arr[keep, i], index=i, group=group,
                         interpolation=interpolation)
    assign_action(obj, action, slot)
    return action


def _continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions stay in the same hemisphere (no spins when
    Blender interpolates component-wise between keys)."""
    q = q.copy()
    prev = None
    for i in range(len(q)):
        if np.isnan(q[i]).any():
            continue
        if prev is not None and np.dot(q[i], prev) < 0:
            q[i] = -q[i]
        prev = q[i]
    return q


def fcurve_keys(fc) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, values)`` of an F-curve's keyframes (``foreach_get``; float64 copies of Blender's float32)."""
    n = len(fc.keyframe_points)
    co = np.empty(2 * n, dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    co = co.reshape(n, 2)
    return co[:, 0].astype(np.float64), co[:, 1].astype(np.float64)


def read_fcurves(action: bpy.types.Action, id_data=None) -> tuple[dict, dict]:
    """``({shape key: F-curve}, {custom property: F-curve})`` of an Action's scalar curves.

    Uses the slot assigned to ``id_data`` when given (4.4+), otherwise every F-curve in the Action.
    """
    shapes, props = {}, {}
    for fc in iter_fcurves(action, id_data):
        if (name := shape_key_name(fc.data_path)) is not None:
            shapes.setdefault(name, fc)
        elif (name := property_name(fc.data_path)) is not None and fc.array_index == 0:
            props.setdefault(name, fc)
    return shapes, props


def read_shape_key_curves(action: bpy.types.Action, key: bpy.types.Key | None = None):
    """``{shape key name: (frames, values)}`` from an Action's ``key_blocks[...]`` F-curves.

    Uses the slot assigned to ``key`` when given (4.4+), otherwise every F-curve in the Action.
    """
    return {name: fcurve_keys(fc) for name, fc in read_fcurves(action, key)[0].items()}


def sample_curves(action: bpy.types.Action, names: Sequence[str], frames, key=None) -> np.ndarray:
    """Evaluate the Action's shape-key curves for ``names`` at ``frames`` → (T, N) (0 where absent)."""
    frames = np.asarray(frames, dtype=np.float64)
    out = np.zeros((frames.size, len(names)))
    by_name = {}
    for fc in iter_fcurves(action, key):
        by_name[fc.data_path] = fc
    for j, name in enumerate(names):
        fc = by_name.get(shape_key_path(name))
        if fc is not None:
            out[:, j] = [fc.evaluate(f) for f in frames]
    return out
