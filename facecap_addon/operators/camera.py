"""Camera stage: guess, calibrate or load intrinsics; the camera overlay."""

from __future__ import annotations

import bpy

from solver.geometry.camera import Camera, calibrate_checkerboard
from solver.errors import FacecapError

from .. import scene_io
from .common import clip, poll_all, reports_errors, settings, why_no_calibration_clip, why_no_clip


class FACECAP_OT_camera_guess(bpy.types.Operator):
    """Guess intrinsics from the video size (focal length 1.2 × the longer side)"""

    bl_idname = "facecap.camera_guess"
    bl_label = "Guess Intrinsics"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_clip)

    @reports_errors
    def execute(self, context):
        cam = Camera.guess(*clip(context).size)
        scene_io.store_camera(settings(context), cam)
        settings(context).calib_rms = -1.0


class FACECAP_OT_camera_calibrate(bpy.types.Operator):
    """Calibrate the camera from a checkerboard clip"""

    bl_idname = "facecap.camera_calibrate"
    bl_label = "Calibrate from Checkerboard"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_calibration_clip)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        if s.calib_clip is None:
            raise FacecapError(
                "choose the checkerboard clip to calibrate from")
        res = calibrate_checkerboard(scene_io.clip_path(s.calib_clip), pattern=(s.calib_cols, s.calib_rows),
                                     square=s.calib_square)
        scene_io.store_camera(s, res.camera)
        s.calib_rms, s.calib_views = float(res.rms_px), int(res.n_views)
        self.report({"INFO"}, f"calibrated from {res.n_views} views, reprojection error "
                              f"{res.rms_px:.3f} px")


class FACECAP_OT_setup_camera(bpy.types.Operator):
    """Make (or update) a camera with these intrinsics and the video as background: the overlay"""

    bl_idname = "facecap.setup_camera"
    bl_label = "Camera Overlay"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_clip)

    @reports_errors
    def execute(self, context):
        movie = clip(context)
        cam = scene_io.camera_from_settings(settings(context), *movie.size)
        scene_io.setup_blender_camera(context.scene, cam, movie)



CLASSES = (FACECAP_OT_camera_guess, FACECAP_OT_camera_calibrate, FACECAP_OT_setup_camera)
