"""Camera stage: guess, calibrate or load intrinsics; the camera overlay."""

from __future__ import annotations

import bpy

from solver.geometry.camera import Camera, calibrate_checkerboard
from solver.errors import FacecapError

from .. import scene_io
from .common import clip, poll_all, reports_errors, settings, why_no_calibration_clip, why_no_clip


class FACECAP_OT_camera_guess(bpy.types.Operator):
    """Copy the intrinsics guessed from the video size (focal length 1.2 × the longer side) into the
    Manual values, to edit them"""

    bl_idname = "facecap.camera_guess"
    bl_label = "Copy Guess to Manual"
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
    """Set up the FaceCap camera with these intrinsics and the video as its background: the overlay
    (the scene's camera and render size only with Set Scene Camera and Resolution)"""

    bl_idname = "facecap.setup_camera"
    bl_label = "Camera Overlay"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_clip)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        movie = clip(context)
        cam = scene_io.camera_from_settings(s, *movie.size)
        cam_obj = scene_io.setup_blender_camera(context.scene, cam, movie, set_scene=s.camera_sets_scene)
        look_through(context, cam_obj)
        advice = scene_io.camera_advice(context.scene, cam_obj, cam)
        self.report({"INFO"}, advice or f"{cam_obj.name} is the scene camera, with the video as background")


def look_through(context, cam_obj) -> None:
    """Show ``cam_obj`` in the 3D View the button was pressed in (that view's own camera: the
    scene's camera stays as it is)."""
    space = getattr(context, "space_data", None)
    if space is None or space.type != "VIEW_3D" or space.region_3d is None:
        return
    if context.scene.camera is not cam_obj:
        space.use_local_camera = True
        space.camera = cam_obj
    space.region_3d.view_perspective = "CAMERA"


CLASSES = (FACECAP_OT_camera_guess, FACECAP_OT_camera_calibrate, FACECAP_OT_setup_camera)
