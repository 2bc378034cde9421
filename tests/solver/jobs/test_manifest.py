"""The job manifest: parsing JSON and CSV, one error line naming the take and the field."""

from __future__ import annotations

import json

import pytest

from solver.cli import main
from solver.errors import FacecapError
from solver.jobs.manifest import load_manifest
from tests.solver.jobs.jobs_helpers import make_takes


@pytest.fixture
def folder(tmp_path):
    make_takes(tmp_path, n_takes=2)
    return tmp_path


def _write(folder, manifest) -> str:
    path = folder / "m.json"
    path.write_text(json.dumps(manifest))
    return str(path)


def _rigs():
    return [{"name": "A", "rig": "rigs/rigA.npz", "landmark_vertices": "rigs/lmv.json"}]


def test_json_defaults_paths_and_options(folder):
    m = load_manifest(folder / "jobs.json")
    assert [j.name for j in m.jobs] == ["t00", "t01"]
    j = m.jobs[0]
    assert [r.name for r in j.rigs] == ["rigA", "rigB"] and j.rigs[0].prior == "ridge"
    assert j.landmarks == (folder / "takes" / "t00.csv").resolve()
    assert j.output_dir == (folder / "out" / "t00").resolve()
    assert j.options == {"jaw_mode": "fixed"}
    assert j.writes("solver") == ("weights", "llf", "quality") and j.writes("blender") == ()


def test_csv_manifest_lists_and_options(folder):
    (folder / "m.csv").write_text(
        "name,landmarks,rigs,landmark_vertices,prior,options,outputs\n"
        "a,takes/t00.csv,rigs/rigA.npz;rigs/rigB.npz,rigs/lmv.json,ridge;none,smooth_pose=false;prior_scale=0.5,weights;llf\n")
    j = load_manifest(folder / "m.csv").jobs[0]
    assert [(r.name, r.prior) for r in j.rigs] == [("rigA", "ridge"), ("rigB", "none")]
    assert j.options == {"smooth_pose": False, "prior_scale": 0.5}
    assert j.outputs == ("weights", "llf")


@pytest.mark.parametrize("take, where, field_name", [
    ({"landmarks": "takes/missing.csv"}, "take 1", "landmarks"),
    ({"landmarks": "takes/t00.csv", "prior": None}, "take 1 (t00)", "prior"),
    ({"landmarks": "takes/t00.csv", "options": {"jaw_mod": "fixed"}}, "take 1 (t00)", "options"),
    ({"landmarks": "takes/t00.csv", "options": {"jaw_mode": "wide"}}, "take 1 (t00)", "options"),
    ({"landmarks": "takes/t00.csv", "options": {"smooth_pose": 3}}, "take 1 (t00)", "options"),
    # out of solve's range: refused up front, not when the take runs (it failed there, with the argument list)
    ({"landmarks": "takes/t00.csv", "options": {"fit_iterations": -1}}, "take 1 (t00)", "options"),
    ({"landmarks": "takes/t00.csv", "options": {"prior_scale": float("nan")}}, "take 1 (t00)", "options"),
    ({"landmarks": "takes/t00.csv", "outputs": ["fbx"]}, "take 1 (t00)", "outputs"),
    ({"landmarks": "takes/t00.csv", "outputs": ["actor"]}, "take 1 (t00)", "outputs"),
    ({"landmarks": "takes/t00.csv", "name": "a b"}, "take 1", "name"),
    ({"landmarks": "takes/t00.csv", "rigs": []}, "take 1 (t00)", "rigs"),
    ({"landmarks": "takes/t00.csv", "camra": "c.json"}, "take 1", "camra"),
    ({}, "take 1", "video"),
    ({"landmarks": "takes/t00.csv", "neutral_frames": "0-x"}, "take 1 (t00)", "neutral_frames"),
    ({"landmarks": "takes/t00.csv", "neutral_frames": {"a": 1}}, "take 1 (t00)", "neutral_frames"),
    ({"landmarks": "takes/t00.csv", "rest_take": "takes/none.csv"}, "take 1 (t00)", "rest_take"),
    ({"landmarks": "takes/t00.csv", "rest_take": "takes/t01.csv", "neutral_frames": [0]}, "take 1 (t00)",
     "rest_take"),
    ({"landmarks": "takes/t00.csv", "rest_frames": [0]}, "take 1 (t00)", "rest_frames"),
    ({"landmarks": "takes/t00.csv", "rest_take": "takes/t01.csv", "rest_frames": "0-x"}, "take 1 (t00)",
     "rest_frames"),
])
def test_bad_entry_is_one_line_naming_take_and_field(folder, take, where, field_name):
    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge"}, "takes": [take]})
    with pytest.raises(FacecapError) as info:
        load_manifest(path)
    msg = str(info.value)
    assert "\n" not in msg and f"{where}: field '{field_name}'" in msg, msg


def test_duplicate_names_and_csv_rows_are_named(folder):
    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge"},
                           "takes": [{"landmarks": "takes/t00.csv"}, {"landmarks": "takes/t01.csv", "name": "t00"}]})
    with pytest.raises(FacecapError, match=r"take 2 \(t00\): field 'name'"):
        load_manifest(path)
    (folder / "m.csv").write_text("landmarks,rigs,prior\ntakes/t00.csv,rigs/rigA.npz,ridge\n"
                                  "takes/t01.csv,rigs/rigA.npz,bogus\n")
    with pytest.raises(FacecapError, match=r"row 3 \(t01\): field 'prior'"):
        load_manifest(folder / "m.csv")


def test_blender_needs_video_and_importable_rigs(folder):
    path = _write(folder, {"takes": [{"landmarks": "takes/t00.csv", "rigs": _rigs(), "prior": "ridge",
                                      "outputs": ["blend"]}]})
    with pytest.raises(FacecapError, match="field 'video'"):
        load_manifest(path, "blender")
    assert load_manifest(path, "solver").jobs[0].writes("solver") == ()


def test_cli_reports_a_bad_manifest_in_one_line(folder, capsys):
    path = _write(folder, {"takes": [{"landmarks": "takes/t00.csv", "rigs": _rigs()}]})
    assert main(["run-manifest", path]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "field 'prior'" in err


def test_two_takes_cannot_share_a_folder(folder):
    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge", "output_dir": "same"},
                           "takes": [{"landmarks": "takes/t00.csv"}, {"landmarks": "takes/t01.csv"}]})
    with pytest.raises(FacecapError, match=r"take 2 \(t01\): field 'output_dir'"):
        load_manifest(path)


def test_inputs_inside_an_output_folder_are_refused(folder):
    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge"},
                           "takes": [{"landmarks": "takes/t00.csv", "output_dir": "takes"}]})
    with pytest.raises(FacecapError, match=r"take 1 \(t00\): field 'output_dir': .*t00.csv, an input of take 1 \(t00\)"):
        load_manifest(path)


def test_marked_neutral_frames_reach_the_solve(folder):
    """A take's ``neutral_frames`` (a list or a range text) goes to its solve as --neutral-frames."""
    from facecap_addon.batch_manifest import batch_argv
    from solver.commands.manifest_cmd import solve_argv

    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge"}, "takes": [
        {"landmarks": "takes/t00.csv", "neutral_frames": [0, 1, 2]},
        {"landmarks": "takes/t01.csv", "neutral_frames": "0-15, 40"}]})
    a, b = load_manifest(path).jobs
    assert (a.neutral_frames, b.neutral_frames) == ("0,1,2", "0-15, 40")
    argv = solve_argv(b, b.rigs[0], folder / "w.csv")
    assert argv[argv.index("--neutral-frames") + 1] == "0-15, 40"
    assert "--neutral-frames" in batch_argv(a, folder)


def test_a_rest_take_reaches_the_solve_and_decides_the_outputs(folder):
    """A take's ``rest_take`` and ``rest_frames`` go to its solve and the batch as --rest-take and
    --rest-frames; the rest take is an input (its change makes the outputs stale)."""
    from facecap_addon.batch_manifest import batch_argv
    from solver.commands.manifest_cmd import solve_argv

    path = _write(folder, {"defaults": {"rigs": _rigs(), "prior": "ridge"}, "takes": [
        {"landmarks": "takes/t00.csv", "rest_take": "takes/t01.csv", "rest_frames": [0, 1, 2]}]})
    job = load_manifest(path).jobs[0]
    rest = (folder / "takes" / "t01.csv").resolve()
    assert (job.rest_take, job.rest_frames) == (rest, "0,1,2") and rest in job.input_paths()
    for argv in (solve_argv(job, job.rigs[0], folder / "w.csv"), batch_argv(job, folder)):
        assert argv[argv.index("--rest-take") + 1] == str(rest)
        assert argv[argv.index("--rest-frames") + 1] == "0,1,2"
