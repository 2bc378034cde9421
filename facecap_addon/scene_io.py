"""Blender-side conversions used by the operators and the batch: clips, tracks, cameras, mapping.

* Movie Clip ↔ landmarks: 68 tracks ``FaceCap.00`` … ``FaceCap.67`` (iBUG order) in the clip's
  camera tracking object. Marker coordinates are Blender's normalised clip coordinates
  (0..1, origin bottom-left, y up); a marker sits at clip frame = video frame index + 1.
  Solver pixels are OpenCV's (0-based, pixel centres at integers, y down), so
  ``x_n = (x + 0.5) / width`` and ``y_n = 1 − (y + 0.5) / height``. Lost frames have no marker.
* Scene frame rate from a video (integer fps + fps_base for NTSC-style rates).
* Blender camera from intrinsics (lens, sensor, shift) with the clip as background: the overlay, on
  a dedicated FaceCap camera (the scene's camera and render settings only with the user's consent).
"""

from __future__ import annotations

import math
import os
import uuid
from fractions import Fraction
from pathlib import Path

import bpy
import numpy as np

from solver import names as solver_names_mod
from solver.geometry.camera import Camera, load_camera
from solver.errors import FacecapError, InputFileError
from solver.take import open_video_checked

from . import rig_io

TRACK_PREFIX = "FaceCap."
FIT_PREFIX = "FaceCapFit."          # the solved mesh's landmarks, projected: the clip overlay
FIT_COLOR = (1.0, 0.25, 0.1)
N_LANDMARKS = 68


# ------------------------------------------------------------------------------------ clips
def clip_path(clip: bpy.types.MovieClip) -> str:
    return bpy.path.abspath(clip.filepath, library=clip.library)


def load_clip(path: str, scene: bpy.types.Scene | None = None) -> bpy.types.MovieClip:
    """Load a video (or a folder of numbered images, as an image-sequence clip) as a Movie Clip,
    checked with the solver's reader first, so a file Blender cannot decode either fails with a
    clear message instead of a 256×256 empty clip."""
    scene = scene or bpy.context.scene
    reader = open_video_checked(path)
    images = reader.image_files
    source = str(images[0]) if images else str(path)     # Blender loads a sequence from its first image
    clip = bpy.data.movieclips.load(source, check_existing=True)
    if clip.frame_duration <= 0 or tuple(clip.size) == (0, 0):
        bpy.data.movieclips.remove(clip)
        raise InputFileError(f"{path}: Blender cannot decode this video (convert it to H.264 MP4)")
    if images and clip.frame_duration != len(images):
        n = clip.frame_duration
        bpy.data.movieclips.remove(clip)
        raise InputFileError(f"{path}: Blender reads {n} of the folder's {len(images)} images as one "
                             "sequence: name them with one running number (frame_0001.png, …)")
    clip.frame_start = scene.frame_start
    clip["facecap_fps"] = float(reader.fps)
    clip.use_fake_user = True          # kept in the .blend even when no editor shows it
    if scene.active_clip is None:
        scene.active_clip = clip
    return clip


def clip_fps(clip: bpy.types.MovieClip) -> float:
    """Frame rate of the clip's video (the solver reader's, which knows NTSC rates exactly)."""
    fps = clip.get("facecap_fps")
    return float(fps) if fps else float(clip.fps or 30.0)


def fps_to_scene(fps: float) -> tuple[int, float]:
    """``(render.fps, render.fps_base)`` for a rate: 29.97 → (30, 1.001), 25 → (25, 1.0)."""
    frac = Fraction(fps).limit_denominator(1001)
    if frac.denominator == 1:
        return int(frac.numerator), 1.0
    whole = round(fps)
    return int(whole), float(whole / fps)


def match_scene_to_clip(scene: bpy.types.Scene, clip: bpy.types.MovieClip, rate: bool = True,
                        frame_range: bool = True, resolution: bool = False) -> None:
    """Set the scene's frame rate, frame range and/or render resolution to the clip's."""
    size = tuple(clip.size) if resolution else (0, 0)
    match_scene_to_video(scene, clip_fps(clip), clip.frame_duration, size, rate, frame_range)
    clip.frame_start = scene.frame_start


def match_scene_to_video(scene: bpy.types.Scene, fps: float, n_frames: int, size=(0, 0),
                         rate: bool = True, frame_range: bool = True) -> None:
    """Set the scene's frame rate, range (the video's duration in scene frames) and, when ``size``
    is given, the render resolution."""
    if rate:
        scene.render.fps, scene.render.fps_base = fps_to_scene(fps)
    if frame_range:
        duration = n_frames / fps
        length = max(1, int(math.ceil(duration * scene.render.fps / scene.render.fps_base - 1e-6)))
        scene.frame_end = scene.frame_start + length - 1
    w, h = size
    if w and h:
        scene.render.resolution_x, scene.render.resolution_y = int(w), int(h)
        scene.render.resolution_percentage = 100


def take_name(scene: bpy.types.Scene, clip: bpy.types.MovieClip | None, fallback: str = "take") -> str:
    name = scene.facecap.take_name.strip()
    if name:
        return name
    if clip is not None:
        return Path(clip.name).stem or fallback
    return fallback


# ------------------------------------------------------------------------------ clip tracks
def _tracking_tracks(clip):
    return clip.tracking.objects[0].tracks if len(clip.tracking.objects) else clip.tracking.tracks


def landmark_tracks(clip, prefix: str = TRACK_PREFIX) -> list | None:
    """The 68 FaceCap tracks in iBUG order, or None when the clip has none."""
    tracks = _tracking_tracks(clip)
    found = [tracks.get(f"{prefix}{i:02d}") for i in range(N_LANDMARKS)]
    return None if any(t is None for t in found) else found


def write_landmark_tracks(clip, frames, points, prefix: str = TRACK_PREFIX, color=None) -> None:
    """Set the clip's FaceCap tracks to ``points`` (T, 68, 2) pixels at video ``frames`` (T,).

    Existing FaceCap tracks are reused (the RNA cannot delete tracks): their markers are
    replaced, and markers on frames without landmarks are removed (or muted when Blender keeps
    a track's last marker).
    """
    w, h = clip.size
    tracks = _tracking_tracks(clip)
    points = np.asarray(points, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.int64) + 1        # clip frames are 1-based
    lost = np.isnan(points).any(axis=(1, 2))
    norm = np.empty_like(points)
    norm[..., 0] = (points[..., 0] + 0.5) / w
    norm[..., 1] = 1.0 - (points[..., 1] + 0.5) / h
    good = np.flatnonzero(~lost)
    keep = set(int(f) for f in frames[good])
    first = int(frames[good[0]]) if good.size else 1
    for i in range(N_LANDMARKS):
        name = f"{prefix}{i:02d}"
        track = tracks.get(name) or tracks.new(name=name, frame=first)
        track.select = False
        if color is not None:
            track.color = color
            track.use_custom_color = True
            track.lock = True              # an overlay, not something to edit
        markers = track.markers
        for k in good:
            markers.insert_frame(int(frames[k]), co=(float(norm[k, i, 0]), float(norm[k, i, 1])))
        for f in [m.frame for m in markers if m.frame not in keep]:
            if len(markers) > 1:
                markers.delete_frame(f)
        n = len(markers)
        fr = np.empty(n, np.int32)
        markers.foreach_get("frame", fr)
        markers.foreach_set("mute", np.array([int(f) not in keep for f in fr], dtype=bool))


#: The two iris-centre tracks (the performer's right and left eye; :mod:`solver.landmarks.eyes`).
IRIS_TRACKS = ("FaceCapIris.R", "FaceCapIris.L")


def write_iris_tracks(clip, frames, eyes) -> None:
    """Set the clip's two iris tracks to ``eyes`` (T, 2, 3) (x, y pixels and confidence) at video
    ``frames``; an eye without a centre gets no marker (or a muted one: Blender keeps a track's
    last marker). The confidence is not kept (markers have none): a stored centre reads back as 1."""
    eyes = np.asarray(eyes, dtype=np.float64).reshape(-1, 2, 3)
    tracks = _tracking_tracks(clip)
    w, h = clip.size
    frames = np.asarray(frames, dtype=np.int64) + 1        # clip frames are 1-based
    for e, name in enumerate(IRIS_TRACKS):
        good = np.flatnonzero(np.isfinite(eyes[:, e]).all(axis=1))
        if good.size == 0 and tracks.get(name) is None:
            continue
        track = tracks.get(name) or tracks.new(name=name, frame=int(frames[good[0]]))
        track.select = False
        markers = track.markers
        for k in good:
            markers.insert_frame(int(frames[k]), co=(float((eyes[k, e, 0] + 0.5) / w),
                                                     float(1.0 - (eyes[k, e, 1] + 0.5) / h)))
        keep = set(int(f) for f in frames[good])
        for f in [m.frame for m in markers if m.frame not in keep]:
            if len(markers) > 1:
                markers.delete_frame(f)
        for m in markers:
            m.mute = m.frame not in keep


def read_iris_tracks(clip, n_frames: int | None = None) -> np.ndarray | None:
    """(T, 2, 3) iris centres from the clip's iris tracks (NaN rows where an eye has no enabled
    marker; confidence 1), or None when the clip has neither track."""
    tracks = _tracking_tracks(clip)
    found = [tracks.get(name) for name in IRIS_TRACKS]
    if all(t is None for t in found):
        return None
    w, h = clip.size
    n = int(n_frames or clip.frame_duration)
    out = np.full((n, 2, 3), np.nan)
    for e, track in enumerate(found):
        for m in (track.markers if track is not None else []):
            k = m.frame - 1
            if not m.mute and 0 <= k < n:
                out[k, e] = (m.co[0] * w - 0.5, (1.0 - m.co[1]) * h - 0.5, 1.0)
    return out


#: Custom property of a clip holding the true time (s) of each tracked frame, as the landmark
#: source gave it (a variable-rate video, an image folder, a landmark file's time stamps).
TIMES_PROPERTY = "facecap_times"
#: The detector's own blendshape scores kept with the clip (:func:`store_network_scores`).
SCORE_NAMES_PROPERTY, SCORE_FRAMES_PROPERTY, SCORES_PROPERTY = ("facecap_score_names", "facecap_score_frames",
                                                                "facecap_scores")


def store_network_scores(clip, scores) -> None:
    """Keep the detector's own blendshape scores (:class:`solver.landmarks.scores.TakeScores`)
    with the clip, for the solve (None or empty: forget any stored)."""
    for key in (SCORE_NAMES_PROPERTY, SCORE_FRAMES_PROPERTY, SCORES_PROPERTY):
        if key in clip:
            del clip[key]
    if scores is None or not len(scores):
        return
    frames = sorted(scores.by_frame)
    clip[SCORE_NAMES_PROPERTY] = ",".join(scores.names)
    clip[SCORE_FRAMES_PROPERTY] = [int(f) for f in frames]
    clip[SCORES_PROPERTY] = np.concatenate([scores.by_frame[f] for f in frames]).astype(float).tolist()


def network_scores(clip):
    """The scores :func:`store_network_scores` kept with the clip, or None."""
    from solver.landmarks.scores import TakeScores

    names, frames, values = (clip.get(k) for k in (SCORE_NAMES_PROPERTY, SCORE_FRAMES_PROPERTY, SCORES_PROPERTY))
    if not names or frames is None or values is None:
        return None
    names = str(names).split(",")
    values = np.array(list(values), np.float64)
    if values.size != len(frames) * len(names):
        return None              # edited by hand: not trusted
    scores = TakeScores()
    for f, row in zip(list(frames), values.reshape(len(frames), len(names))):
        scores.add(int(f), names, row)
    return scores


def store_track_times(clip, times) -> None:
    """Keep the time (s) of each tracked frame with the clip (see :func:`track_times`)."""
    clip[TIMES_PROPERTY] = [float(t) for t in times]


def track_times(clip, frames: np.ndarray, fps: float) -> np.ndarray:
    """The time (s) of each of ``frames``: as stored with the tracks when they match, else frame / fps."""
    stored = clip.get(TIMES_PROPERTY)
    if stored is not None and len(stored) == len(frames):
        return np.array(list(stored), float)
    return np.asarray(frames, float) / float(fps)


def read_landmark_tracks(clip, n_frames: int | None = None, prefix: str = TRACK_PREFIX):
    """``(frames (T,), points (T, 68, 2) pixels, NaN where a track has no enabled marker)``."""
    tracks = landmark_tracks(clip, prefix)
    if tracks is None:
        return None
    w, h = clip.size
    n = int(n_frames or clip.frame_duration)
    pts = np.full((n, N_LANDMARKS, 2), np.nan)
    for i, track in enumerate(tracks):
        m = len(track.markers)
        fr = np.empty(m, np.int32)
        co = np.empty(2 * m, np.float32)
        mute = np.empty(m, bool)
        track.markers.foreach_get("frame", fr)
        track.markers.foreach_get("co", co)
        track.markers.foreach_get("mute", mute)
        co = co.reshape(m, 2)
        idx = fr - 1
        ok = (~mute) & (idx >= 0) & (idx < n)
        pts[idx[ok], i, 0] = co[ok, 0] * w - 0.5
        pts[idx[ok], i, 1] = (1.0 - co[ok, 1]) * h - 0.5
    lost = np.isnan(pts).any(axis=(1, 2))
    pts[lost] = np.nan
    return np.arange(n), pts


# ------------------------------------------------------------------------------ mapping
#: A mapping row's retarget rule fields (properties.FACECAP_PG_shape_map; see :mod:`.retarget_io`).
RULE_FIELDS = ("sources", "gain", "offset", "curve", "power", "combine", "clamp")


def refresh_mapping(obj: bpy.types.Object, keep_user_edits: bool = True) -> None:
    """Fill ``obj.facecap.mapping`` with one row per shape key and its automatic solver name.

    The solver name is the ARKit name when exactly one ARKit shape matches the key (``eyeBlink_L``
    → ``eyeBlinkLeft``), else the key's own name (``browInnerUp_L`` stays split). Rows the user
    edited keep their edit, and every row keeps its retarget rule (gain, offset, …), unless
    ``keep_user_edits`` is false (Reset).
    """
    keys = rig_io.shape_key_names(obj)
    old = {m.key_name: (m.solver_name, m.auto_name, m.include) for m in obj.facecap.mapping}
    rules = {m.key_name: {f: getattr(m, f) for f in RULE_FIELDS} for m in obj.facecap.mapping}
    auto = auto_solver_names(keys)
    obj.facecap.mapping.clear()
    for k in keys:
        item = obj.facecap.mapping.add()
        item.key_name = k
        item.auto_name = auto[k]
        prev = old.get(k)
        if keep_user_edits and prev is not None and prev[0] and prev[0] != prev[1]:
            item.solver_name, item.include = prev[0], prev[2]
        else:
            item.solver_name = auto[k]
            item.include = prev[2] if (prev is not None and keep_user_edits) else True
        if keep_user_edits and k in rules:
            for f, value in rules[k].items():
                setattr(item, f, value)


def auto_solver_names(keys: list[str]) -> dict[str, str]:
    """Shape key → solver name: the ARKit name when exactly one matches, else the key's own."""
    names_mod = solver_names_mod
    m = names_mod.map_shape_names(names_mod.ARKIT_NAMES, keys)
    out = {}
    for t, k in enumerate(keys):
        src = np.flatnonzero(m.matrix[t])
        if src.size == 1 and np.count_nonzero(m.matrix[:, src[0]]) == 1:
            out[k] = names_mod.ARKIT_NAMES[src[0]]
        else:
            out[k] = k
    return out


def solve_selection(obj: bpy.types.Object) -> tuple[list[str], list[str]]:
    """``(shape keys to solve, their solver names)`` from the object's mapping (auto if empty)."""
    keys = rig_io.shape_key_names(obj)
    if not len(obj.facecap.mapping) or {m.key_name for m in obj.facecap.mapping} != set(keys):
        refresh_mapping(obj)
    rows = [m for m in obj.facecap.mapping if m.include]
    solver_names = [m.solver_name.strip() or m.key_name for m in rows]
    dup = {n for n in solver_names if solver_names.count(n) > 1}
    if dup:
        raise rig_io.RigError(f"{obj.name}: several shape keys map to the solver name(s) "
                              f"{sorted(dup)}: give each a different name in the mapping")
    return [m.key_name for m in rows], solver_names


def rig_for_object(obj: bpy.types.Object):
    """``(Rig with solver names, list of shape-key names in the same order)``."""
    keys, solver_names = solve_selection(obj)
    return rig_io.rig_from_object(obj, keys, solver_names), keys


# ------------------------------------------------------------------------------ camera
def camera_from_settings(settings, width: int, height: int) -> Camera:
    """The solver Camera the scene settings describe for a ``width``×``height`` video (intrinsics
    calibrated at another resolution are rescaled)."""
    if settings.camera_source == "FILE":
        if not settings.camera_path:
            raise FacecapError("camera intrinsics are set to 'File' but no camera file is chosen: "
                               "choose one in FaceCap ▸ Camera, or set Intrinsics to Guess")
        return load_camera(bpy.path.abspath(settings.camera_path)).scaled_to(width, height)
    if settings.camera_source == "MANUAL" and settings.fx > 0 and settings.fy > 0:
        cam = Camera(settings.fx, settings.fy, settings.cx, settings.cy,
                     settings.cam_width or width, settings.cam_height or height, list(settings.dist))
        return cam.scaled_to(width, height)
    return Camera.guess(width, height)


def store_camera(settings, cam) -> None:
    settings.fx, settings.fy, settings.cx, settings.cy = cam.fx, cam.fy, cam.cx, cam.cy
    settings.cam_width, settings.cam_height = cam.width, cam.height
    d = list(cam.dist[:5]) + [0.0] * (5 - min(5, len(cam.dist)))
    settings.dist = d[:5]
    settings.camera_source = "MANUAL"


#: Custom property marking the camera object FaceCap made for itself (reused, never the user's).
CAMERA_TAG = "facecap_camera"
CAMERA_NAME = "FaceCap Camera"


def facecap_camera(scene) -> bpy.types.Object:
    """The scene's dedicated FaceCap camera: the chosen Camera, else the one FaceCap made before
    (tagged), else a new one at the origin looking along +Y. Never the scene's own camera."""
    chosen = scene.facecap.camera_object
    if chosen is not None and chosen.type == "CAMERA":
        return chosen
    for obj in scene.objects:
        if obj.type == "CAMERA" and obj.get(CAMERA_TAG):
            return obj
    data = bpy.data.cameras.new(CAMERA_NAME)
    cam_obj = bpy.data.objects.new(CAMERA_NAME, data)
    cam_obj[CAMERA_TAG] = True
    scene.collection.objects.link(cam_obj)
    cam_obj.location = (0.0, 0.0, 0.0)
    cam_obj.rotation_euler = (math.pi / 2, 0.0, 0.0)   # at the origin, looking along +Y
    return cam_obj


def setup_blender_camera(scene, cam, clip=None, cam_obj=None, set_scene: bool = False) -> bpy.types.Object:
    """The FaceCap camera (:func:`facecap_camera`, or ``cam_obj``) set to the intrinsics, with
    ``clip`` as its background (the overlay).

    Sensor 36 mm along the longer side; lens = f · sensor / longer side; the principal point
    offset becomes lens shift. The scene's camera and render settings are only changed with
    ``set_scene`` (the user's consent): then the FaceCap camera becomes ``scene.camera`` and the
    render resolution and pixel aspect become the video's.
    """
    if cam_obj is None:
        cam_obj = facecap_camera(scene)
    data = cam_obj.data
    w, h = cam.width, cam.height
    longer = max(w, h)
    data.sensor_fit = "HORIZONTAL" if w >= h else "VERTICAL"
    data.sensor_width = data.sensor_height = 36.0
    data.lens = cam.fx * 36.0 / longer
    data.shift_x = (w / 2.0 - (cam.cx + 0.5)) / longer
    data.shift_y = ((cam.cy + 0.5) - h / 2.0) / longer
    data.clip_start, data.clip_end = 0.01, 1000.0
    if set_scene:
        scene.render.resolution_x, scene.render.resolution_y = int(w), int(h)
        scene.render.resolution_percentage = 100
        scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = 1.0, float(cam.fy / cam.fx)
        scene.camera = cam_obj
    if clip is not None:
        data.show_background_images = True
        bg = next((b for b in data.background_images if b.source == "MOVIE_CLIP"), None) \
            or data.background_images.new()
        bg.source = "MOVIE_CLIP"
        bg.clip = clip
        bg.use_camera_clip = False
        bg.alpha = 1.0
        bg.frame_method = "STRETCH"
    scene.facecap.camera_object = cam_obj
    return cam_obj


def camera_advice(scene, cam_obj, cam) -> str:
    """What the user should know to see the overlay through ``cam_obj`` ("" when nothing): the
    camera view only lines up with the video when the render size has the video's shape."""
    r = scene.render
    rw, rh = r.resolution_x * r.pixel_aspect_x, r.resolution_y * r.pixel_aspect_y
    notes = []
    if abs(rw / rh - cam.width / (cam.height * cam.fy / cam.fx)) > 1e-3:     # as set_scene sets it
        notes.append(f"the render size is {r.resolution_x}×{r.resolution_y}, the video's {cam.width}×{cam.height}: "
                     "the overlay lines up only at the video's shape")
    if scene.camera is not cam_obj:
        notes.append(f"the scene camera is {scene.camera.name if scene.camera else 'none'}")
    if not notes:
        return ""
    return (f"{cam_obj.name} is set up; " + "; ".join(notes)
            + " (tick Set Scene Camera and Resolution in FaceCap ▸ Camera to change them)")


def save_blend_atomic(path, compress: bool = False) -> None:
    """Save the open file as ``path`` through a temporary .blend in the same folder + ``os.replace``.

    A crash or a full disk never leaves a half-written ``path``; Blender's ``.blend1`` backup of the
    temporary file is removed too. Raises ``OSError`` if Blender could not write the file.
    """
    path = Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    # A fresh name Blender creates itself (mkstemp would leave the result readable by its owner only).
    tmp = str(path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp.blend"))
    try:
        result = bpy.ops.wm.save_as_mainfile(filepath=tmp, compress=compress, copy=True,
                                             check_existing=False)
        if "FINISHED" not in result or not Path(tmp).is_file():
            raise OSError(f"{path}: Blender could not write the file")
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        Path(tmp + "1").unlink(missing_ok=True)
