"""Rig stage: shape mapping, OBJ-set import, the 68 landmark vertices (file or guided picking)."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from solver.names import ARKIT_NAMES
from solver.rig import load_landmark_vertices

from .. import rig_io, scene_io
from ..compat import path_options
from ..rig_io import RigError
from .common import abspath, make_active, poll_all, reports_errors, rig_object, settings, why_busy, why_no_rig

LANDMARK_GROUPS = [
    (range(0, 17), "jaw line, from the face's right ear (image left) round the chin to its left ear"),
    (range(17, 22), "right eyebrow (image left), outer → inner"),
    (range(22, 27), "left eyebrow (image right), inner → outer"),
    (range(27, 31), "nose bridge, top → tip"),
    (range(31, 36), "nose base, right nostril → left nostril"),
    (range(36, 42), "right eye (image left): outer corner, upper lid ×2, inner corner, lower lid ×2"),
    (range(42, 48), "left eye (image right): inner corner, upper lid ×2, outer corner, lower lid ×2"),
    (range(48, 60), "outer lip: right mouth corner, upper lip → left corner, lower lip back"),
    (range(60, 68), "inner lip: right corner, upper inner lip → left corner, lower inner lip"),
]


def landmark_description(i: int) -> str:
    for rng, text in LANDMARK_GROUPS:
        if i in rng:
            return f"{i}: {text} (point {i - rng.start + 1} of {len(rng)})"
    return str(i)



class FACECAP_OT_refresh_mapping(bpy.types.Operator):
    """Match the rig's shape keys to the solver's names (keeps your edits unless reset)"""

    bl_idname = "facecap.refresh_mapping"
    bl_label = "Auto Map Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    reset: BoolProperty(name="Reset Edits", default=False,
                        description="Forget your edits of the solver names and match every shape key again")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_rig)

    @reports_errors
    def execute(self, context):
        obj = rig_object(context)          # (a RigError when it has no shape keys)
        scene_io.refresh_mapping(obj, keep_user_edits=not self.reset)
        arkit = set(ARKIT_NAMES)
        n_arkit = sum(m.solver_name in arkit for m in obj.facecap.mapping)
        self.report({"INFO"}, f"{obj.name}: {len(obj.facecap.mapping)} shape keys, "
                              f"{n_arkit} matched to ARKit names")


class FACECAP_OT_import_obj_set(ImportHelper, bpy.types.Operator):
    """Import a folder of OBJs (neutral + one per expression) as a mesh with shape keys"""

    bl_idname = "facecap.import_obj_set"
    bl_label = "Import OBJ Set"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options=path_options({"HIDDEN", "SKIP_SAVE"}),
                             description="What the file browser points at (the folder is what counts)")
    directory: StringProperty(name="Folder", subtype="DIR_PATH", options=path_options(),
                              description="Folder of the OBJ set: the neutral face and one OBJ per "
                                          "expression (beside it or in expressions/)")
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"},
                                description="List folders in the file browser")
    landmark_file: StringProperty(name="Landmark Vertices", subtype="FILE_PATH", options=path_options(),
                                  description="JSON with the 68 landmark vertex indices (empty: the "
                                              "folder's vertex_indices.json or landmark_vertices.json, if any)")
    scale: FloatProperty(name="Scale", default=0.01, min=1e-6,
                         description="Object scale (0.01: a centimetre rig shown in metres)")
    y_up: BoolProperty(name="Y Up", default=True, description="The OBJs are +Y up (rotate the object)")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy)

    @reports_errors
    def execute(self, context):
        from solver.rig import find_landmark_file

        folder = abspath(self.directory)
        if not folder:
            raise RigError("choose the OBJ set's folder (the neutral OBJ and one OBJ per expression)")
        lmv = abspath(self.landmark_file) or find_landmark_file(folder)
        obj = rig_io.import_obj_set(folder, lmv, up_axis="Y" if self.y_up else "Z", scale=self.scale)
        make_active(obj, context.view_layer)
        settings(context).rig_object = obj
        scene_io.refresh_mapping(obj)
        lmv_note = (f"68 landmark vertices from {Path(lmv).name}" if lmv
                    else "no landmark vertices (FaceCap ▸ Rig ▸ Load Landmark Vertices)")
        self.report({"INFO"}, f"imported {obj.name}: {len(obj.data.vertices)} vertices, "
                              f"{len(rig_io.shape_key_names(obj))} shape keys, {lmv_note}")


class FACECAP_OT_load_landmark_vertices(ImportHelper, bpy.types.Operator):
    """Load the 68 landmark vertex indices from a JSON file"""

    bl_idname = "facecap.load_landmark_vertices"
    bl_label = "Load Landmark Vertices"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="File", subtype="FILE_PATH", options=path_options({"HIDDEN"}),
                             description="JSON with the rig's 68 landmark vertex indices in iBUG order "
                                         "(a list, or ICT-FaceKit's vertex_indices.json)")
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"},
                                description="Files the file browser lists")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_rig)

    @reports_errors
    def execute(self, context):
        obj = rig_object(context)
        lmv = load_landmark_vertices(abspath(self.filepath), len(obj.data.vertices))
        rig_io.set_landmark_vertices(obj, lmv)


def _edit_mesh_selection(obj) -> list[int]:
    """Selected vertex indices of a mesh in Edit Mode (active vertex first)."""
    import bmesh

    bm = bmesh.from_edit_mesh(obj.data)
    sel = [v.index for v in bm.verts if v.select]
    active = bm.select_history.active
    if isinstance(active, bmesh.types.BMVert) and active.index in sel:
        sel.remove(active.index)
        sel.insert(0, active.index)
    return sel


class FACECAP_OT_assign_landmark(bpy.types.Operator):
    """Assign the selected vertex to the current landmark and step to the next unassigned one"""

    bl_idname = "facecap.assign_landmark"
    bl_label = "Assign Selected Vertex"
    bl_options = {"REGISTER", "UNDO"}

    vertex: IntProperty(name="Vertex", default=-1, options={"SKIP_SAVE"},
                        description="Vertex index (-1: the selected vertex in Edit Mode)")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_rig)

    @reports_errors
    def execute(self, context):
        obj = rig_object(context)
        s = settings(context)
        v = self.vertex
        if v < 0:
            if obj.mode != "EDIT":
                raise RigError("enter Edit Mode on the rig and select one vertex")
            sel = _edit_mesh_selection(obj)
            if not sel:
                raise RigError("select one vertex for landmark " + landmark_description(s.landmark_step))
            v = sel[0]
        if v >= len(obj.data.vertices):
            raise RigError(f"vertex {v} does not exist on {obj.name}")
        lmv = rig_io.get_landmark_vertices(obj)
        lmv = np.full(68, -1) if lmv is None else lmv
        lmv[s.landmark_step] = v
        rig_io.set_landmark_vertices(obj, lmv)
        todo = np.flatnonzero(lmv < 0)
        after = todo[todo > s.landmark_step]
        if todo.size:
            s.landmark_step = int(after[0] if after.size else todo[0])
            self.report({"INFO"}, f"next: landmark {landmark_description(s.landmark_step)}")
        else:
            self.report({"INFO"}, "all 68 landmark vertices assigned")


class FACECAP_OT_landmark_step(bpy.types.Operator):
    """Go to another landmark of the guided assignment and select its vertex"""

    bl_idname = "facecap.landmark_step"
    bl_label = "Step Landmark"
    bl_options = {"REGISTER", "UNDO"}

    delta: IntProperty(name="Step", default=1,
                       description="How many landmarks to move: 1 the next, -1 the previous")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_rig)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        s.landmark_step = (s.landmark_step + self.delta) % 68
        obj = rig_object(context)
        lmv = rig_io.get_landmark_vertices(obj)
        if obj.mode == "EDIT" and lmv is not None and lmv[s.landmark_step] >= 0:
            import bmesh

            bm = bmesh.from_edit_mesh(obj.data)
            bm.verts.ensure_lookup_table()
            for vert in bm.verts:
                vert.select = False
            bm.verts[int(lmv[s.landmark_step])].select = True
            bm.select_flush_mode()
            bmesh.update_edit_mesh(obj.data)



CLASSES = (FACECAP_OT_refresh_mapping, FACECAP_OT_import_obj_set, FACECAP_OT_load_landmark_vertices,
           FACECAP_OT_assign_landmark, FACECAP_OT_landmark_step)
