"""Drive other rigs from a solve: drivers on another mesh's shape keys that read the control
properties ("FaceCap Controls", :mod:`..controls`) by name."""

from __future__ import annotations

import bpy

from ..controls import CONTROLS_NAME, add_drivers_by_name
from .common import poll_all, settings


def why_no_controls(context) -> str:
    obj = bpy.data.objects.get(CONTROLS_NAME)
    if obj is None or not obj.keys():
        return (f"No '{CONTROLS_NAME}' yet: turn on Key Control Properties and Solve and Bake "
                "(or import a take with it)")
    return ""


def why_no_driven_object(context) -> str:
    obj = settings(context).driven_object
    if obj is None:
        return "Choose the mesh to drive (Drive) first"
    if obj.type != "MESH" or obj.data.shape_keys is None:
        return f"{obj.name} has no shape keys to drive"
    return ""


class FACECAP_OT_add_drivers(bpy.types.Operator):
    """Add a driver on every shape key of the chosen mesh whose name matches a FaceCap control
    property (ARKit names in any spelling), so it follows every solved take"""

    bl_idname = "facecap.add_drivers"
    bl_label = "Add Drivers by Name"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_controls, why_no_driven_object)

    def execute(self, context):
        target = settings(context).driven_object
        driven, skipped = add_drivers_by_name(target, bpy.data.objects[CONTROLS_NAME])
        if not driven:
            self.report({"WARNING"}, f"no shape key of {target.name} matches a control property "
                                     f"(names like jawOpen, JawOpen, eyeBlink_L)")
            return {"CANCELLED"}
        text = f"{target.name}: {len(driven)} shape keys driven by {CONTROLS_NAME}"
        if skipped:
            text += f"; no match for {len(skipped)} ({', '.join(skipped[:5])}{' …' if len(skipped) > 5 else ''})"
        settings(context).status = text
        self.report({"INFO"}, text)
        return {"FINISHED"}


CLASSES = (FACECAP_OT_add_drivers,)
