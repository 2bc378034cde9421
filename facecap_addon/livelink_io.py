"""Live Link Face CSV takes ↔ shape-key Actions; any shape-key Action read back as a take.

A take in Blender is one Action on a rig's Key datablock: one F-curve per shape key plus the Live
Link Face head and eye angles (``HeadYaw`` … ``RightEyeRoll``, radians, in the app's convention) as
F-curves of custom properties of the Key (``key["HeadYaw"]``), so the Action alone exports back
to the same CSV. Timing lives on the Action as custom properties (:func:`tag_action`): the take's
start timecode, and the frame rate and start frame its keys were placed with, so the export
recovers each row's time whatever the scene's frame rate is by then.

* :func:`take_from_csv` — a Live Link Face (or facecap weights) CSV → :class:`KeyedTake`, each row
  at its true time in the scene's frame rate (frame = (t − t0)·fps/fps_base + frame_start).
* :func:`import_livelink_csv` — that take keyed as a new Action on a rig, channels mapped onto its
  shape keys through the rig's mapping (shape key → solver name; :func:`solver.names.map_shape_names`).
* :func:`take_from_action` / :func:`export_livelink_csv` — an Action (keys read with
  ``foreach_get``) → :class:`KeyedTake` → a Live Link Face CSV (``solver.retarget.livelink.write_livelink_csv``,
  atomic; rows resampled to the app's 60 per second unless told otherwise). Curves that share their key times are read exactly; otherwise they are sampled once
  per frame over the keyed range.
* :func:`take_from_result` — a solve's :class:`solver.result.TakeResult` as a take (head pose in
  the app's convention), for the batch and :mod:`.bake`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from solver.errors import FacecapError
from solver.retarget.livelink import (EYE_COLUMNS, HEAD_COLUMNS, LLF_FPS, head_ypr_from_livelink,
                                     head_ypr_to_livelink, read_livelink_csv, write_livelink_csv)
from solver.names import map_shape_names

from . import keyframes, scene_io
from .rig_io import RigError

CHANNELS = HEAD_COLUMNS + EYE_COLUMNS        # Live Link Face's 9 angle columns, in file order
START_PROP = "facecap_start_time"            # timecode (s) of the take's first row
RATE_PROP = "facecap_frame_rate"             # scene frames per second the keys were placed with
FRAME_START_PROP = "facecap_frame_start"     # scene frame of the first row
COUNT_PROP = "facecap_count_column"          # the file's spelling of BlendShapeCount
SOURCE_PROP = "facecap_source"               # where the take came from (file name / Action)
SOLVED_TAG = "facecap_solved"                # FaceCap's own solve output (see bake.SOLVED_TAG)
HEAD_REST_PROP = "facecap_head_rest"         # on a rig object: rotation (wxyz) the head angles turn from


@dataclass
class KeyedTake:
    """A take as arrays placed on scene frames: ``weights[t, i]`` is channel ``names[i]`` at
    ``frames[t]``; ``channels`` are the head/eye angles (name → (T,), Live Link convention).

    ``rate`` and ``frame_start`` are the frame rate and start frame the frames were placed with,
    ``start`` the timecode (seconds) of ``frame_start``; :meth:`times` gives each row's time.
    ``solved`` marks FaceCap's own solves (prior training skips them). ``key_names`` are the shape
    keys the channels were read from (Actions only).
    """

    names: list[str]
    weights: np.ndarray
    frames: np.ndarray
    rate: float
    frame_start: float
    start: float = 0.0
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    count_column: str = "BlendShapeCount"
    label: str = "take"
    solved: bool = False
    key_names: list[str] | None = None
    dropped_rows: int = 0

    @property
    def n_frames(self) -> int:
        return int(self.frames.size)

    def times(self) -> np.ndarray:
        """Seconds since :attr:`start` of every row."""
        return (self.frames - self.frame_start) / self.rate

    def channel_array(self, names) -> np.ndarray:
        """(T, len(names)) of the named channels, zeros where the take has none."""
        return np.column_stack([self.channels.get(n, np.zeros(self.n_frames)) for n in names])


def scene_rate(scene) -> float:
    return scene.render.fps / scene.render.fps_base


# ----------------------------------------------------------------------------- from files
def _increasing_rows(times: np.ndarray) -> np.ndarray:
    """Rows whose time is later than every row before them (Blender keys need increasing frames)."""
    keep = np.ones(times.size, dtype=bool)
    keep[1:] = times[1:] > np.maximum.accumulate(times)[:-1]
    return keep


def take_from_csv(path, scene=None) -> KeyedTake:
    """Read a Live Link Face CSV (or facecap weights CSV) and place its rows on ``scene``'s frames.

    Rows that do not advance in time (a repeated first row) are dropped (``dropped_rows``); on lost
    rows (every weight NaN, in facecap weights CSVs) the head angles are NaN too (not keyed).
    """
    scene = scene or bpy.context.scene
    take = read_livelink_csv(path)
    keep = _increasing_rows(take.times)
    times = take.times[keep]
    rel = times - times[0]
    head = take.head_ypr[keep]
    if take.head_convention == "facecap":
        head = head_ypr_to_livelink(head)
    channels = {n: head[:, i] for i, n in enumerate(HEAD_COLUMNS)}
    if take.head_convention == "livelink" and take.eye_ypr is not None:
        channels.update({n: take.eye_ypr[keep, i] for i, n in enumerate(EYE_COLUMNS)})
    lost = ~np.isfinite(take.weights[keep]).any(axis=1)
    if lost.any():                 # a lost frame is lost for the head too: every curve keys the same rows
        channels = {n: np.where(lost, np.nan, v) for n, v in channels.items()}
    return KeyedTake(
        names=list(take.names), weights=take.weights[keep], frames=keyframes.scene_frames(scene, rel),
        rate=scene_rate(scene), frame_start=float(scene.frame_start), start=float(times[0]),
        channels=channels, count_column=take.count_column or "BlendShapeCount", label=Path(path).stem,
        solved=take.head_convention == "facecap", dropped_rows=int((~keep).sum()))


def take_from_result(result, frames, scene=None, label: str | None = None) -> KeyedTake:
    """A solve's :class:`solver.result.TakeResult` keyed at scene ``frames`` (NaN on lost frames),
    its head pose as Live Link Face ``HeadYaw/HeadPitch/HeadRoll``."""
    scene = scene or bpy.context.scene
    head = head_ypr_to_livelink(result.head_ypr())
    rate = scene_rate(scene)
    frames = np.asarray(frames, dtype=np.float64)
    channels = {n: head[:, i] for i, n in enumerate(HEAD_COLUMNS)}
    eyes = result.livelink_eye_ypr()     # the solved gaze, when the solve had it
    if eyes is not None:
        channels.update({n: eyes[:, i] for i, n in enumerate(EYE_COLUMNS)})
    return KeyedTake(names=list(result.names), weights=np.asarray(result.weights, dtype=np.float64),
                     frames=frames, rate=rate, frame_start=float(frames[0] - result.times[0] * rate),
                     start=0.0, channels=channels, label=label or result.label, solved=True)


def tag_action(action, take: KeyedTake) -> None:
    """Keep the take's timing (and origin) on the Action, so an export restores the timecodes."""
    action[START_PROP] = float(take.start)
    action[RATE_PROP] = float(take.rate)
    action[FRAME_START_PROP] = float(take.frame_start)
    action[COUNT_PROP] = take.count_column
    action[SOURCE_PROP] = take.label
    if take.solved:
        action[SOLVED_TAG] = True


def map_weights(weights: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``weights @ matrix.T`` where a NaN source makes only the targets it drives NaN."""
    uses = (matrix != 0).astype(np.float64)
    finite = np.isfinite(weights)
    out = np.where(finite, weights, 0.0) @ matrix.T
    if not finite.all():
        out[((~finite).astype(np.float64) @ uses.T) > 0] = np.nan
    return out


# ----------------------------------------------------------------------------- import
@dataclass
class ImportResult:
    """What :func:`import_livelink_csv` wrote: the Action, the keys it animates, what matched nothing."""

    action: bpy.types.Action
    take: KeyedTake
    keyed: list[str]
    unkeyed: list[str]
    unused_channels: list[str]
    head_action: bpy.types.Action | None = None

    def summary(self) -> str:
        t = self.take
        text = (f"imported {t.n_frames} rows of {t.label} into '{self.action.name}': "
                f"{len(self.keyed)} shape keys, frames {t.frames[0]:.2f}-{t.frames[-1]:.2f}")
        if self.unkeyed:
            text += f"; no channel for {_short(self.unkeyed)}"
        if t.dropped_rows:
            text += f"; {t.dropped_rows} rows that did not advance in time skipped"
        return text


def _short(names, n: int = 6) -> str:
    return ", ".join(names[:n]) + (f" … ({len(names)})" if len(names) > n else "")


def import_livelink_csv(path, obj, scene=None, action_name: str | None = None, replace: bool = False,
                        interpolation: str = "LINEAR", head_rotation: bool = False) -> ImportResult:
    """Key a Live Link Face CSV as a new Action on ``obj``'s shape keys (and its head/eye channels).

    Live Link names reach the shape keys through the object's mapping (shape key → solver name,
    :func:`.scene_io.solve_selection`): ``EyeBlinkLeft`` keys ``eyeBlink_L``, ``BrowInnerUp`` both
    halves of a split ``browInnerUp_L/_R``. An Action of the same name is kept (the new one is
    ``name.001``) unless ``replace``. ``head_rotation`` also keys the object's rotation from the head
    angles (a second Action, ``<name>_head``).
    """
    scene = scene or bpy.context.scene
    take = take_from_csv(path, scene)
    keys, solver_names = scene_io.solve_selection(obj)
    mapping = map_shape_names(take.names, solver_names)
    driven = mapping.matrix.any(axis=1)
    if not driven.any():
        raise FacecapError(f"{path}: none of its {len(take.names)} channels ({_short(take.names, 4)}) "
                           f"matches a shape key of {obj.name} (solver names {_short(solver_names, 4)}); "
                           "fix the names in FaceCap ▸ Rig ▸ Shape Mapping")
    weights = map_weights(take.weights, mapping.matrix[driven])
    keyed = [k for k, d in zip(keys, driven) if d]
    name = action_name or take.label
    action = keyframes.bake_shape_keys(obj.data.shape_keys, keyed, weights, take.frames, name,
                                       replace=replace, interpolation=interpolation, channels=take.channels)
    tag_action(action, take)
    head_action = key_head_rotation(obj, take, f"{action.name}_head", replace, interpolation) \
        if head_rotation else None
    return ImportResult(action, take, keyed, [k for k, d in zip(keys, driven) if not d],
                        mapping.unmapped_sources, head_action)


def head_quaternions(head_livelink: np.ndarray, rest=None) -> np.ndarray:
    """(T, 4) wxyz object rotations for Live Link head angles: ``rest · Ry(yaw)·Rx(pitch)·Rz(roll)``
    with facecap's yaw/pitch/roll about the rig's own +y/+x/+z (:func:`solver.geometry.rotations.rvec_to_ypr`)."""
    from mathutils import Quaternion

    rest = Quaternion() if rest is None else Quaternion(rest)
    ypr = head_ypr_from_livelink(head_livelink)
    out = np.empty((len(ypr), 4))
    for i, (yaw, pitch, roll) in enumerate(ypr):
        q = rest @ Quaternion((0, 1, 0), yaw) @ Quaternion((1, 0, 0), pitch) @ Quaternion((0, 0, 1), roll)
        out[i] = tuple(q)
    return out


def key_head_rotation(obj, take: KeyedTake, name: str, replace: bool, interpolation: str):
    """Key ``obj``'s rotation from the take's head angles about its rest rotation.

    The rest rotation is the object's rotation the first time a head is keyed on it, kept as the
    custom property ``facecap_head_rest`` (wxyz), so a second take does not turn the head further.
    """
    from mathutils import Quaternion

    stored = obj.get(HEAD_REST_PROP)
    if stored is not None and len(stored) == 4:
        rest = Quaternion(list(stored))
    else:
        rest = obj.matrix_basis.decompose()[1]       # rotation only (rigs are often scaled 0.01)
        obj[HEAD_REST_PROP] = list(rest)
    quats = head_quaternions(take.channel_array(HEAD_COLUMNS), rest)
    return keyframes.bake_transform(obj, take.frames, None, quats, name, replace=replace,
                                    interpolation=interpolation)


# ----------------------------------------------------------------------------- from Actions
def solver_names_for(obj, key_names) -> list[str]:
    """Solver names of shape keys: the object's mapping rows, the automatic match for the rest."""
    rows = {m.key_name: (m.solver_name.strip() or m.key_name) for m in obj.facecap.mapping} if obj else {}
    auto = scene_io.auto_solver_names([k for k in key_names if k not in rows])
    names = [rows.get(k) or auto[k] for k in key_names]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        where = obj.name if obj else "the Action"
        raise RigError(f"{where}: several shape keys map to the solver name(s) {dup}: give each a "
                       "different name in FaceCap ▸ Rig ▸ Shape Mapping")
    return names


def _timing(action, scene) -> tuple[float, float, float]:
    """``(start, rate, frame_start)`` stored on the Action, else the scene's (start 0)."""
    rate = action.get(RATE_PROP)
    rate = float(rate) if rate else scene_rate(scene)
    fs = action.get(FRAME_START_PROP)
    return float(action.get(START_PROP, 0.0)), rate, float(scene.frame_start if fs is None else fs)


def take_from_action(action, obj=None, scene=None) -> KeyedTake:
    """An Action's shape-key (and head/eye channel) keys as a :class:`KeyedTake` under solver names.

    When every curve has its keys on the same frames these are the rows, read exactly;
    otherwise each curve is evaluated once per frame from the first key to the last.
    """
    scene = scene or bpy.context.scene
    key = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    shapes, props = keyframes.read_fcurves(action, key)
    shapes = {n: fc for n, fc in shapes.items() if len(fc.keyframe_points)}
    if key is not None:
        shapes = {n: fc for n, fc in shapes.items() if n in key.key_blocks}
    if not shapes:
        where = f" on {obj.name}'s shape keys: choose that rig as the Face Rig, or" if obj is not None else ":"
        raise FacecapError(f"Action '{action.name}' has no shape-key keyframes{where} choose another "
                           "Take Action")
    props = {n: props[n] for n in CHANNELS if n in props and len(props[n].keyframe_points)}
    curves = list(shapes.values()) + list(props.values())
    keys = [keyframes.fcurve_keys(fc) for fc in curves]
    first = keys[0][0]
    if all(k[0].shape == first.shape and np.array_equal(k[0], first) for k in keys):
        frames, values = first, np.column_stack([k[1] for k in keys])
    else:
        lo = min(k[0][0] for k in keys)
        hi = max(k[0][-1] for k in keys)
        frames = lo + np.arange(int(math.floor(hi - lo + 1e-6)) + 1, dtype=np.float64)
        values = np.array([[fc.evaluate(f) for fc in curves] for f in frames.tolist()]).reshape(
            frames.size, len(curves))
    start, rate, frame_start = _timing(action, scene)
    n = len(shapes)
    key_names = list(shapes)
    return KeyedTake(
        names=solver_names_for(obj, key_names), weights=values[:, :n], frames=frames, rate=rate,
        frame_start=frame_start, start=start,
        channels={name: values[:, n + i] for i, name in enumerate(props)},
        count_column=str(action.get(COUNT_PROP) or "BlendShapeCount"), label=action.name,
        solved=bool(action.get(SOLVED_TAG)), key_names=key_names)


def export_livelink_csv(action, path, obj=None, scene=None, lost: str = "hold", fps: float | None = LLF_FPS):
    """Write a shape-key Action as a Live Link Face CSV (the app's 63 columns, ARKit PascalCase,
    head/eye angles from the Action's channels, zeros where it has none), atomically.

    The rows are resampled at true times to ``fps`` per second (default the app's 60, at which
    Live Link players stream rows; ``None`` writes one row per key / frame, at its own time) and
    the count column is spelt as the current app does (``BlendshapeCount``), whatever the
    imported take had.

    Returns ``(take, mapping)``: the :class:`KeyedTake` written and the
    :class:`solver.names.ShapeMapping` onto the app's channels (its ``unmapped_targets`` were written 0).
    """
    take = take_from_action(action, obj, scene)
    times = take.times()
    if take.start + times[0] < -1e-6:
        raise FacecapError(f"Action '{action.name}' has keys before its start (frame {take.frames[0]:g} < "
                           f"{take.frame_start:g}); a Live Link Face timecode cannot be negative: move "
                           "the keys or the scene's start frame")
    times = np.maximum(times, -take.start)       # float32 frames: a hair before the start is the start
    mapping = write_livelink_csv(path, take.names, take.weights, times,
                                 take.channel_array(HEAD_COLUMNS), take.channel_array(EYE_COLUMNS),
                                 head_convention="livelink", lost=lost, start_time=take.start, fps=fps)
    return take, mapping


def default_action(obj):
    """The Action assigned to ``obj``'s shape keys (None when there is none)."""
    key = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    ad = key.animation_data if key is not None else None
    return ad.action if ad is not None else None
