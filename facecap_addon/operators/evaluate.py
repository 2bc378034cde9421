"""Evaluation in Blender: the per-vertex error of the solved take against ground truth at one frame,
as a colour attribute "FaceCap Error" on a copy of the rig (the same green → yellow → red gradient
as ``python -m solver evaluate``'s heat maps; grey = outside the evaluated face region)."""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from solver.errors import FacecapError
from solver.evaluation.evaluate import default_regions
from solver.evaluation.ground_truth import read_weights
from solver.evaluation.heatmap import error_colors, nice_vmax
from solver.evaluation.metrics import weight_vertex_errors

from .. import keyframes, scene_io
from ..compat import path_options
from .common import abspath, poll_all, reports_errors, rig_object, why_no_rig

ERROR_LAYER = "FaceCap Error"


def why_no_solved_action(context) -> str:
    reason = why_no_rig(context)
    if reason:
        return reason
    key = rig_object(context).data.shape_keys
    if key.animation_data is None or key.animation_data.action is None:
        return "The rig has no shape-key Action to evaluate: Solve and Bake (or import a take) first"
    return ""


def solved_weights_at(obj, key_names: list[str], frame: float) -> np.ndarray:
    """The rig's shape-key values at a scene frame, from its assigned Action (N,)."""
    key = obj.data.shape_keys
    return keyframes.sample_curves(key.animation_data.action, key_names, [frame], key=key)[0]


def truth_at(path: str, rig, time_s: float) -> np.ndarray:
    """Ground-truth weights (N,) at the take time nearest ``time_s`` (seconds from the take's start)."""
    gt = read_weights(path, rig, role="ground truth", allow_missing=True)
    times = gt.times - gt.times[0]
    k = int(np.argmin(np.abs(times - time_s)))
    half_step = 0.5 * float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    if abs(times[k] - time_s) > half_step + 1e-6:
        raise FacecapError(f"{path}: no ground-truth row at {time_s:.3f} s (it covers 0–{times[-1]:.3f} s): "
                           "go to a frame inside the take")
    return gt.weights[k]


def error_copy(obj, errors: np.ndarray, vmax: float) -> bpy.types.Object:
    """A copy of the rig (new mesh, same shape keys and pose) with the errors as a colour attribute."""
    name = f"{obj.name} {ERROR_LAYER}"
    old = bpy.data.objects.get(name)
    if old is not None and old.get("facecap_error_of") == obj.name:
        bpy.data.objects.remove(old)             # our own previous heat map, not the user's object
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.name = name
    copy["facecap_error_of"] = obj.name
    copy["facecap_error_scale_cm"] = vmax
    for coll in obj.users_collection:
        coll.objects.link(copy)
    mesh = copy.data
    attr = mesh.color_attributes.get(ERROR_LAYER) or mesh.color_attributes.new(ERROR_LAYER, "FLOAT_COLOR", "POINT")
    bgr = error_colors(errors, vmax)
    rgba = np.column_stack([bgr[:, ::-1], np.ones(len(bgr))]).astype(np.float32)
    attr.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attr
    return copy


class FACECAP_OT_error_heatmap(ImportHelper, bpy.types.Operator):
    """Colour a copy of the rig by its per-vertex error against ground-truth weights at the current
    frame (green 0 → red at the scale; grey: outside the face region)"""

    bl_idname = "facecap.error_heatmap"
    bl_label = "Error Heat Map"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Ground Truth", subtype="FILE_PATH", options=path_options(),
                             description="True weights of the take: a Live Link Face CSV or a facecap weights CSV")
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"},
                                description="Files the file browser lists")
    frame: IntProperty(name="Frame", default=-1, description="Scene frame to evaluate (-1: the current frame)")
    scale_cm: FloatProperty(name="Scale (cm)", default=0.0, min=0.0,
                            description="Error shown as red, in rig units (cm for ICT); leave at 0 to "
                                        "choose it from the errors")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_solved_action)

    @reports_errors
    def execute(self, context):
        if not self.filepath:
            raise FacecapError("choose the ground-truth weights (Live Link Face CSV or facecap weights CSV)")
        scene = context.scene
        obj = rig_object(context)
        rig, key_names = scene_io.rig_for_object(obj)
        frame = scene.frame_current if self.frame < 0 else self.frame
        time_s = (frame - scene.frame_start) * scene.render.fps_base / scene.render.fps
        w = solved_weights_at(obj, key_names, frame)
        g = truth_at(abspath(self.filepath), rig, time_s)
        face = default_regions(rig)["face"]
        errors = np.full(rig.n_vertices, np.nan)
        errors[face] = weight_vertex_errors(rig, w[None], g[None], face)[0]
        vmax = self.scale_cm or nice_vmax(errors)
        copy = error_copy(obj, errors, vmax)
        self.report({"INFO"}, f"{copy.name}: frame {frame}, mean error {np.nanmean(errors):.4f} cm over "
                              f"{face.size} face vertices, red = {vmax:g} cm")


CLASSES = (FACECAP_OT_error_heatmap,)
