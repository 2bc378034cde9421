"""Landmarks stage: detect 68 landmarks into the clip's tracks, train the performer's AAM."""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from solver.landmarks.aam import AAM, select_training_frames
from solver.errors import FacecapError
from solver.landmarks.io import read_landmarks
from solver.options import parse_frame_list
from solver.take import detect_steps

from .. import scene_io
from ..compat import path_options
from .common import (StepJob, StepOperator, abspath, checked_reader, clip, invoke_with_file_browser, output_path, poll_all, reports_errors, settings, why_busy,
                     why_no_clip, why_no_tracks)


class FACECAP_OT_detect_landmarks(StepOperator, bpy.types.Operator):
    """Detect 68 face landmarks on every frame into the clip as tracking tracks"""

    bl_idname = "facecap.detect_landmarks"
    bl_label = "Detect Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    use_aam: BoolProperty(name="Refine with AAM", default=False,
                          description="Refine every detection with the trained AAM")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_clip)

    def make_job(self, context):
        s = settings(context)
        movie = clip(context)
        checked_reader(movie)
        aam = load_aam(abspath(s.aam_path)) if self.use_aam else None
        gen = detect_steps(scene_io.clip_path(movie), s.detector, aam, eyes=bool(getattr(s, "gaze", True)),
                           scores=float(getattr(s, "network_weight", 0.0)) > 0)

        def finish(track):
            scene_io.write_landmark_tracks(movie, track.frames, track.points)
            if track.eyes is not None:      # the iris centres, for the solve's gaze
                scene_io.write_iris_tracks(movie, track.frames, track.eyes)
            scene_io.store_track_times(movie, track.times)
            scene_io.store_network_scores(movie, track.scores)   # the solve's evidence for quiet shapes
            frames = track.frames
            lost = int(track.lost.sum())
            self.report({"INFO"}, f"{len(frames)} frames, face found on {len(frames) - lost}")
        return StepJob(gen, finish, "Detecting landmarks")


class FACECAP_OT_train_aam(ExportHelper, bpy.types.Operator):
    """Train an active appearance model from the (corrected) landmark tracks"""

    bl_idname = "facecap.train_aam"
    bl_label = "Train AAM"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filepath: StringProperty(name="Save As", subtype="FILE_PATH", options=path_options({"SKIP_SAVE"}),
                             description="Where to write the AAM .npz (default: the AAM path, or beside "
                                         "the .blend)")
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"},
                                description="Files the file browser lists")

    def invoke(self, context, event):
        return invoke_with_file_browser(self, context, settings(context).aam_path, "facecap_aam.npz")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_tracks)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        path = output_path(self, context, s.aam_path, "facecap_aam.npz")   # before the work
        movie = clip(context)
        reader = checked_reader(movie)
        got = scene_io.read_landmark_tracks(movie, int(movie.frame_duration))
        if got is None:
            raise FacecapError("the clip has no FaceCap landmark tracks: run Detect Landmarks first")
        frames, pts = got
        ok = np.flatnonzero(~np.isnan(pts).any(axis=(1, 2)))
        if ok.size < 2:
            raise FacecapError(
                "need landmarks on at least 2 frames to train an AAM")
        if s.aam_frame_list.strip():
            pick = np.array(parse_frame_list(s.aam_frame_list, "AAM training frames")) - 1  # clip frames are 1-based
            bad = [int(f) + 1 for f in pick if f not in set(ok.tolist())]
            if bad:
                raise FacecapError(
                    f"AAM training frames {bad[:8]} have no complete landmarks in the clip")
        else:
            pick = ok[np.asarray(select_training_frames(pts[ok], k=min(s.aam_frames, ok.size)))]
        wanted = set(int(i) for i in pick)
        images = {}
        for fr in reader.frames(limit=int(pick.max()) + 1):
            if fr.index in wanted:
                images[fr.index] = fr.image
        use = [i for i in pick if int(i) in images]
        aam = AAM().fit([images[int(i)] for i in use], pts[use])
        aam.save(path)
        s.aam_path = bpy.path.relpath(path) if bpy.data.filepath else path
        self.report({"INFO"}, f"AAM trained on {len(use)} frames → {path}")




class FACECAP_OT_load_landmark_file(ImportHelper, bpy.types.Operator):
    """Load 68-point landmarks tracked elsewhere (facecap or OpenFace CSV, iBUG .pts, JSON) into the
    clip's tracks, to correct and solve like detected ones"""

    bl_idname = "facecap.load_landmark_file"
    bl_label = "Load Landmark File"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options({"SKIP_SAVE"}),
                             description="The landmark file (frame numbers 0-based, pixels; empty: the "
                                         "Landmark File chosen before)")
    filter_glob: StringProperty(default="*.csv;*.pts;*.json", options={"HIDDEN"},
                                description="Files the file browser lists")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_clip)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        path = abspath(self.filepath) or abspath(s.landmark_file)
        if not path:
            raise FacecapError("choose a landmark file (facecap or OpenFace CSV, iBUG .pts, JSON)")
        movie = clip(context)
        track = read_landmarks(path)
        size = tuple(int(v) for v in movie.size)
        if track.image_size is not None and track.image_size != size:
            raise FacecapError(f"{path}: the landmarks are for {track.image_size[0]}×{track.image_size[1]} "
                               f"images but the clip is {size[0]}×{size[1]}: choose the file made for this video")
        if len(track) and int(track.frames.max()) >= movie.frame_duration:
            raise FacecapError(f"{path}: it has landmarks up to frame {int(track.frames.max())} but the clip has "
                               f"{movie.frame_duration} frames (0-based): choose the file made for this video")
        scene_io.write_landmark_tracks(movie, track.frames, track.points)
        scene_io.store_track_times(movie, track.times)
        if track.scores is not None:       # the file's blendshape scores (else the clip keeps its own)
            scene_io.store_network_scores(movie, track.scores)
        s.landmark_file = bpy.path.relpath(path) if bpy.data.filepath else path
        self.report({"INFO"}, f"{len(track)} frames from {path}, face on {len(track) - int(track.lost.sum())}")


def load_aam(path):
    """The AAM at ``path`` (None for an empty path)."""
    return AAM.load(path) if path else None


CLASSES = (FACECAP_OT_detect_landmarks, FACECAP_OT_load_landmark_file, FACECAP_OT_train_aam)
