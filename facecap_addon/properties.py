"""Settings stored in the .blend: ``scene.facecap`` (take, camera, prior, solve) and
``object.facecap`` (shape-name mapping of a rig). The 68 landmark vertices are an int-array
custom property on the rig object (see :mod:`.rig_io`)."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from .compat import path_options
from .registration import classes_factory, remove_pointer
from solver.options import CHOICES, OPTIONS, blender_description, default, field_type
from solver.evaluation.quality import JUMP_THRESHOLD, REPROJECTION_THRESHOLD_PX

# Display names of the capture options' choices (the values themselves are the solver's:
# solver.options.CHOICES; a test checks both agree).
ENUM_ITEMS = {
    "detector": [
        ("mediapipe", "MediaPipe", "MediaPipe Face Mesh mapped to 68 points (Apache-2.0; bundled; the default)"),
        ("dlib", "dlib 68 (non-commercial)", "dlib's 68-point predictor: its model (iBUG 300-W) is licensed "
                                             "for NON-COMMERCIAL use only; choose its file in the preferences"),
    ],
    "jaw_mode": [
        ("fixed", "Fixed Vertices", "Jaw landmarks on fixed vertices (default: a turning head does "
                                    "not read as an opening jaw)"),
        ("downweight", "Down-weighted", "Jaw landmarks count less (they slide on the silhouette)"),
        ("contour", "Silhouette", "Jaw landmarks move to the silhouette vertex nearest their point "
                                  "(fits the jaw line closest, but the weights follow head turns)"),
    ],
    "prior_method": [
        ("facecap", "FaceCap Default", "Gaussian prior from the captures + a temporal term (chosen by "
                                       "the closed-loop benchmark)"),
        ("paper", "Paper (λ/P)", "The paper's λ/P(α) with the KDE density"),
        ("neglog", "−λ log P", "Negative log of the KDE density"),
        ("gaussian", "Gaussian", "Mahalanobis prior from the captures' covariance, no temporal term"),
        ("ridge", "Ridge", "λ‖α‖²: needs no prior file"),
    ],
    "actor_calibration": [
        ("off", "Off", "Solve with the rig's own face"),
        ("online", "First Seconds", "Learn the performer's face during the first seconds, then hold it "
                                    "(those frames are solved again with it)"),
        ("take", "Whole Take", "Learn the performer's face from the whole take first, then solve"),
    ],
    "smoothing": [
        ("fixed-interval", "Whole Take (Zero Lag)", "Smooth landmarks and head pose forward and back over "
                                                    "the whole take: blinks and jaw drops are not delayed "
                                                    "(default for Solve and Bake)"),
        ("causal", "Live (Causal)", "Smooth forward only, frame by frame, as a live capture must: peaks "
                                    "come up to 1–2 frames late"),
    ],
    "neutral_calibration": [
        ("auto", "Performer's Rest", "Make the performer's resting face the rig's neutral before reading "
                                     "expressions: the Neutral Frames you mark, else the rest found in the "
                                     "take (default)"),
        ("off", "Rig's Neutral", "Read expressions against the rig's own neutral (a face that is not the "
                                 "rig's then rests with held expressions)"),
    ],
}


def option_property(opt):
    """The Blender property of one capture option (name, tooltip, default and limits from
    ``solver.options``)."""
    field = opt.field
    kind, value = field_type(field), default(field)
    common = dict(name=opt.blender_label, description=blender_description(field))
    if field in CHOICES:
        return EnumProperty(items=ENUM_ITEMS[field], default=value, **common)
    if kind is bool:
        return BoolProperty(default=value, **common)
    limits = {}
    if opt.minimum is not None:
        limits["min"] = opt.minimum if kind is float else int(opt.minimum)
    if opt.soft_maximum is not None:
        limits["soft_max"] = opt.soft_maximum if kind is float else int(opt.soft_maximum)
    if opt.maximum is not None:       # the same hard limit the command line checks (solver.options)
        limits["max"] = opt.maximum if kind is float else int(opt.maximum)
    value = opt.none_value if value is None else value
    if kind is int:
        return IntProperty(default=int(value), **limits, **common)
    precision = 6 if 0 < abs(value) < 0.01 else 3
    return FloatProperty(default=value, precision=precision, **limits, **common)


def _is_rig(_self, obj) -> bool:
    """Only meshes with shape keys can be picked as the face rig."""
    return obj.type == "MESH" and obj.data.shape_keys is not None


def _has_shape_keys(_self, obj) -> bool:
    return obj.type == "MESH" and obj.data.shape_keys is not None


def _is_camera(_self, obj) -> bool:
    return obj.type == "CAMERA"


def _is_shape_key_action(_self, action) -> bool:
    from .compat import action_id_types

    return "KEY" in action_id_types(action)


def _eye_object(side: str):
    """The Object property of the performer's ``side`` ("right"/"left") eye (same text for both)."""
    return PointerProperty(
        type=bpy.types.Object, name=f"{side.title()} Eye",
        description=f"The performer's {side} eye: an object, or an armature with the bone below, "
                    "keyed with the solved gaze (rotation from its current pose; empty: not keyed)")


def _eye_bone(side: str):
    """The bone-name property that goes with :func:`_eye_object`."""
    return StringProperty(name="Bone", default="",
                          description=f"Bone of the {side}-eye armature (empty: the object itself)")


class FACECAP_PG_shape_map(bpy.types.PropertyGroup):
    """One shape key of the rig and the solver name it is solved as."""

    key_name: StringProperty(name="Shape Key", description="Shape key on the mesh")
    solver_name: StringProperty(
        name="Solver Name",
        description="Name the solver and the prior know this shape by (ARKit name when one "
                    "matches); edit to fix the mapping")
    auto_name: StringProperty(name="Automatic Match", description="What the automatic mapping chose")
    include: BoolProperty(name="Solve", default=True,
                          description="Solve, import and retarget this shape key (off: leave it alone)")
    # --- retarget rule of this shape key (solver.retarget.mapping.Rule; saved/loaded as mapping JSON)
    sources: StringProperty(
        name="Sources", default="",
        description="Source channels that drive this shape key when a take is retargeted onto the "
                    "rig, separated by commas (any naming: eyeBlinkLeft, EyeBlinkLeft, eyeBlink_L); "
                    "empty: the solver name")
    gain: FloatProperty(name="Gain", default=1.0, soft_min=0.0, soft_max=2.0,
                        description="Retarget: the driving value is multiplied by this")
    offset: FloatProperty(name="Offset", default=0.0, soft_min=-1.0, soft_max=1.0,
                          description="Retarget: added after the gain")
    curve: EnumProperty(name="Curve", default="LINEAR", description="Retarget: response curve on 0..1 "
                        "before gain and offset", items=[
                            ("LINEAR", "Linear", "Unchanged"),
                            ("EASE", "Ease", "Smoothstep 3x²−2x³: slow start and end"),
                            ("EASE_IN", "Ease In", "x²: small values are damped"),
                            ("EASE_OUT", "Ease Out", "1−(1−x)²: small values are boosted"),
                            ("POWER", "Power", "xᵖ with the power below")])
    power: FloatProperty(name="Power", default=2.0, min=0.01, soft_max=5.0,
                         description="Retarget: exponent p of the Power curve")
    combine: EnumProperty(name="Combine", default="MEAN", description="Retarget: how several source "
                          "channels driving this shape key are merged", items=[
                              ("MEAN", "Mean", "Average of the channels (a split pair onto one shape)"),
                              ("MAX", "Max", "The strongest channel"),
                              ("SUM", "Sum", "Sum of the channels")])
    clamp: BoolProperty(name="Clamp", default=True,
                        description="Retarget: clamp the value to the shape key's slider range "
                                    "(Range Min/Max)")


class FACECAP_PG_rig(bpy.types.PropertyGroup):
    """Per-object rig settings."""

    mapping: CollectionProperty(type=FACECAP_PG_shape_map,
                                description="Which solver name each shape key is solved as")
    mapping_index: IntProperty(default=0, description="Active row of the shape mapping")
    retarget_report: StringProperty(
        name="Last Retarget", default="",
        description="What the last retarget onto this rig drove, and which shape keys nothing drove")


class FACECAP_PG_scene(bpy.types.PropertyGroup):
    """Per-scene FaceCap settings."""

    # --- take
    clip: PointerProperty(type=bpy.types.MovieClip, name="Video Clip",
                          description="Movie Clip of the performance")
    take_name: StringProperty(name="Take", description="Name of the Action / slot to bake into "
                              "(default: the clip's name)")
    neutral_frames: StringProperty(
        name="Neutral Frames", default="",
        description="Clip frames where the performer's face is at rest, e.g. '1-16, 240': Neutral "
                    "Calibration takes them as the rig's neutral and actor calibration holds them at "
                    "weight 0 (empty: the rest is found automatically)")
    rest_clip: PointerProperty(
        type=bpy.types.MovieClip, name="Rest Clip",
        description="Another clip of the same performer, with the same camera, whose resting face is "
                    "this take's rest: for a take that never rests (it opens sad, the performer scowls "
                    "throughout). Its rest is found in it (empty: found in the take itself)")
    # --- rig
    rig_object: PointerProperty(type=bpy.types.Object, name="Face Rig", poll=_is_rig,
                                description="Mesh with the expression shape keys to animate (empty: "
                                            "the active object, when it is a mesh with shape keys)")
    show_landmark_vertices: BoolProperty(name="Show Landmark Vertices", default=True,
                                         description="Draw the assigned landmark vertices and "
                                                     "their numbers in the 3D View")
    landmark_step: IntProperty(name="Landmark", min=0, max=67, default=0,
                               description="Landmark (iBUG index) the guided assignment is on")
    # --- landmarks (the detector is a capture option, added below)
    aam_path: StringProperty(name="AAM", subtype="FILE_PATH", options=path_options(),
                             description="Active appearance model (.npz) used to refine detections")
    aam_frames: IntProperty(name="Training Frames", default=15, min=2, max=200,
                            description="How many corrected frames train the AAM")
    aam_frame_list: StringProperty(
        name="Frames", default="",
        description="Clip frames to train the AAM on, e.g. '1, 12, 30-34' (empty: choose "
                    "automatically the most varied frames)")
    use_clip_tracks: BoolProperty(
        name="Use Clip Tracks", default=True,
        description="Solve from the 68 landmark tracks in the clip (your corrections) when present; "
                    "otherwise detect on the fly")
    # --- camera
    camera_source: EnumProperty(name="Intrinsics", default="GUESS",
                                description="Where the camera intrinsics come from", items=[
        ("GUESS", "Guess", "Focal length guessed from the image size"),
        ("MANUAL", "Manual / Calibrated", "The values below (typed in or from calibration)"),
        ("FILE", "File", "A camera JSON file")])
    camera_path: StringProperty(name="Camera File", subtype="FILE_PATH", options=path_options(),
                                description="Camera JSON {fx, fy, cx, cy, width, height[, dist]} in pixels "
                                            "(write one with 'python -m solver calibrate')")
    fx: FloatProperty(name="fx (px)", default=0.0, min=0.0, description="Focal length along x, in pixels")
    fy: FloatProperty(name="fy (px)", default=0.0, min=0.0, description="Focal length along y, in pixels")
    cx: FloatProperty(name="cx (px)", default=0.0,
                      description="Principal point x, in pixels (0 = centre of the top-left pixel)")
    cy: FloatProperty(name="cy (px)", default=0.0,
                      description="Principal point y, in pixels (0 = centre of the top-left pixel)")
    cam_width: IntProperty(name="Width (px)", default=0, min=0,
                           description="Image width the intrinsics were calibrated at (0: the video's); "
                                       "other sizes are rescaled")
    cam_height: IntProperty(name="Height (px)", default=0, min=0,
                            description="Image height the intrinsics were calibrated at (0: the video's)")
    dist: FloatVectorProperty(name="Distortion", size=5, default=(0, 0, 0, 0, 0),
                              description="OpenCV lens distortion k1 k2 p1 p2 k3 (0: none)")
    calib_clip: PointerProperty(type=bpy.types.MovieClip, name="Checkerboard Clip",
                                description="A clip of a printed checkerboard seen from several angles")
    calib_cols: IntProperty(name="Inner Corners X", default=9, min=2,
                            description="Inner corners along the board's width (squares − 1)")
    calib_rows: IntProperty(name="Inner Corners Y", default=6, min=2,
                            description="Inner corners along the board's height (squares − 1)")
    calib_square: FloatProperty(name="Square Size", default=1.0, min=1e-6,
                                description="Side of one checkerboard square, in any unit (only the "
                                            "intrinsics are used, which do not depend on it)")
    calib_rms: FloatProperty(name="Reprojection Error (px)", default=-1.0,
                             description="RMS reprojection error of the last calibration, in pixels")
    calib_views: IntProperty(name="Views Used", default=0,
                             description="Checkerboard views the last calibration used")
    # --- prior
    prior_path: StringProperty(name="Prior", subtype="FILE_PATH", options=path_options(),
                               description="Trained 3D spatial prior (.npz), kept with the .blend")
    prior_source: EnumProperty(name="Train From", default="LIVELINK",
                               description="What capture data the prior is trained on", items=[
        ("LIVELINK", "Live Link Face CSV", "ARKit captures exported by Live Link Face"),
        ("ACTIONS", "Shape-Key Actions", "Existing shape-key animation in this file"),
        ("MARKERS", "Marker Files", "Optical facial marker captures (CSV or C3D)")])
    # several paths in one text (not a FILE_PATH: its file browser would replace them with one file)
    prior_inputs: StringProperty(name="Files",
                                 description="Capture files or folders (searched with their sub-folders) "
                                             "to train the prior from, separated by ';' (the file button "
                                             "picks several files at once)")
    marker_map_path: StringProperty(
        name="Marker Map", subtype="FILE_PATH", options=path_options(),
        description="JSON {marker name: vertex index} for marker files (empty: place markers by "
                    "their iBUG landmark equivalents, AnimFace names)")
    prior_summary: StringProperty(name="Prior Summary", default="",
                                  description="What the chosen prior was trained on")
    prior_clusters: IntProperty(name="Clusters", default=0, description="Mean-shift clusters in the prior")
    prior_frames: IntProperty(name="Frames", default=0, description="Capture frames the prior was trained on")
    use_prior: BoolProperty(name="Use Prior", default=True,
                            description="Regularise the solve with the 3D prior: the chosen file, or without one "
                                        "facecap's bundled default (Live Link Face ROM takes). Off: a plain "
                                        "bounded fit, noisier and wrong in depth")
    # --- solve / bake (the capture options are added below, from solver.options)
    replace_action: BoolProperty(
        name="Replace Existing Action", default=False,
        description="Overwrite an Action with the take's name (off: a new Action is made)")
    interpolation: EnumProperty(name="Interpolation", default="LINEAR",
                                description="Interpolation of the baked keys", items=[
        ("LINEAR", "Linear", "Straight lines between keys (fastest to write)"),
        ("BEZIER", "Bezier", "Smooth curves with automatic handles"),
        ("CONSTANT", "Constant", "Hold each key until the next")])
    key_timing: EnumProperty(name="Keys On", default="TRUE_TIME",
                             description="Where the keys go when the take's frame rate differs from "
                                         "the scene's", items=[
        ("TRUE_TIME", "Video Frame Times", "A key at each video frame's true time (between scene "
                                           "frames when the rates differ)"),
        ("SCENE_FRAMES", "Scene Frames", "A key on every whole scene frame, interpolated from the "
                                         "video frames around it")])
    key_tolerance: FloatProperty(
        name="Key Reduction", default=0.0, min=0.0, soft_max=0.05, precision=4,
        description="Drop keys that the straight line between their neighbours reproduces within "
                    "this weight (0: keep every key)")
    key_controls: BoolProperty(
        name="Key Control Properties", default=False,
        description="Also key the weights as ARKit-named custom properties of the 'FaceCap Controls' "
                    "empty, for drivers (bones of a face rig, other meshes)")
    driven_object: PointerProperty(
        type=bpy.types.Object, name="Drive", poll=_has_shape_keys,
        description="Another mesh whose shape keys should follow the control properties by name")
    head_pose: EnumProperty(name="Head Pose", default="NONE",
                            description="Also key the solved head pose", items=[
        ("NONE", "None", "Only shape keys"),
        ("OBJECT", "Move Head", "Key the rig object's transform in front of the camera"),
        ("CAMERA", "Move Camera", "Key the camera around a still head")])
    camera_object: PointerProperty(type=bpy.types.Object, name="Camera", poll=_is_camera,
                                   description="Camera for the head pose and overlay (empty: a "
                                               "dedicated FaceCap Camera, made the first time)")
    camera_sets_scene: BoolProperty(
        name="Set Scene Camera and Resolution", default=False,
        description="Camera Overlay and Solve with head pose also make the FaceCap camera the scene "
                    "camera and set the render resolution to the video's (off: the scene's camera and "
                    "render settings are left as they are)")
    eye_right_object: _eye_object("right")
    eye_right_bone: _eye_bone("right")
    eye_left_object: _eye_object("left")
    eye_left_bone: _eye_bone("left")
    # --- Live Link Face and retarget
    source_action: PointerProperty(
        type=bpy.types.Action, name="Take Action", poll=_is_shape_key_action,
        description="Shape-key Action to export or retarget (empty: the one assigned to the rig's "
                    "shape keys)")
    retarget_source: EnumProperty(name="Retarget From", default="ACTION", items=[
        ("ACTION", "Rig Action", "The Take Action on the face rig (a solve, an import, hand animation)"),
        ("FILE", "CSV File", "A Live Link Face CSV or a facecap weights CSV")],
        description="Where the take to retarget comes from")
    retarget_file: StringProperty(name="Take File", subtype="FILE_PATH", options=path_options(),
                                  description="Live Link Face CSV or facecap weights CSV to retarget")
    # --- status (written by the operators, shown read-only)
    status: StringProperty(name="Status", default="", description="What the last FaceCap job did")
    progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR",
                            description="Progress of the running FaceCap job")
    running: BoolProperty(default=False, description="A FaceCap job is running",
                          options={"SKIP_SAVE"})
    last_error_px: FloatProperty(name="Mean Reprojection Error (px)", default=-1.0,
                                 description="Mean distance of the solved landmarks to the detected ones, "
                                             "last solve")
    last_lost: IntProperty(name="Lost Frames", default=0, description="Frames without a face, last solve")
    # --- quality report (thresholds of the flagged-frame list; defaults: solver.evaluation.quality)
    quality_reprojection_px: FloatProperty(
        name="Reprojection Above (px)", default=REPROJECTION_THRESHOLD_PX, min=0.0,
        description="List solved frames whose mean reprojection error is above this, in pixels (the "
                    "default sits above the closed-loop benchmark's landmark-noise-only maximum)")
    quality_jump_deg: FloatProperty(name="Head Turn Above (°)", default=JUMP_THRESHOLD[0], min=0.0,
                                    description="List frames where the head turns more than this from the "
                                                "previous solved frame, in degrees")
    quality_jump_cm: FloatProperty(name="Head Move Above (cm)", default=JUMP_THRESHOLD[1], min=0.0,
                                   description="List frames where the head moves more than this from the "
                                               "previous solved frame, in rig units (cm for ICT)")
    # --- landmark file source
    landmark_file: StringProperty(
        name="Landmark File", subtype="FILE_PATH", options=path_options(),
        description="68-point landmarks tracked elsewhere (facecap or OpenFace CSV, iBUG .pts, JSON) to load "
                    "into the clip's tracks instead of detecting")


for _opt in OPTIONS:          # one property per capture option: a new setting appears in Blender too
    FACECAP_PG_scene.__annotations__[_opt.field] = option_property(_opt)

CLASSES = (FACECAP_PG_shape_map, FACECAP_PG_rig, FACECAP_PG_scene)


_register_classes, _unregister_classes = classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.Scene.facecap = PointerProperty(type=FACECAP_PG_scene)
    bpy.types.Object.facecap = PointerProperty(type=FACECAP_PG_rig)


def unregister() -> None:
    remove_pointer(bpy.types.Object, "facecap")
    remove_pointer(bpy.types.Scene, "facecap")
    _unregister_classes()
