"""Every FaceCap operator and property speaks to the artist (a tooltip, no internal names); path
properties take Blender's blend-relative ``//`` paths; Train Prior's files (issue 17)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import addon, make_rig  # noqa: E402,F401 (addon: autouse fixture)

from facecap_addon import compat, preferences, properties, rig_io  # noqa: E402

#: Names that mean something to a programmer only: module or repository paths (solver.fit,
#: benchmarks/…), dotted paths a.b.c, snake_case identifiers (file names such as
#: vertex_indices.json are fine: the user sees those files).
INTERNAL = re.compile(r"\b(?:solver|facecap_addon|benchmarks|tests|tools)[./]"
                      r"|\b[a-z]\w*\.[a-z_]\w*\.[a-z_]\w*"
                      r"|\b_?[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b(?!\.\w)")
#: Properties Blender itself gives every class of their kind.
BUILT_IN = {"rna_type", "name", "bl_idname"}


def _own_properties(rna):
    return [p for p in rna.properties if p.identifier not in BUILT_IN]


def facecap_rnas():
    """(what, RNA struct) of every registered FaceCap operator, property group and preferences."""
    out = []
    for name in dir(bpy.ops.facecap):
        out.append((f"facecap.{name}", getattr(bpy.ops.facecap, name).get_rna_type()))
    for cls in properties.CLASSES + preferences.CLASSES:
        out.append((cls.__name__, cls.bl_rna))
    return out


def test_every_operator_and_property_has_an_artist_tooltip():
    """A tooltip on every FaceCap operator and property, in artist words: no module path, no
    identifier, and no "empty" on a number (Blender shows the number)."""
    problems = []
    rnas = facecap_rnas()
    assert len(rnas) > 30
    for what, rna in rnas:
        texts = [("", rna.description)] if what.startswith("facecap.") else []
        texts += [(p.identifier, p.description) for p in _own_properties(rna)]
        for ident, text in texts:
            where = f"{what}.{ident}" if ident else what
            if not text.strip():
                problems.append(f"{where}: no tooltip")
            elif INTERNAL.search(text):
                problems.append(f"{where}: names an internal {INTERNAL.search(text).group(0)!r}: {text}")
        for p in _own_properties(rna):
            if p.type in {"INT", "FLOAT"} and "empty" in p.description.lower():
                problems.append(f"{what}.{p.identifier}: a number cannot be empty: {p.description}")
    assert not problems, "\n".join(problems)


def test_the_internal_name_check_can_fail():
    assert INTERNAL.search("see solver.fitting.fit._gauss_newton")
    assert INTERNAL.search("benchmarks/bench_actor.py")
    assert INTERNAL.search("during the first actor_seconds")
    assert not INTERNAL.search("ICT-FaceKit's vertex_indices.json, e.g. '1, 40-42', eyeBlink_L, {take}_{target}")


def _path_properties():
    for what, rna in facecap_rnas():
        for p in _own_properties(rna):
            if p.type == "STRING" and p.subtype in {"FILE_PATH", "DIR_PATH"}:
                yield what, p


def test_every_path_property_takes_blend_relative_paths():
    """Blender 4.5+ warns ('does not support blend relative "//" prefix') and shows the path as
    invalid unless a path property opts in; FaceCap writes such paths itself (Train Prior, Train
    AAM, Load Landmark File into a saved .blend)."""
    found = list(_path_properties())
    scene_paths = {p.identifier for what, p in found if what == "FACECAP_PG_scene"}
    assert scene_paths == {"aam_path", "camera_path", "prior_path", "marker_map_path", "retarget_file",
                           "landmark_file"}
    if compat.running_version() < compat.BLEND_RELATIVE_OPTION:
        pytest.skip("before Blender 4.5 every path property takes '//' paths")
    missing = [f"{what}.{p.identifier}" for what, p in found if not p.is_path_supports_blend_relative]
    assert not missing, missing
    s = bpy.context.scene.facecap
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for name in scene_paths:
            setattr(s, name, "//sub/file.ext")
    assert not [w for w in caught if "relative" in str(w.message)], [str(w.message) for w in caught]


def test_path_options_by_version():
    assert compat.path_options({"SKIP_SAVE"}, (4, 2, 0)) == {"SKIP_SAVE"}
    assert compat.path_options({"SKIP_SAVE"}, (4, 5, 0)) == {"SKIP_SAVE", "PATH_SUPPORTS_BLEND_RELATIVE"}


def test_blend_relative_paths_are_used_as_such(tmp_path):
    """The prior, the camera file and the capture folders given as '//…' beside a saved .blend."""
    import json

    from solver.prior.kde import KDEPrior
    from solver.retarget.livelink import write_weights_csv

    from facecap_addon import scene_io

    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    s.rig_object = rig_io.object_from_rig(make_rig(), "Face")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    (tmp_path / "cams").mkdir()
    (tmp_path / "cams" / "cam.json").write_text(json.dumps(dict(fx=500, fy=500, cx=79.5, cy=59.5,
                                                                width=160, height=120)))
    s.camera_source, s.camera_path = "FILE", "//cams/cam.json"
    assert scene_io.camera_from_settings(s, 160, 120).fx == 500
    rng = np.random.default_rng(0)
    names = ["JawOpen", "EyeBlinkLeft", "EyeBlinkRight", "MouthSmileLeft", "BrowInnerUp"]
    (tmp_path / "caps" / "day2").mkdir(parents=True)
    for k, sub in enumerate(["caps", "caps/day2"]):
        write_weights_csv(tmp_path / sub / f"take{k}.csv", names,
                          np.clip(rng.normal(0.3, 0.1, (100, 5)), 0, 1), np.arange(100) / 60.0)
    s.prior_source, s.prior_inputs = "LIVELINK", "//caps"
    assert bpy.ops.facecap.train_prior() == {"FINISHED"}           # beside the .blend, kept as '//…'
    assert s.prior_path.startswith("//") and s.prior_frames == 200  # both takes: the sub-folder too
    assert bpy.ops.facecap.prior_info() == {"FINISHED"}
    assert KDEPrior.load(bpy.path.abspath(s.prior_path)).n_frames_ == 200


def test_prior_inputs_folders_are_searched_recursively(tmp_path):
    from solver.errors import InputFileError

    from facecap_addon.operators.prior import split_inputs

    (tmp_path / "a" / "b").mkdir(parents=True)
    for name in ("a/1.csv", "a/b/2.CSV", "a/b/3.c3d", "a/notes.txt"):
        (tmp_path / name).write_text("x")
    assert split_inputs(str(tmp_path / "a"), "LIVELINK") == [str(tmp_path / "a/1.csv"), str(tmp_path / "a/b/2.CSV")]
    assert len(split_inputs(f"{tmp_path / 'a'}; {tmp_path / 'a/b/3.c3d'}", "MARKERS")) == 4
    (tmp_path / "empty" / "deep").mkdir(parents=True)
    with pytest.raises(InputFileError, match=r"0 CSVs found in .*empty"):
        split_inputs(str(tmp_path / "empty"), "LIVELINK")
    with pytest.raises(InputFileError, match="no such file or folder"):
        split_inputs(str(tmp_path / "nope.csv"), "LIVELINK")


def test_choose_capture_files_takes_several_files_or_a_folder(tmp_path):
    """The file browser's multi-select (``files``) or the folder alone fills FaceCap ▸ Prior ▸ Files."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene.facecap
    assert bpy.ops.facecap.choose_prior_inputs(directory=str(tmp_path), files=[{"name": "a.csv"}, {"name": "b.csv"}]) \
        == {"FINISHED"}
    assert s.prior_inputs == f"{tmp_path / 'a.csv'};{tmp_path / 'b.csv'}"
    assert bpy.ops.facecap.choose_prior_inputs(directory=str(tmp_path)) == {"FINISHED"}
    assert s.prior_inputs == str(tmp_path)


def test_marker_source_says_it_reads_c3d():
    items = {i.identifier: i.description for i in
             bpy.types.Scene.bl_rna.properties["facecap"].fixed_type.properties["prior_source"].enum_items}
    assert "C3D" in items["MARKERS"]
