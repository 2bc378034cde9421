"""Video stage: load a take as a Movie Clip, match the scene to it."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from solver.errors import InputFileError

from .. import scene_io
from ..compat import path_options
from .common import abspath, clip, poll_all, reports_errors, settings, why_busy, why_no_clip


class FACECAP_OT_load_video(ImportHelper, bpy.types.Operator):
    """Load a video as a Movie Clip for FaceCap"""

    bl_idname = "facecap.load_video"
    bl_label = "Load Video"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Video", subtype="FILE_PATH", options=path_options({"HIDDEN"}),
                             description="The video of the performance (or the first image of a "
                                         "numbered image sequence)")
    filter_movie: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"},
                               description="List videos in the file browser")
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"},
                                description="List folders in the file browser")
    set_frame_rate: BoolProperty(name="Set Scene Frame Rate", default=False,
                                 description="Change the scene frame rate to the video's")
    set_frame_range: BoolProperty(name="Set Scene Frame Range", default=False,
                                  description="Change the scene frame range to the video's length")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy)

    @reports_errors
    def execute(self, context):
        if not self.filepath:
            raise InputFileError("no video file chosen")
        loaded = scene_io.load_clip(abspath(self.filepath), context.scene)
        s = settings(context)
        s.clip = loaded
        if self.set_frame_rate or self.set_frame_range:
            scene_io.match_scene_to_clip(context.scene, loaded, self.set_frame_rate,
                                         self.set_frame_range)
        fps = scene_io.clip_fps(loaded)
        scene_fps = context.scene.render.fps / context.scene.render.fps_base
        msg = f"loaded {loaded.name}: {loaded.size[0]}×{loaded.size[1]}, {fps:.3f} fps, " \
              f"{loaded.frame_duration} frames"
        if abs(fps - scene_fps) > 1e-3:
            msg += (f"; scene runs at {scene_fps:.3f} fps: keys will be placed at the true "
                    "video times (use Match Scene to Video to change the scene)")
        self.report({"INFO"}, msg)


class FACECAP_OT_match_scene(bpy.types.Operator):
    """Set the scene frame rate, range and (if ticked) render resolution to the video's (asks first)"""

    bl_idname = "facecap.match_scene"
    bl_label = "Match Scene to Video"
    bl_options = {"REGISTER", "UNDO"}

    set_frame_rate: BoolProperty(name="Frame Rate", default=True,
                                 description="Set the scene frame rate to the video's")
    set_frame_range: BoolProperty(name="Frame Range", default=True,
                                  description="Set the scene frame range to the video's length")
    set_resolution: BoolProperty(name="Resolution", default=False,
                                 description="Set the render resolution to the video's size")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_clip)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self, title="Change the scene to the video?")

    def draw(self, context):
        try:
            movie = clip(context)
        except Exception:                 # noqa: BLE001
            self.layout.label(text="No video loaded")
            return
        sc = context.scene
        self.layout.label(text=f"Video: {scene_io.clip_fps(movie):.3f} fps, {movie.frame_duration} frames")
        self.layout.label(text=f"Scene: {sc.render.fps / sc.render.fps_base:.3f} fps, "
                               f"frames {sc.frame_start}–{sc.frame_end}")
        self.layout.prop(self, "set_frame_rate")
        self.layout.prop(self, "set_frame_range")
        self.layout.prop(self, "set_resolution")

    @reports_errors
    def execute(self, context):
        scene_io.match_scene_to_clip(context.scene, clip(context), self.set_frame_rate,
                                     self.set_frame_range, self.set_resolution)



CLASSES = (FACECAP_OT_load_video, FACECAP_OT_match_scene)
