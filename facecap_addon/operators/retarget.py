"""Retarget stage: apply a take onto other rigs through their mappings; mapping JSON and presets."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from solver.errors import FacecapError
from solver.retarget.mapping import Mapping, load_mapping

from .. import livelink_io, retarget_io, rig_io
from ..compat import path_options
from .common import abspath, reports_errors, rig_object, settings
from .livelink import rig_or_reason, take_action


def _has_shape_keys(obj) -> bool:
    return obj is not None and obj.type == "MESH" and bool(rig_io.shape_key_names(obj))


def source_rig(context):
    """The rig whose Action is the source (ACTION mode), else None."""
    if settings(context).retarget_source != "ACTION":
        return None
    return rig_or_reason(context)[0]


def target_objects(context, names: str = "") -> list[bpy.types.Object]:
    """The meshes to retarget onto: ``names`` (comma-separated), else the selected meshes with shape
    keys; never the source rig or a mesh sharing its shape keys."""
    src = source_rig(context)
    src_key = src.data.shape_keys if src is not None else None
    if names.strip():
        objs = []
        for name in (n.strip() for n in names.split(",") if n.strip()):
            obj = bpy.data.objects.get(name)
            if not _has_shape_keys(obj):
                raise FacecapError(f"no mesh with shape keys named {name!r} to retarget onto")
            objs.append(obj)
    else:
        # the view layer's selection: context.selected_objects is empty without a window (batch, tests)
        objs = [o for o in context.view_layer.objects if o.select_get() and _has_shape_keys(o)]
    return [o for o in objs if o is not src and (src_key is None or o.data.shape_keys != src_key)]


def source_take(context) -> livelink_io.KeyedTake:
    """The take to retarget: the rig's Take Action, or the chosen CSV file."""
    s = settings(context)
    if s.retarget_source == "FILE":
        path = abspath(s.retarget_file)
        if not path:
            raise FacecapError("choose the take's CSV file in FaceCap ▸ Retarget & Live Link ▸ Take File")
        return livelink_io.take_from_csv(path, context.scene)
    obj = rig_object(context)
    return livelink_io.take_from_action(take_action(context, obj), obj, context.scene)


def mapping_object(context) -> bpy.types.Object | None:
    """The rig whose mapping the mapping buttons edit: the active mesh, else the face rig."""
    act = context.active_object
    if _has_shape_keys(act):
        return act
    obj = settings(context).rig_object
    return obj if _has_shape_keys(obj) else None


class FACECAP_OT_retarget(bpy.types.Operator):
    """Apply the take (the rig's Action or a CSV file) onto the selected meshes through their shape
    mappings: one new Action each, the source untouched"""

    bl_idname = "facecap.retarget"
    bl_label = "Retarget onto Selected"
    bl_options = {"REGISTER", "UNDO"}

    targets: StringProperty(name="Targets", default="", options={"SKIP_SAVE"},
                            description="Meshes to retarget onto, comma-separated (empty: the selected "
                                        "meshes with shape keys, except the source rig)")
    action_name: StringProperty(name="Action Name", default="", options={"SKIP_SAVE"},
                                description="Name of each new Action; {take} and {target} are replaced "
                                            "(empty: {take}_{target})")
    replace: BoolProperty(name="Replace Existing Actions", default=False,
                          description="Overwrite Actions of the same name (off: new ones are named .001)")

    @classmethod
    def poll(cls, context):
        s = settings(context)
        why = ""
        if s.retarget_source == "ACTION":
            obj, why = rig_or_reason(context)
            if obj is not None and s.source_action is None and livelink_io.default_action(obj) is None:
                why = f"{obj.name}'s shape keys have no Action to retarget: import or solve a take first"
        elif not s.retarget_file:
            why = "choose the take's CSV file (Take File)"
        # The targets are not checked here: a script may name them (targets=…) with nothing selected;
        # execute reports a missing target in one line, and the panel lists the selected ones.
        if why:
            cls.poll_message_set(why)
        return not why

    @reports_errors
    def execute(self, context):
        objs = target_objects(context, self.targets)
        if not objs:
            raise FacecapError("no target: select the meshes with shape keys to retarget onto")
        take = source_take(context)
        outcomes = retarget_io.retarget_onto(take, objs, self.action_name.strip() or None, self.replace,
                                             settings(context).interpolation)
        undriven = any(o.report.undriven_targets for o in outcomes)
        for o in outcomes:
            print(f"FaceCap: {o.summary()}")
        self.report({"WARNING"} if undriven else {"INFO"},
                    f"retargeted {take.n_frames} frames of {take.label}: " + "; ".join(o.summary() for o in outcomes))


class _MappingOperator:
    @classmethod
    def poll(cls, context):
        if mapping_object(context) is None:
            cls.poll_message_set("make a mesh with shape keys active (or choose the face rig)")
            return False
        return True


class FACECAP_OT_save_mapping(_MappingOperator, ExportHelper, bpy.types.Operator):
    """Save the active rig's shape mapping and retarget rules (gain, offset, curve, …) as a mapping JSON"""

    bl_idname = "facecap.save_mapping"
    bl_label = "Save Mapping"
    bl_options = {"REGISTER"}

    filename_ext = ".json"
    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options(),
                             description="Mapping JSON to write")
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"},
                                description="Files the file browser lists")

    def invoke(self, context, event):
        if not self.filepath:
            name = f"{bpy.path.clean_name(mapping_object(context).name)}_mapping.json"
            self.filepath = str(Path(bpy.data.filepath).with_name(name)) if bpy.data.filepath else name
        return ExportHelper.invoke(self, context, event)

    @reports_errors
    def execute(self, context):
        obj = mapping_object(context)
        if not self.filepath:
            raise FacecapError("choose a .json file to write the mapping to")
        path = abspath(self.filepath)
        mapping = retarget_io.mapping_from_object(obj)
        mapping.save(path)
        self.report({"INFO"}, f"{obj.name}: mapping of {len(mapping.targets)} shape keys → {path}")


def _report_applied(op, obj, matched, unmatched, what: str) -> None:
    text = f"{obj.name}: {what} set the rules of {len(matched)} shape keys"
    if unmatched:
        text += f"; not in it: {', '.join(unmatched[:6])}{' …' if len(unmatched) > 6 else ''}"
    op.report({"INFO"}, text)


_ONLY_LISTED = dict(name="Only Listed Shape Keys", default=False,
                    description="Switch off the shape keys the mapping does not list (and on those it lists)")


class FACECAP_OT_load_mapping(_MappingOperator, ImportHelper, bpy.types.Operator):
    """Load a mapping JSON onto the active rig's mapping rows (sources, gain, offset, curve, range)"""

    bl_idname = "facecap.load_mapping"
    bl_label = "Load Mapping"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options(),
                             description="Mapping JSON to read")
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"},
                                description="Files the file browser lists")
    only_listed: BoolProperty(**_ONLY_LISTED)

    @reports_errors
    def execute(self, context):
        obj = mapping_object(context)
        if not self.filepath:
            raise FacecapError("choose a mapping .json file to load")
        mapping = Mapping.load(abspath(self.filepath))
        matched, unmatched = retarget_io.apply_mapping(obj, mapping, self.only_listed)
        _report_applied(self, obj, matched, unmatched, f"mapping {mapping.name!r}")


class FACECAP_OT_apply_mapping_preset(_MappingOperator, bpy.types.Operator):
    """Set the active rig's retarget rules from a built-in mapping preset"""

    bl_idname = "facecap.apply_mapping_preset"
    bl_label = "Apply Mapping Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", description="Built-in shape mapping", items=[
        ("arkit52", "ARKit 52", "Apple ARKit's 52 blendshapes (camelCase)"),
        ("livelinkface", "Live Link Face", "The Live Link Face app's 52 channels (PascalCase)"),
        ("ict-facekit", "ICT-FaceKit", "ICT-FaceKit's 53 shapes (_L/_R, split browInnerUp and cheekPuff)")])
    only_listed: BoolProperty(**_ONLY_LISTED)

    def invoke(self, context, event):
        return self.execute(context)

    @reports_errors
    def execute(self, context):
        obj = mapping_object(context)
        matched, unmatched = retarget_io.apply_mapping(obj, load_mapping(self.preset), self.only_listed)
        _report_applied(self, obj, matched, unmatched, f"preset {self.preset!r}")


CLASSES = (FACECAP_OT_retarget, FACECAP_OT_save_mapping, FACECAP_OT_load_mapping,
           FACECAP_OT_apply_mapping_preset)
