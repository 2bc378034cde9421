"""UI: a "FaceCap" tab in the 3D View sidebar and the Movie Clip Editor sidebar."""

from __future__ import annotations

import bpy

from solver.options import OPTIONS

from . import overlay, rig_io
from .registration import classes_factory
from .operators import landmark_description
from .operators.common import (PACKED_PRIOR_TEXT, rig_candidate, why_no_clip, why_no_landmark_vertices,
                               why_no_tracks)
from .operators.solve import no_prior_warning, prior_line


def status_line(layout, done: bool, text: str) -> None:
    """The first line of each step's panel: done (✓) or what is missing."""
    row = layout.row()
    row.alert = not done
    row.label(text=text, icon="CHECKMARK" if done else "ERROR")


def has_prior_file(s) -> bool:
    return bool(s.prior_path) or bpy.data.texts.get(PACKED_PRIOR_TEXT) is not None
from .panels_retarget import CLASSES as RETARGET_CLASSES
from .panels_retarget import draw_retarget


def draw_options(layout, s, group: str) -> None:
    """Every capture option of ``group`` (solver.options), in the table's order."""
    col = layout.column(align=True)
    for opt in OPTIONS:
        if opt.group == group:
            col.prop(s, opt.field)


class FACECAP_UL_mapping(bpy.types.UIList):
    """Shape key → solver name rows; edit the solver name to fix the mapping."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "include", text="")
        row.label(text=item.key_name, icon="SHAPEKEY_DATA")
        sub = row.row()
        sub.alert = item.solver_name != item.auto_name
        sub.prop(item, "solver_name", text="", emboss=True)

    def filter_items(self, context, data, propname):
        items = getattr(data, propname)
        flt = [self.bitflag_filter_item] * len(items)
        if self.filter_name:
            needle = self.filter_name.lower()
            flt = [self.bitflag_filter_item if needle in (i.key_name + i.solver_name).lower() else 0
                   for i in items]
        return flt, []


def draw_video(layout, context):
    s = context.scene.facecap
    missing = why_no_clip(context)
    status_line(layout, not missing, missing or "Step 1 done: the take is loaded")
    layout.operator("facecap.load_video", icon="FILE_MOVIE")
    layout.prop(s, "clip")
    if s.clip is not None:
        clip = s.clip
        fps = clip.get("facecap_fps", clip.fps)
        layout.label(text=f"{clip.size[0]}×{clip.size[1]}, {fps:.3f} fps, {clip.frame_duration} frames")
        sc = context.scene
        scene_fps = sc.render.fps / sc.render.fps_base
        if abs(scene_fps - fps) > 1e-3:
            layout.label(text=f"Scene runs at {scene_fps:.3f} fps (keys keep true time)", icon="INFO")
        layout.operator("facecap.match_scene")
    layout.prop(s, "take_name")


def draw_rig(layout, context):
    s = context.scene.facecap
    missing = why_no_landmark_vertices(context)
    status_line(layout, not missing, missing or "Step 2 done: the rig has shape keys and 68 landmark vertices")
    layout.prop(s, "rig_object")
    obj = rig_candidate(context)           # the chosen rig, else the active mesh with shape keys
    row = layout.row(align=True)
    row.operator("facecap.import_obj_set", icon="IMPORT")
    if obj is None:
        return
    if s.rig_object is None:
        layout.label(text=f"Using the active object {obj.name}", icon="INFO")
    if not rig_io.shape_key_names(obj):
        return                             # the status line above says what to pick
    box = layout.box()
    box.label(text="Shape Mapping (key → solver name)")
    box.template_list("FACECAP_UL_mapping", "", obj.facecap, "mapping", obj.facecap, "mapping_index", rows=6)
    row = box.row(align=True)
    row.operator("facecap.refresh_mapping", text="Auto Map").reset = False
    row.operator("facecap.refresh_mapping", text="Reset").reset = True
    box = layout.box()
    lmv = rig_io.get_landmark_vertices(obj)
    done = 0 if lmv is None else int((lmv >= 0).sum())
    box.label(text=f"Landmark Vertices: {done}/68 assigned",
              icon="CHECKMARK" if done == 68 else "VERTEXSEL")
    box.operator("facecap.load_landmark_vertices", icon="FILEBROWSER")
    box.prop(s, "show_landmark_vertices")
    icon = overlay.reference_icon_id()
    if icon:
        box.template_icon(icon_value=icon, scale=9.0)
    col = box.column(align=True)
    col.label(text=landmark_description(s.landmark_step))
    cur = -1 if lmv is None else int(lmv[s.landmark_step])
    col.label(text=f"current vertex: {cur if cur >= 0 else '—'}")
    row = col.row(align=True)
    row.operator("facecap.landmark_step", text="", icon="TRIA_LEFT").delta = -1
    row.prop(s, "landmark_step", text="")
    row.operator("facecap.landmark_step", text="", icon="TRIA_RIGHT").delta = 1
    sub = col.row()
    sub.enabled = obj.mode == "EDIT"
    sub.operator("facecap.assign_landmark", icon="RESTRICT_SELECT_OFF")
    if obj.mode != "EDIT":
        col.label(text="Enter Edit Mode and select a vertex", icon="INFO")
    box = layout.box()
    box.label(text="Actor: the rig fitted to the performer's face")
    row = box.row(align=True)
    row.operator("facecap.fit_actor", text="Fit Actor…", icon="USER")
    row.operator("facecap.fit_actor_scan", text="Fit Actor to Scan…", icon="MESH_DATA")


def draw_landmarks(layout, context):
    s = context.scene.facecap
    missing = why_no_tracks(context)
    status_line(layout, not missing, missing or "Step 3 done: the clip has the 68 landmark tracks")
    draw_options(layout, s, "landmarks")
    if s.detector == "dlib":
        row = layout.row()
        row.alert = True
        row.label(text="dlib's model (iBUG 300-W): non-commercial use only", icon="ERROR")
    layout.operator("facecap.detect_landmarks", icon="TRACKER").use_aam = False
    layout.operator("facecap.load_landmark_file", icon="FILEBROWSER")
    box = layout.box()
    box.label(text="AAM (after correcting tracks)")
    box.prop(s, "aam_frames")
    box.prop(s, "aam_frame_list")
    box.prop(s, "aam_path")
    box.operator("facecap.train_aam", icon="LIGHTPROBE_VOLUME")
    box.operator("facecap.detect_landmarks", text="Re-detect with AAM").use_aam = True
    layout.prop(s, "use_clip_tracks")


def draw_camera(layout, context):
    s = context.scene.facecap
    text = {"GUESS": "Step 4: intrinsics guessed from the video size (calibrate for better depth)",
            "MANUAL": "Step 4 done: intrinsics typed in or calibrated",
            "FILE": "Step 4 done: intrinsics from a camera file"}[s.camera_source]
    missing = why_no_clip(context)
    if missing:
        status_line(layout, False, missing)
    elif s.camera_source == "FILE" and not s.camera_path:
        status_line(layout, False, "Choose the Camera File (or set Intrinsics to Guess)")
    else:
        status_line(layout, True, text)
    layout.prop(s, "camera_source")
    if s.camera_source == "FILE":
        layout.prop(s, "camera_path")
    elif s.camera_source == "MANUAL":
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(s, "fx")
        row.prop(s, "fy")
        row = col.row(align=True)
        row.prop(s, "cx")
        row.prop(s, "cy")
        row = col.row(align=True)
        row.prop(s, "cam_width")
        row.prop(s, "cam_height")
        col.prop(s, "dist")
    else:
        movie = s.clip
        if movie is not None and movie.size[0]:
            from solver.geometry.camera import Camera

            cam = Camera.guess(*movie.size)
            layout.label(text=f"Guess: f = {cam.fx:.0f} px for {movie.size[0]}×{movie.size[1]}", icon="INFO")
    layout.operator("facecap.camera_guess")
    box = layout.box()
    box.label(text="Calibrate from a checkerboard clip")
    box.prop(s, "calib_clip")
    row = box.row(align=True)
    row.prop(s, "calib_cols")
    row.prop(s, "calib_rows")
    box.prop(s, "calib_square")
    box.operator("facecap.camera_calibrate", icon="CAMERA_DATA")
    if s.calib_rms >= 0:
        box.label(text=f"Reprojection error {s.calib_rms:.3f} px ({s.calib_views} views)")
    layout.operator("facecap.setup_camera", icon="OUTLINER_OB_CAMERA")
    layout.prop(s, "camera_sets_scene")


def draw_prior(layout, context):
    s = context.scene.facecap
    warning = no_prior_warning(s, has_prior_file(s))
    done = (f"Step 5 done: prior {s.prior_summary or s.prior_path}" if has_prior_file(s)
            else prior_line(s, "") + " (train or choose one for this performer)")
    status_line(layout, not warning, warning or done)
    layout.prop(s, "use_prior")
    layout.prop(s, "prior_path")
    if s.prior_summary:
        layout.label(text=s.prior_summary)
    row = layout.row(align=True)
    row.operator("facecap.prior_info")
    row.operator("facecap.pack_prior", icon="PACKAGE")
    if bpy.data.texts.get(PACKED_PRIOR_TEXT) is not None:
        layout.label(text="A copy is packed in this .blend", icon="PACKAGE")
    box = layout.box()
    box.prop(s, "prior_source")
    if s.prior_source != "ACTIONS":
        row = box.row(align=True)
        row.prop(s, "prior_inputs")
        row.operator("facecap.choose_prior_inputs", text="", icon="FILEBROWSER")
    if s.prior_source == "MARKERS":
        box.prop(s, "marker_map_path")
    box.operator("facecap.train_prior", icon="OUTLINER_DATA_POINTCLOUD")


def draw_solve(layout, context):
    s = context.scene.facecap
    missing = why_no_clip(context) or why_no_landmark_vertices(context)
    status_line(layout, not missing, missing or "Ready to solve")
    warning = no_prior_warning(s, has_prior_file(s))
    if warning:
        row = layout.row()
        row.alert = True
        row.label(text=warning, icon="ERROR")
    draw_options(layout, s, "solve")
    row = layout.row(align=True)
    row.prop(s, "neutral_frames")
    row.operator("facecap.mark_neutral", text="", icon="ADD")
    layout.prop(s, "rest_clip")
    layout.prop(s, "interpolation")
    layout.prop(s, "key_timing")
    layout.prop(s, "key_tolerance")
    layout.prop(s, "replace_action")
    layout.prop(s, "head_pose")
    if s.head_pose != "NONE":
        layout.prop(s, "camera_object")
        layout.prop(s, "camera_sets_scene")
    if getattr(s, "gaze", False):
        for side in ("right", "left"):
            row = layout.row(align=True)
            row.prop(s, f"eye_{side}_object")
            target = getattr(s, f"eye_{side}_object")
            if target is not None and target.type == "ARMATURE":
                row.prop_search(s, f"eye_{side}_bone", target.data, "bones", text="")
    row = layout.row()
    row.scale_y = 1.5
    row.enabled = not s.running
    row.operator("facecap.solve_bake", icon="ACTION")
    if s.running:
        layout.progress(factor=s.progress, type="BAR", text=s.status or "Working… (Esc cancels)")
    elif s.status:
        layout.label(text=s.status)
    if s.last_error_px >= 0:
        layout.label(text=f"Mean reprojection error {s.last_error_px:.2f} px, {s.last_lost} lost frames")
    box = layout.box()
    box.label(text="Drive other rigs (bones, meshes) by name")
    box.prop(s, "key_controls")
    box.prop(s, "driven_object")
    box.operator("facecap.add_drivers", icon="DRIVER")


def draw_quality(layout, context):
    """The last solve's quality (kept on the rig's Action): summary and the frames to check."""
    from .bake import flagged_scene_frames, stored_quality

    s = context.scene.facecap
    obj = s.rig_object
    key = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    action = key.animation_data.action if key is not None and key.animation_data else None
    layout.operator("facecap.error_heatmap", icon="MOD_VERTEX_WEIGHT")
    quality = stored_quality(action)
    if quality is None:
        layout.label(text="Solve a take to see its per-frame quality here", icon="INFO")
        return
    solved = quality["lost"] == 0
    err = quality["reprojection_mean_px"][solved]
    layout.label(text=f"{action.name}: {int(solved.sum())} solved, {int((~solved).sum())} lost, "
                      f"reprojection mean {err.mean():.2f} px, max {err.max():.2f} px" if err.size
                 else f"{action.name}: no frame solved")
    col = layout.column(align=True)
    col.prop(s, "quality_reprojection_px")
    col.prop(s, "quality_jump_deg")
    col.prop(s, "quality_jump_cm")
    flagged = flagged_scene_frames(quality, s.quality_reprojection_px, s.quality_jump_deg, s.quality_jump_cm)
    if not flagged.size:
        layout.label(text="No frame above the thresholds", icon="CHECKMARK")
        return
    layout.label(text=f"{flagged.size} frames to check:", icon="ERROR")
    grid = layout.grid_flow(columns=4, align=True)
    for f in flagged[:40]:
        grid.operator("facecap.jump_to_frame", text=f"{f:.0f}").frame = int(round(f))
    if flagged.size > 40:
        layout.label(text=f"… and {flagged.size - 40} more")


def draw_advanced(layout, context):
    draw_options(layout, context.scene.facecap, "advanced")


# (key, label, draw function, parent key or None)
SECTIONS = [("VIDEO", "Video", draw_video, None), ("RIG", "Rig", draw_rig, None),
            ("LANDMARKS", "Landmarks", draw_landmarks, None), ("CAMERA", "Camera", draw_camera, None),
            ("PRIOR", "Prior", draw_prior, None), ("SOLVE", "Solve and Bake", draw_solve, None),
            ("QUALITY", "Quality of the Last Solve", draw_quality, "SOLVE"),
            ("ADVANCED", "Advanced Tracker Settings", draw_advanced, "SOLVE"),
            ("RETARGET", "Retarget & Live Link", draw_retarget, None)]
CLIP_SECTIONS = None     # the Movie Clip Editor gets the whole workflow too


def _panel_id(space: str, key: str) -> str:
    return f"FACECAP_PT_{'VIEW3D' if space == 'VIEW_3D' else 'CLIP'}_{key.lower()}"


def _make_panel(space: str, key: str, label: str, draw_fn, parent: str | None, first: bool):
    class _Panel(bpy.types.Panel):
        bl_space_type = space
        bl_region_type = "UI"
        bl_category = "FaceCap"
        bl_label = label
        bl_options = set() if first else {"DEFAULT_CLOSED"}

        def draw(self, context):
            draw_fn(self.layout, context)

    _Panel.__name__ = _panel_id(space, key)
    _Panel.bl_idname = _Panel.__name__
    if parent:
        _Panel.bl_parent_id = _panel_id(space, parent)
    return _Panel


def _panels(space: str, keys=None) -> list:
    sections = [sec for sec in SECTIONS if keys is None or sec[0] in keys]
    return [_make_panel(space, k, lbl, fn, parent, i == 0) for i, (k, lbl, fn, parent) in enumerate(sections)]


PANELS = _panels("VIEW_3D") + _panels("CLIP_EDITOR", CLIP_SECTIONS)  # both: the whole workflow
CLASSES = (FACECAP_UL_mapping, *RETARGET_CLASSES, *PANELS)

register, unregister = classes_factory(CLASSES)
