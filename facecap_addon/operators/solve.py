"""Solve stage: run the take through the capture session and bake the keys (Esc cancels)."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import IntProperty

from solver.errors import FacecapError
from solver.options import format_frame_list, parse_frame_list
from solver.session import CaptureSession
from solver.take import TakeSource, build_prior

from .. import scene_io
from ..bake import bake_result, driven_warning
from ..controls import CONTROLS_NAME
from ..settings import capture_settings
from .common import (StepJob, StepOperator, abspath, checked_reader, clip, poll_all, reports_errors, rig_object,
                     why_busy, why_no_clip, why_no_landmark_vertices)
from .prior import prior_file


def take_for_clip(movie, props, reader, scores: bool = True) -> TakeSource:
    """The take of a clip: its 68 FaceCap tracks (the user's corrections) and iris tracks when
    present and wanted, else landmarks (and, with gaze, iris centres) detected from the video;
    with ``scores``, the detector's blendshape scores (kept with the clip, or detected)."""
    tracks = scene_io.read_landmark_tracks(movie, int(movie.frame_duration)) if props.use_clip_tracks else None
    size = (int(reader.width), int(reader.height))
    if tracks is None:
        take = TakeSource.from_video(scene_io.clip_path(movie), props.detector, abspath(props.aam_path) or None,
                                     eyes=bool(getattr(props, "gaze", False)),
                                     scores=scores)
        take.fps = float(reader.fps)
        return take
    frames, pts = tracks
    times = scene_io.track_times(movie, frames, float(reader.fps))
    take = TakeSource.from_arrays(pts, times, frames, size, float(reader.fps), movie.name)
    take.scores = scene_io.network_scores(movie) if scores else None   # kept by Detect Landmarks
    eyes = scene_io.read_iris_tracks(movie, len(frames))
    if eyes is not None:        # iris centres stored by Detect Landmarks: the solve's gaze
        take.eyes = {int(f): eyes[i] for i, f in enumerate(frames) if np.isfinite(eyes[i, :, 0]).any()}
    return take


def no_prior_warning(s, has_prior_file: bool) -> str:
    """Why the solve has no prior (empty when it has one), for the report and the Solve panel.
    Without a chosen file the bundled default prior is used (see :func:`prior_line`)."""
    if not s.use_prior:
        return "solving without a prior (Use Prior is off): expect noisier weights, wrong in depth"
    return ""


def prior_line(s, path: str) -> str:
    """The one line naming the prior a solve or actor fit uses ("prior: facecap default (…)")."""
    from solver.prior.default import prior_label

    return prior_label(path or None, s.prior_method, bool(s.use_prior))


def make_solve_job(context, op=None, movie=None, rig_obj=None, action_name: str | None = None) -> StepJob:
    """Validate the inputs and build the solve/bake :class:`StepJob` for the scene settings."""
    scene = context.scene
    s = scene.facecap
    obj = rig_obj or rig_object(context)
    rig, key_names = scene_io.rig_for_object(obj)
    movie = movie or clip(context)
    reader = checked_reader(movie)
    camera = scene_io.camera_from_settings(s, reader.width, reader.height)
    settings = capture_settings(s, float(reader.fps))
    path = prior_file(s) if s.use_prior else ""
    prior = build_prior(rig, path, settings) if s.use_prior else None
    warning = no_prior_warning(s, bool(path)) if prior is None else ""
    if op is not None:
        op.report({"WARNING"}, warning) if warning else op.report({"INFO"}, prior_line(s, path))
    take = take_for_clip(movie, s, reader, scores=settings.uses_network_scores)
    take.neutral_frames = marked_neutral_frames(s)
    take.rest_take = rest_take_for(s, movie)
    gen = CaptureSession(rig, camera, prior, settings).steps(take)
    name = action_name or scene_io.take_name(scene, movie)
    replace, interp, head = s.replace_action, s.interpolation, s.head_pose
    timing, tolerance, controls = s.key_timing, s.key_tolerance, s.key_controls

    def finish(result):
        cam_obj = None
        if head != "NONE":
            cam_obj = scene_io.setup_blender_camera(scene, camera, movie, set_scene=s.camera_sets_scene)
        eyes = [(s.eye_right_object, s.eye_right_bone), (s.eye_left_object, s.eye_left_bone)]
        out = bake_result(scene, obj, key_names, result, name, replace, interp, head, cam_obj, movie,
                          timing, tolerance, CONTROLS_NAME if controls else None,
                          eye_targets=eyes if any(o is not None for o, _ in eyes) else None)
        report = write_quality_beside_blend(result, out["action"].name)
        err = result.mean_reprojection_px
        s.last_error_px = err if np.isfinite(err) else -1.0
        s.last_lost = result.n_lost
        s.status = (f"baked {result.n_frames} frames into '{out['action'].name}' "
                    f"({s.last_lost} lost, mean reprojection {s.last_error_px:.2f} px)"
                    + (f"; {warning}" if warning else "")
                    + (f"; quality report {report[0].name}" if report else "")
                    + (f"; rest from {result.rest_summary(1, 'clip frames')}" if result.neutral_source else "")
                    + ("; solved on the performer's face (actor calibration: "
                       f"mean landmark offset {result.actor_report.offset_mean:.2f})"
                       if result.actor_report is not None else ""))
        if op is not None:
            op.report({"INFO"}, s.status)
            for line in result.warnings + driven_warning(obj, out["skipped_driven"]):
                op.report({"WARNING"}, line)  # frames rejected, nothing solved, a poor fit, drivers
        return out
    return StepJob(gen, finish, f"Solving {name}")


def write_quality_beside_blend(result, action_name: str) -> list:
    """The per-frame quality report (CSV + PNG) beside the saved .blend as ``<Action>.quality.*``
    (nothing for an unsaved file: the numbers are kept on the Action and in the Solve panel)."""
    if not bpy.data.filepath:
        return []
    folder = Path(bpy.data.filepath).parent
    return result.write_quality(folder / f"{bpy.path.clean_name(action_name)}.csv")


def rest_take_for(s, movie) -> TakeSource | None:
    """The Rest Clip's take (its FaceCap tracks, else detected from its video), or None."""
    rest = s.rest_clip
    if rest is None:
        return None
    if rest == movie:
        raise FacecapError(f"Rest Clip '{rest.name}' is the clip being solved; its rest is found in it anyway: "
                           "clear Rest Clip, or choose another clip of the performer at rest")
    if s.neutral_frames.strip():
        raise FacecapError("Neutral Frames mark this clip's own rest and Rest Clip takes it from another clip; "
                           "clear one of them")
    return take_for_clip(rest, s, checked_reader(rest), scores=False)


def marked_neutral_frames(s) -> list[int] | None:
    """The video frames (0-based) of the scene's Neutral Frames (clip frames, 1-based), or None."""
    if not s.neutral_frames.strip():
        return None
    return [f - 1 for f in parse_frame_list(s.neutral_frames, "Neutral Frames")]


def clip_frame_at(scene, movie) -> int:
    """The clip frame (1-based) shown at the scene's current frame."""
    return int(scene.frame_current - movie.frame_start + 1)


class FACECAP_OT_mark_neutral(bpy.types.Operator):
    """Add the clip frame under the playhead to Neutral Frames (the performer's face is at rest here)"""

    bl_idname = "facecap.mark_neutral"
    bl_label = "Mark Neutral Frame"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_clip)

    @reports_errors
    def execute(self, context):
        s = context.scene.facecap
        movie = clip(context)
        frame = clip_frame_at(context.scene, movie)
        if not 1 <= frame <= int(movie.frame_duration):
            raise FacecapError(f"the playhead (scene frame {context.scene.frame_current}) is outside the clip "
                               f"(clip frames 1–{int(movie.frame_duration)}); move it onto a frame of the take")
        marked = set(parse_frame_list(s.neutral_frames, "Neutral Frames")) if s.neutral_frames.strip() else set()
        marked.add(frame)
        s.neutral_frames = format_frame_list(marked, limit=None)
        self.report({"INFO"}, f"neutral frames: {s.neutral_frames}")
        return {"FINISHED"}


class FACECAP_OT_jump_to_frame(bpy.types.Operator):
    """Go to this frame (a frame the quality report flags)"""

    bl_idname = "facecap.jump_to_frame"
    bl_label = "Jump to Frame"

    frame: IntProperty(name="Frame", description="Scene frame to go to")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        context.scene.frame_set(self.frame)
        return {"FINISHED"}


class FACECAP_OT_solve_bake(StepOperator, bpy.types.Operator):
    """Solve the take on the rig and bake shape-key keyframes into a new Action (Esc cancels)"""

    bl_idname = "facecap.solve_bake"
    bl_label = "Solve and Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_clip, why_no_landmark_vertices)

    def make_job(self, context):
        return make_solve_job(context, self)


CLASSES = (FACECAP_OT_solve_bake, FACECAP_OT_jump_to_frame, FACECAP_OT_mark_neutral)
