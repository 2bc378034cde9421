"""The FaceCap panels draw without errors: every property and operator they reference exists.

Headless Blender has no UI, so the draw functions run against a recording layout that checks each
``prop``/``operator`` call against the real RNA definitions."""

from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

import facecap_addon  # noqa: E402
from facecap_addon import panels, rig_io  # noqa: E402


class _OpProps:
    def __init__(self, idname):
        mod, name = idname.split(".")
        self._rna = getattr(getattr(bpy.ops, mod), name).get_rna_type()

    def __setattr__(self, key, value):
        if key != "_rna":
            assert key in self._rna.properties, f"operator has no property {key}"
        object.__setattr__(self, key, value)


class FakeLayout:
    def __init__(self, calls):
        self.calls = calls

    def __getattr__(self, name):              # row/column/box/split → a nested layout
        if name in ("row", "column", "box", "split", "column_flow", "grid_flow"):
            return lambda *a, **k: FakeLayout(self.calls)
        if name.startswith("template_") or name in ("label", "separator", "progress"):
            return lambda *a, **k: self.calls.append((name, a, k))
        raise AttributeError(name)

    def __setattr__(self, key, value):         # enabled / alert / scale_y …
        object.__setattr__(self, key, value)

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, f"{data} has no property {name}"
        rna = data.bl_rna.properties[name]
        assert rna.description.strip(), f"property {name} shown without a tooltip"
        self.calls.append(("prop", name))

    def operator(self, idname, **kw):
        props = _OpProps(idname)                # raises if the operator does not exist
        cls = operator_class(idname)
        assert has_poll(cls), f"operator {idname} shown without a poll()"
        assert (cls.__doc__ or "").strip(), f"operator {idname} has no tooltip"
        self.calls.append(("operator", idname))
        if kw.get("text"):
            self.calls.append(("button_text", idname, kw["text"]))
        return props

    def operator_menu_enum(self, idname, prop, **kw):
        assert prop in _OpProps(idname)._rna.properties, f"operator {idname} has no property {prop}"
        self.calls.append(("operator", idname))


def has_poll(cls) -> bool:
    """The operator (or a FaceCap mix-in it inherits) defines ``poll``."""
    return any("poll" in vars(k) for k in cls.__mro__ if k.__module__.startswith("facecap_addon"))


def operator_class(idname: str):
    from facecap_addon.operators import CLASSES

    return next(c for c in CLASSES if c.bl_idname == idname)


@pytest.mark.parametrize("state", ["empty", "rig", "plain", "ready"])
def test_sections_draw(state, tmp_path):
    """Every panel draws on an empty scene and on a ready one; every property shown has a tooltip,
    every operator shown has a poll() (FakeLayout checks both)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    if state == "ready":
        ready_scene(tmp_path)
    elif state == "rig":
        s.rig_object = rig_io.object_from_rig(make_rig(), "Face")
        s.head_pose, s.running, s.status, s.prior_summary = "OBJECT", True, "x", "y"
        s.camera_source = "FILE"
    elif state == "plain":
        mesh = bpy.data.meshes.new("m")
        s.rig_object = bpy.data.objects.new("Plain", mesh)
    every = []
    for key, _label, draw, _parent in panels.SECTIONS:
        calls = []
        draw(FakeLayout(calls), bpy.context)
        assert calls, key
        every += calls
    ops = {c[1] for c in every if c[0] == "operator"}
    assert "facecap.solve_bake" in ops


def test_every_capture_option_is_a_described_property_drawn_in_a_panel():
    """Issue 12: a capture setting reaches the panels through solver.options — each option is a
    property of scene.facecap with the solver's tooltip and default, drawn in some panel."""
    from solver.options import CHOICES, OPTIONS, blender_description, default

    from facecap_addon.properties import ENUM_ITEMS

    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    drawn = []
    for _key, _label, draw, _parent in panels.SECTIONS:
        draw(FakeLayout(drawn), bpy.context)
    drawn = {c[1] for c in drawn if c[0] == "prop"}
    rna = s.bl_rna.properties
    for opt in OPTIONS:
        assert opt.field in drawn, f"option {opt.field} is not drawn in any panel"
        assert rna[opt.field].description == blender_description(opt.field)
        value = default(opt.field)
        assert getattr(s, opt.field) == pytest.approx(opt.none_value if value is None else value)
    for field, choices in CHOICES.items():
        assert tuple(i[0] for i in ENUM_ITEMS[field]) == choices


def test_panel_properties_become_the_session_settings():
    from solver.settings import CaptureSettings

    from facecap_addon.settings import capture_settings

    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    assert capture_settings(s) == CaptureSettings()              # same defaults everywhere
    s.jaw_mode, s.smooth_pose, s.fit_iterations, s.prior_lambda = "fixed", False, 9, 12.5
    got = capture_settings(s, fps=25.0)
    assert (got.jaw_mode, got.smooth_pose, got.fit_iterations, got.prior_lambda, got.fps) == \
        ("fixed", False, 9, 12.5, 25.0)


def test_unregister_register_again():
    facecap_addon.unregister()
    assert not hasattr(bpy.types.Scene, "facecap")
    facecap_addon.register()
    assert hasattr(bpy.types.Scene, "facecap") and hasattr(bpy.ops.facecap, "solve_bake")


def ready_scene(tmp_path):
    """A scene where every step is done: clip with tracks, rig with landmark vertices, a prior."""
    import numpy as np

    from solver.prior.kde import KDEPrior
    from tests.addon.test_addon_helpers import SHAPES, make_landmarks, make_video

    from facecap_addon import scene_io

    s = bpy.context.scene.facecap
    rig = make_rig()
    s.rig_object = rig_io.object_from_rig(rig, "Face")
    s.clip = scene_io.load_clip(str(make_video(tmp_path / "take.mp4", 6)))
    _w, pts, _cam = make_landmarks(rig, 6)
    scene_io.write_landmark_tracks(s.clip, np.arange(6), pts)
    train = np.random.default_rng(0).uniform(0, 1, (50, len(SHAPES)))
    KDEPrior().fit(train, SHAPES).save(tmp_path / "prior.npz")
    s.prior_path, s.prior_summary = str(tmp_path / "prior.npz"), "50 frames"
    return s


def test_polls_say_what_is_missing(tmp_path):
    """poll() is False with a reason naming a real button until the step's input is there."""
    from facecap_addon.operators import common

    bpy.ops.wm.read_factory_settings(use_empty=True)
    ctx = bpy.context
    assert "Load Video" in common.why_no_clip(ctx)
    assert "Face Rig" in common.why_no_rig(ctx)
    assert not bpy.ops.facecap.solve_bake.poll()
    assert not bpy.ops.facecap.detect_landmarks.poll()
    assert bpy.ops.facecap.load_video.poll() and bpy.ops.facecap.import_obj_set.poll()
    ready_scene(tmp_path)
    assert common.why_no_clip(ctx) == common.why_no_landmark_vertices(ctx) == common.why_no_tracks(ctx) == ""
    assert bpy.ops.facecap.solve_bake.poll() and bpy.ops.facecap.train_aam.poll()
    rig_io.set_landmark_vertices(ctx.scene.facecap.rig_object, [-1] * 68)
    assert "0/68 landmark vertices" in common.why_no_landmark_vertices(ctx)
    assert not bpy.ops.facecap.solve_bake.poll()


def test_every_operator_has_a_poll_and_undo_when_it_changes_data():
    from facecap_addon.operators import CLASSES

    for cls in CLASSES:
        assert has_poll(cls), cls.bl_idname
        assert (cls.__doc__ or "").strip(), cls.bl_idname
        assert "UNDO" in getattr(cls, "bl_options", set()) or cls.bl_idname in READ_ONLY_OPERATORS, cls.bl_idname


# operators that change no Blender data (they only report)
READ_ONLY_OPERATORS = {"facecap.jump_to_frame",      # changes the current frame only
                       "facecap.export_livelink", "facecap.save_mapping"}   # write a file only


def test_messages_name_real_buttons():
    """Every 'FaceCap ▸ Panel ▸ Button' in a user message names an existing panel and a real
    operator or property label."""
    import re
    from pathlib import Path

    from facecap_addon import panels
    from facecap_addon.operators import CLASSES

    root = Path(facecap_addon.__file__).parent
    labels = {c.bl_label for c in CLASSES}
    props = bpy.types.Scene.bl_rna.properties["facecap"].fixed_type.properties
    labels |= {p.name for p in props}
    panel_names = {lbl for _k, lbl, _f, _p in panels.SECTIONS}
    found = 0

    def longest(words: str, known: set) -> str | None:
        parts = re.split(r"[,:;.()'\"]", words)[0].split()
        for n in range(len(parts), 0, -1):
            if " ".join(parts[:n]) in known:
                return " ".join(parts[:n])
        return None

    for path in root.rglob("*.py"):
        for match in re.finditer(r"FaceCap ▸ ([^▸\n\"]+)(?: ▸ ([^▸\n\"]+))?", path.read_text()):
            panel = longest(match.group(1), panel_names)
            assert panel, f"{path.name}: no panel at the start of {match.group(1)!r}"
            if match.group(2):
                assert longest(match.group(2), labels), \
                    f"{path.name}: no button or field at the start of {match.group(2)!r} (in {panel})"
            found += 1
    assert found > 5


def _poll_message(op) -> str:
    """The reason a FaceCap operator's poll gives (what the greyed-out button's tooltip says)."""
    try:
        op()
    except RuntimeError as exc:
        return str(exc)
    return ""


RIG_OPERATORS = ("load_landmark_vertices", "assign_landmark", "landmark_step", "refresh_mapping",
                 "train_prior", "fit_actor_scan", "import_livelink", "export_livelink", "error_heatmap")
#: they also need a video, which their poll asks for first
CLIP_AND_RIG_OPERATORS = ("solve_bake", "fit_actor")


@pytest.mark.parametrize("kind", ["cube", "camera", "empty"])
def test_only_a_mesh_with_shape_keys_is_taken_as_the_rig(kind):
    """Issue 17: the active default Cube (a mesh without shape keys) is not taken as the rig, and an
    object of another type chosen as the Face Rig never reaches an operator: every rig operator is
    greyed out and says 'pick the face rig'."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if kind == "cube":
        bpy.ops.mesh.primitive_cube_add()
    else:
        data = bpy.data.cameras.new("Cam") if kind == "camera" else None
        obj = bpy.data.objects.new("Thing", data)
        scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
        scene.facecap.rig_object = obj            # Python can set what the picker would refuse
    for name in RIG_OPERATORS:
        op = getattr(bpy.ops.facecap, name)
        assert not op.poll(), name
        why = _poll_message(op)
        assert "pick the face rig" in why.lower(), (name, why)
        assert "internal error" not in why
    for name in CLIP_AND_RIG_OPERATORS:
        assert not getattr(bpy.ops.facecap, name).poll(), name
    # a mesh with shape keys, made active, is the rig
    face = rig_io.object_from_rig(make_rig(), "Face")
    scene.facecap.rig_object = None
    bpy.context.view_layer.objects.active = face
    assert bpy.ops.facecap.load_landmark_vertices.poll() and bpy.ops.facecap.landmark_step.poll()
    from facecap_addon.properties import _is_rig

    cube = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    assert _is_rig(None, face) and not _is_rig(None, cube)     # the Face Rig picker lists rigs only


def test_fit_actor_is_greyed_out_without_landmark_tracks(tmp_path):
    """Issue 17: Fit Actor (from the clip) needs the clip's landmark tracks; the poll says so. The
    scan button does not need them."""
    s = ready_scene(tmp_path)
    assert bpy.ops.facecap.fit_actor.poll()
    other = bpy.data.movieclips.load(bpy.path.abspath(s.clip.filepath))   # the same video, no tracks
    s.clip = other
    assert not bpy.ops.facecap.fit_actor.poll()
    assert "Detect Landmarks" in _poll_message(bpy.ops.facecap.fit_actor)
    assert bpy.ops.facecap.fit_actor_scan.poll()


#: Buttons that run an operator in another mode than its name says (the property they set).
MODE_BUTTONS = {("facecap.refresh_mapping", "Reset"), ("facecap.detect_landmarks", "Re-detect with AAM")}


def test_button_texts_agree_with_the_operator_names(tmp_path):
    """Issue 17 ("Copy Guess to Manual" vs "Guess Intrinsics"): a button's own text is the start of
    the operator's name (what the tooltip, F3 search and error messages call it)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ready_scene(tmp_path)
    calls = []
    for _key, _label, draw, _parent in panels.SECTIONS:
        draw(FakeLayout(calls), bpy.context)
    texts = [c[1:] for c in calls if c[0] == "button_text"]
    assert texts
    for idname, text in texts:
        label = operator_class(idname).bl_label
        assert (idname, text) in MODE_BUTTONS or label.startswith(text.rstrip("…")), (idname, text, label)


def test_camera_panel_is_not_done_without_a_video(tmp_path):
    """Issue 17: the Camera step showed a green check before any video was loaded."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    calls = []
    panels.draw_camera(FakeLayout(calls), bpy.context)
    first = next(c for c in calls if c[0] == "label")
    assert first[2]["icon"] == "ERROR" and "Load Video" in first[2]["text"], first
    ready_scene(tmp_path)
    calls = []
    panels.draw_camera(FakeLayout(calls), bpy.context)
    first = next(c for c in calls if c[0] == "label")
    assert first[2]["icon"] == "CHECKMARK", first
