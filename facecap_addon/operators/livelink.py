"""Live Link Face stage: import a CSV take as a shape-key Action, export an Action as a CSV."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from solver.errors import FacecapError
from solver.retarget.livelink import LLF_FPS

from .. import livelink_io
from ..compat import path_options
from .common import abspath, check_operator_output, reports_errors, rig_object, settings


def rig_or_reason(context) -> tuple[bpy.types.Object | None, str]:
    """``(face rig, "")``, or ``(None, why not)`` for an operator's poll message."""
    try:
        return rig_object(context), ""   # (rig_object already refuses a mesh with no shape keys)
    except FacecapError as exc:
        return None, str(exc)


def take_action(context, obj) -> bpy.types.Action:
    """The Take Action of the panel, else the Action on the rig's shape keys."""
    action = settings(context).source_action or livelink_io.default_action(obj)
    if action is None:
        raise FacecapError(f"{obj.name}'s shape keys have no Action: choose a Take Action in FaceCap ▸ "
                           "Retarget & Live Link, or import / solve a take first")
    return action


def _default_csv(context, stem: str) -> str:
    name = f"{bpy.path.clean_name(stem)}.csv"
    return str(Path(bpy.data.filepath).with_name(name)) if bpy.data.filepath else name


class FACECAP_OT_import_livelink(ImportHelper, bpy.types.Operator):
    """Import a Live Link Face CSV take as a new shape-key Action on the face rig, each row at its
    true time (head and eye angles kept as channels of the Action)"""

    bl_idname = "facecap.import_livelink"
    bl_label = "Import Live Link Face CSV"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options(),
                             description="Live Link Face CSV take (or a facecap weights CSV)")
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"},
                                description="Files the file browser lists")
    action_name: StringProperty(name="Action Name", default="", options={"SKIP_SAVE"},
                                description="Name of the new Action (empty: the file's name)")
    replace: BoolProperty(name="Replace Existing Action", default=False,
                          description="Overwrite an Action of the same name (off: the new one is "
                                      "named .001)")
    head_rotation: BoolProperty(name="Key Head Rotation", default=False,
                                description="Also key the rig object's rotation from the take's head "
                                            "angles (a second Action, <name>_head)")

    @classmethod
    def poll(cls, context):
        obj, why = rig_or_reason(context)
        if obj is None:
            cls.poll_message_set(why)
        return obj is not None

    @reports_errors
    def execute(self, context):
        obj = rig_object(context)
        s = settings(context)
        if not self.filepath:
            raise FacecapError("choose a Live Link Face CSV file to import")
        res = livelink_io.import_livelink_csv(abspath(self.filepath), obj, context.scene,
                                              self.action_name.strip() or None, self.replace,
                                              s.interpolation, self.head_rotation)
        s.source_action = res.action
        self.report({"WARNING"} if res.unkeyed else {"INFO"}, res.summary())


class FACECAP_OT_export_livelink(ExportHelper, bpy.types.Operator):
    """Write the Take Action (or the rig's current shape-key Action) as a Live Link Face CSV: the
    app's 63 columns, ARKit names, head and eye angles, the take's own timecodes, 60 rows per second"""

    bl_idname = "facecap.export_livelink"
    bl_label = "Export Live Link Face CSV"
    bl_options = {"REGISTER"}

    filename_ext = ".csv"
    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options(),
                             description="CSV file to write (replaced atomically)")
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"},
                                description="Files the file browser lists")
    rate: EnumProperty(
        name="Rows per Second",
        items=[("APP", f"{LLF_FPS:g} fps (Live Link Face)",
                f"One row every 1/{LLF_FPS:g} s, as the app records: Live Link players stream rows at this "
                "rate whatever the timecodes say, so a take at another rate would play too fast or slow"),
               ("SOURCE", "Take's Own Rate", "One row per key of the Take Action, at its own time"),
               ("CUSTOM", "Custom", "Rows at the rate set below")],
        default="APP", description="How many rows per second the file has (keys between video frames "
                                   "are interpolated at their true times)")
    custom_fps: FloatProperty(name="Custom Rate", default=LLF_FPS, min=1.0, max=1000.0,
                              description="Rows per second of the file when Rows per Second is Custom")

    @classmethod
    def poll(cls, context):
        obj, why = rig_or_reason(context)
        if obj is not None and settings(context).source_action is None \
                and livelink_io.default_action(obj) is None:
            obj, why = None, f"{obj.name}'s shape keys have no Action: import or solve a take first"
        if obj is None:
            cls.poll_message_set(why)
        return obj is not None

    def invoke(self, context, event):
        if not self.filepath:
            obj = rig_object(context)
            self.filepath = _default_csv(context, take_action(context, obj).name)
        return ExportHelper.invoke(self, context, event)

    def fps(self) -> float | None:
        """Rows per second the file is written at (``None``: the Action's own keys)."""
        return {"APP": LLF_FPS, "SOURCE": None}.get(self.rate, self.custom_fps)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "rate")
        if self.rate == "CUSTOM":
            layout.prop(self, "custom_fps")

    @reports_errors
    def execute(self, context):
        obj = rig_object(context)
        action = take_action(context, obj)
        if not self.filepath:
            raise FacecapError("choose a CSV file to write")
        path = check_operator_output(abspath(self.filepath), "Live Link export", (".csv",))
        fps = self.fps()
        take, mapping = livelink_io.export_livelink_csv(action, path, obj, context.scene, fps=fps)
        rate = "one row per key" if fps is None else f"{fps:g} rows/s"
        text = f"wrote {take.n_frames} frames of '{action.name}' to {path} ({rate})"
        if mapping.unmapped_targets:
            text += f" ({len(mapping.unmapped_targets)} Live Link channels no shape key drives, written 0)"
        self.report({"INFO"}, text)


CLASSES = (FACECAP_OT_import_livelink, FACECAP_OT_export_livelink)
