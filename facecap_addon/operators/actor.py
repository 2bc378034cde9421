"""Rig stage, actor calibration: the performer's own face as a new rig object (Fit Actor).

From the clip's 68 landmark tracks (:func:`solver.actor.calibration.fit_actor_from_landmarks`: the
neutral found jointly with the pose and weights of well-spread frames) or from a neutral 3D scan
(:func:`solver.actor.scan.actor_from_scan`: NRICP + deformation transfer). The Blender data (rig, tracks,
camera, prior) is read on the main thread, the fit runs in a worker thread
(:func:`solver.progress.threaded_steps`: progress bar, Esc cancels) and the new object is only created in
the job's ``finish``, so an error or a cancel leaves the file as it was.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from solver.errors import FacecapError, InputFileError
from solver.options import parse_frame_list
from solver.progress import threaded_steps
from solver.take import build_prior

from .. import actor_io, scene_io
from ..settings import capture_settings
from ..compat import path_options
from .common import (StepJob, StepOperator, abspath, clip, make_active, poll_all, rig_object, settings,
                     why_busy, why_no_landmark_vertices, why_no_tracks)
from .prior import prior_file
from .solve import no_prior_warning, prior_line

UNITS = [("AUTO", "Auto", "Found from the size of the scan's landmarks"),
         ("mm", "Millimetres", "The scan is in millimetres"),
         ("cm", "Centimetres", "The scan is in centimetres"),
         ("m", "Metres", "The scan is in metres"),
         ("in", "Inches", "The scan is in inches")]


def clip_take(movie) -> tuple[np.ndarray, np.ndarray, tuple[int, int], float]:
    """``(points (T, 68, 2) px, NaN where lost; times (T,) s; (width, height); fps)`` of the clip's
    FaceCap tracks (the same timing as Solve: the stored frame times, else frame / fps)."""
    tracks = scene_io.read_landmark_tracks(movie, int(movie.frame_duration))
    if tracks is None:
        raise FacecapError(f"{movie.name} has no FaceCap landmark tracks: FaceCap ▸ Landmarks ▸ "
                           "Detect Landmarks (or Load Landmark File) first")
    frames, pts = tracks
    fps = scene_io.clip_fps(movie)
    times = scene_io.track_times(movie, frames, fps)
    return pts, times, (int(movie.size[0]), int(movie.size[1])), fps


def neutral_rows(text: str, points: np.ndarray) -> np.ndarray | None:
    """Clip frames (1-based, as the clip editor shows them) → rows of the take, checked."""
    if not text.strip():
        return None
    frames = np.array(parse_frame_list(text, "Neutral Frames"))
    n = len(points)
    outside = frames[(frames < 1) | (frames > n)]
    if outside.size:
        raise FacecapError(f"Neutral Frames: clip frames {outside[:5].tolist()} are outside the clip (1–{n})")
    rows = frames - 1
    lost = frames[~np.isfinite(points[rows]).all(axis=(1, 2))]
    if lost.size:
        raise FacecapError(f"Neutral Frames: clip frames {lost[:5].tolist()} have no landmarks; pick "
                           "frames where the face is tracked")
    return rows


def _existing_file(path: str, what: str) -> str:
    path = abspath(path)
    if not path:
        raise FacecapError(f"no {what} chosen: choose it in Fit Actor (FaceCap ▸ Rig)")
    if not os.path.isfile(path):
        raise InputFileError(f"{path}: {what} not found")
    return path


def make_actor_job(context, source: str = "CLIP", neutral_frames: str = "", scan_path: str = "",
                   scan_landmarks_path: str = "", scan_units: str = "AUTO", use_for_capture: bool = True,
                   op=None) -> StepJob:
    """Read the Blender data, check it, and build the Fit Actor :class:`StepJob`: a worker-thread
    fit (:func:`solver.progress.threaded_steps`) whose ``finish`` creates the actor object (and, with
    ``use_for_capture``, makes it the Face Rig). Errors in the inputs raise here, before any work."""
    s = settings(context)
    obj = rig_object(context)
    rig, key_names = scene_io.rig_for_object(obj)
    if source == "CLIP":
        work = _clip_work(context, rig, neutral_frames, op)
    else:
        work = _scan_work(rig, scan_path, scan_landmarks_path, scan_units)
    scene, label = context.scene, f"Fitting the actor to {obj.name}"

    def finish(result):
        actor_rig, report = result
        new = actor_io.create_actor_object(scene, obj, actor_rig, key_names)
        make_active(new, bpy.context.view_layer)
        if use_for_capture:
            s.rig_object = new
        summary = "; ".join(line for line in report.summary().splitlines() if line.strip())
        s.status = f"created {new.name}" + (" (now the Face Rig)" if use_for_capture else "")
        if op is not None:
            op.report({"INFO"}, f"{s.status}: {summary}")
        return new
    return StepJob(threaded_steps(work, label), finish, label)


def _clip_work(context, rig, neutral_frames: str, op=None):
    from solver.actor.calibration import fit_actor_from_landmarks

    s = settings(context)
    movie = clip(context)
    pts, times, (w, h), fps = clip_take(movie)
    neutral = neutral_rows(neutral_frames, pts)
    camera = scene_io.camera_from_settings(s, w, h)
    capture = capture_settings(s, fps)
    path = prior_file(s) if s.use_prior else ""
    prior = build_prior(rig, path, capture) if s.use_prior else None
    warning = no_prior_warning(s, bool(path)) if prior is None else ""
    if warning and op is not None:      # without a prior, face shape and held expressions trade freely
        op.report({"WARNING"}, warning.replace("solving", "fitting the actor"))
    elif op is not None:
        op.report({"INFO"}, prior_line(s, path))
    return lambda progress: fit_actor_from_landmarks(rig, pts, camera, prior, neutral, capture,
                                                     times=times, progress=progress)


def _scan_work(rig, scan_path: str, scan_landmarks_path: str, scan_units: str):
    from solver.actor.scan import actor_from_scan

    scan = _existing_file(scan_path, "scan OBJ")
    if not abspath(scan_landmarks_path):
        raise FacecapError("the scan needs its 68 iBUG landmarks: choose Scan Landmarks (a menpo "
                           ".ljson, or a JSON list of 68 points or of 68 scan vertex indices)")
    landmarks = _existing_file(scan_landmarks_path, "scan landmarks file")
    units = None if scan_units == "AUTO" else scan_units
    face = rig.vertex_region("face")
    return lambda progress: actor_from_scan(rig, scan, landmarks, face, units, progress=progress)


class _FitActor(StepOperator):
    """What both Fit Actor buttons share: the dialog, the options, the job."""

    bl_options = {"REGISTER", "UNDO"}
    #: The source this button always fits from (None: the ``source`` property).
    fixed_source: str | None = None

    source: EnumProperty(name="From", default="CLIP", description="What the actor's face is fitted to", items=[
        ("CLIP", "Clip Landmarks", "The loaded clip's 68 landmark tracks (a few seconds with some head rotation)"),
        ("SCAN", "Neutral Scan", "A 3D scan of the performer's neutral face (OBJ) with its 68 landmarks")])
    neutral_frames: StringProperty(
        name="Neutral Frames", default="",
        description="Optional clip frames where the face is neutral, e.g. '1, 40-42' (they help tell "
                    "face shape from a held expression; empty: none)")
    scan_path: StringProperty(name="Scan", subtype="FILE_PATH", options=path_options(),
                              description="The neutral scan as an OBJ mesh (any topology and units)")
    scan_landmarks_path: StringProperty(
        name="Scan Landmarks", subtype="FILE_PATH", options=path_options(),
        description="The scan's 68 iBUG landmarks: menpo .ljson, or a JSON list of 68 points or of "
                    "68 scan vertex indices")
    scan_units: EnumProperty(name="Scan Units", default="AUTO", items=UNITS,
                             description="Units of the scan's coordinates")
    use_for_capture: BoolProperty(name="Use for Capture", default=True,
                                  description="Make the new actor object the Face Rig that Solve animates")

    def draw(self, context):
        layout = self.layout
        source = self.fixed_source or self.source
        if self.fixed_source is None:
            layout.prop(self, "source", expand=True)
        if source == "CLIP":
            layout.prop(self, "neutral_frames")
        else:
            layout.prop(self, "scan_path")
            layout.prop(self, "scan_landmarks_path")
            layout.prop(self, "scan_units")
        layout.prop(self, "use_for_capture")

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._after_dialog = True            # the dialog's OK calls execute: run modal from there
        return context.window_manager.invoke_props_dialog(self, width=420, title=self.bl_label,
                                                          confirm_text="Fit")

    def execute(self, context):
        if getattr(self, "_after_dialog", False) and context.window is not None and not bpy.app.background:
            self._after_dialog = False
            return StepOperator.invoke(self, context, None)      # progress bar, Esc cancels
        return StepOperator.execute(self, context)

    def make_job(self, context) -> StepJob:
        return make_actor_job(context, self.fixed_source or self.source, self.neutral_frames, self.scan_path,
                              self.scan_landmarks_path, self.scan_units, self.use_for_capture, self)


class FACECAP_OT_fit_actor(_FitActor, bpy.types.Operator):
    """Fit the rig to the performer's face seen in the clip's landmark tracks, as a new rig object
    (Esc cancels)"""

    bl_idname = "facecap.fit_actor"
    bl_label = "Fit Actor"

    @classmethod
    def poll(cls, context):
        # the clip's tracks are needed (From: Neutral Scan has its own button, which does not need them)
        return poll_all(cls, context, why_busy, why_no_landmark_vertices, why_no_tracks)


class FACECAP_OT_fit_actor_scan(_FitActor, bpy.types.Operator):
    """Fit the rig to a 3D scan of the performer's neutral face (OBJ + its 68 landmarks), as a new
    rig object (Esc cancels)"""

    bl_idname = "facecap.fit_actor_scan"
    bl_label = "Fit Actor to Scan"
    fixed_source = "SCAN"

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_landmark_vertices)


CLASSES = (FACECAP_OT_fit_actor, FACECAP_OT_fit_actor_scan)
