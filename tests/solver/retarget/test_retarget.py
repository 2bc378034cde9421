"""Retargeting a take onto other rigs through shape mappings; mapping JSON and presets; the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.cli import main
from solver.errors import FacecapError
from solver.retarget.livelink import LIVELINK_SHAPES, read_livelink_csv, write_livelink_csv, write_weights_csv
from solver.retarget.mapping import Mapping, MappingError, load_mapping, preset_names
from solver.names import ARKIT_NAMES
from solver.retarget.retargeter import Retargeter, apply_curve, retarget
from solver.rig import Rig
from tests.conftest import shared_path
from tests.solver.retarget.test_llf_export import ICT_NAMES

T = 40


@pytest.fixture
def ict_take():
    rng = np.random.default_rng(7)
    w = rng.uniform(0, 1, (T, len(ICT_NAMES)))
    w[3] = np.nan  # a lost frame
    return ICT_NAMES, w


def col(names, weights, name):
    return weights[:, names.index(name)]


def test_ict_onto_arkit_targets_with_gain_offset_clamp(ict_take):
    names, w = ict_take
    before = w.copy()
    m = load_mapping("arkit52").set_rule("jawOpen", gain=1.5, offset=0.1).set_rule(
        "mouthSmileLeft", gain=0.5, offset=-0.2, range=[-1, 2]).set_rule("eyeBlinkRight", gain=3.0, range=None)
    res = retarget(w, names, m)
    np.testing.assert_array_equal(w, before)  # the input is untouched
    assert res.names == ARKIT_NAMES and res.weights.shape == (T, 52)
    ok = np.arange(T) != 3
    np.testing.assert_allclose(col(res.names, res.weights, "jawOpen")[ok],
                               np.clip(1.5 * col(names, w, "jawOpen")[ok] + 0.1, 0, 1))
    np.testing.assert_allclose(col(res.names, res.weights, "mouthSmileLeft")[ok],
                               0.5 * col(names, w, "mouthSmile_L")[ok] - 0.2)  # inside its [-1, 2] range
    np.testing.assert_allclose(col(res.names, res.weights, "eyeBlinkRight")[ok], 3 * col(names, w, "eyeBlink_R")[ok])
    np.testing.assert_allclose(col(res.names, res.weights, "browInnerUp")[ok],  # split pair merged by the mean
                               (col(names, w, "browInnerUp_L") + col(names, w, "browInnerUp_R"))[ok] / 2)
    np.testing.assert_allclose(col(res.names, res.weights, "jawLeft")[ok], col(names, w, "jawLeft")[ok])
    np.testing.assert_allclose(col(res.names, res.weights, "mouthRight")[ok], col(names, w, "mouthRight")[ok])
    assert np.isnan(res.weights[3]).all()  # the lost frame stays lost
    assert res.report.undriven_targets == ["tongueOut"]
    assert (res.weights[ok, res.names.index("tongueOut")] == 0).all()
    assert res.report.unused_sources == []
    assert res.report.drivers["cheekPuff"] == ["cheekPuff_L", "cheekPuff_R"]


TOON = {
    "format": "facecap-shape-mapping", "version": 1, "name": "toon",
    "targets": ["BrowsUp", "browInnerUp_L", "browInnerUp_R", "cheekPuff", "Smile", "Blink_L", "jawOpen", "Tongue"],
    "defaults": {"range": [0, 1]},
    "rules": {
        "BrowsUp": {"sources": ["browInnerUp", "browOuterUpLeft", "browOuterUpRight"], "combine": "max"},
        "cheekPuff": {"combine": "max"},
        "Smile": {"sources": ["mouthSmileLeft", "mouthSmileRight"], "gain": 1.5, "offset": -0.1, "range": [0, 1.2]},
        "Blink_L": {"sources": ["eyeBlinkLeft"], "range": [0, 0.8]},
        "jawOpen": {"curve": "ease"},
        "Tongue": {"sources": ["tongueOut", "tongueRoll"]},
    },
}


def check_toon(res, src, ok):
    """The TOON rules, value by value; ``src(base, side)`` reads a source channel (side "L", "R" or "")."""
    out = {n: res.weights[ok, i] for i, n in enumerate(res.names)}
    brows = [src("browInnerUp", "L"), src("browInnerUp", "R"), src("browOuterUp", "L"), src("browOuterUp", "R")]
    np.testing.assert_allclose(out["BrowsUp"], np.max(brows, axis=0))
    np.testing.assert_allclose(out["browInnerUp_L"], src("browInnerUp", "L"))
    np.testing.assert_allclose(out["browInnerUp_R"], src("browInnerUp", "R"))
    np.testing.assert_allclose(out["cheekPuff"], np.maximum(src("cheekPuff", "L"), src("cheekPuff", "R")))
    smile = (src("mouthSmile", "L") + src("mouthSmile", "R")) / 2
    np.testing.assert_allclose(out["Smile"], np.clip(1.5 * smile - 0.1, 0, 1.2))
    np.testing.assert_allclose(out["Blink_L"], np.clip(src("eyeBlink", "L"), 0, 0.8))
    jaw = src("jawOpen", "")
    np.testing.assert_allclose(out["jawOpen"], 3 * jaw**2 - 2 * jaw**3)  # 'ease' = smoothstep


def test_third_rig_from_ict_names_merges_split_pairs(ict_take):
    names, w = ict_take
    res = retarget(w, names, Mapping.from_dict(TOON))
    ok = np.arange(T) != 3
    check_toon(res, lambda base, side: w[ok, names.index(f"{base}_{side}" if side else base)], ok)
    assert np.isnan(res.weights[3]).all()  # the lost frame stays lost
    assert res.report.undriven_targets == ["Tongue"]  # ICT has no tongue
    assert res.report.missing_sources == {"Tongue": ["tongueOut", "tongueRoll"]}
    used = {"browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R", "cheekPuff_L", "cheekPuff_R",
            "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "jawOpen"}
    assert set(res.report.unused_sources) == set(names) - used


def test_third_rig_from_livelink_names_splits_single_channels(tmp_path, ict_take):
    path = tmp_path / "take.csv"  # the same take as Live Link Face channels (one BrowInnerUp, one CheekPuff)
    write_livelink_csv(path, *ict_take, np.arange(T) / 30, lost="zero", fps=None)
    take = read_livelink_csv(path)
    res = retarget(take.weights, take.names, Mapping.from_dict(TOON))
    ok = np.arange(T) != 3

    def src(base, side):
        name = base[0].upper() + base[1:]
        if base in ("browInnerUp", "cheekPuff"):  # single in ARKit: drives both halves
            return take.weights[ok, take.names.index(name)]
        return take.weights[ok, take.names.index(name + {"L": "Left", "R": "Right", "": ""}[side])]
    check_toon(res, src, ok)
    assert res.report.undriven_targets == []  # TongueOut is a column (written 0 from ICT)
    assert res.report.missing_sources == {"Tongue": ["tongueRoll"]}
    used = {"BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "MouthSmileLeft", "MouthSmileRight",
            "EyeBlinkLeft", "JawOpen", "TongueOut"}
    assert set(res.report.unused_sources) == set(take.names) - used


def test_curves_and_nan_channels():
    x = np.array([0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(apply_curve(x, "ease-in"), [0, 0.25, 1, 1])
    np.testing.assert_allclose(apply_curve(x, "ease-out"), [0, 0.75, 1, 1])
    np.testing.assert_allclose(apply_curve(x, 3.0), [0, 0.125, 1, 1])
    np.testing.assert_allclose(apply_curve(x, "linear"), x)
    m = Mapping(targets=["a", "b"], rules={"a": {"sources": ["x", "y"]}, "b": {"sources": ["y"], "offset": 0.5}})
    out = retarget([[0.2, np.nan], [0.2, 0.4]], ["x", "y"], m).weights
    np.testing.assert_allclose(out, [[np.nan, np.nan], [0.3, 0.9]])  # a NaN channel poisons only its targets
    report = retarget([[0.2, np.nan], [0.3, np.nan]], ["x", "y"], m).report   # y empty in every row: said
    assert report.empty_sources == {"y": ["a", "b"]}
    assert any(line.startswith("warning: source channels with no value in any row: y") for line in report.lines())
    assert not retarget([[0.2, np.nan], [0.2, 0.4]], ["x", "y"], m).report.empty_sources


def test_no_matching_columns_is_an_error_never_zeros():
    with pytest.raises(FacecapError, match="no source channel drives any target"):
        retarget(np.ones((3, 2)), ["foo", "bar"], load_mapping("ict"))
    with pytest.raises(FacecapError, match="lists no target shapes"):
        Retargeter(Mapping(rules={}), ["jawOpen"])


def test_mapping_json_round_trip_and_presets(tmp_path):
    m = Mapping.from_dict(TOON)
    m.save(tmp_path / "m.json")
    assert Mapping.load(tmp_path / "m.json") == m
    assert load_mapping(tmp_path / "m.json").rule("Smile").range == (0.0, 1.2)
    assert preset_names() == ["arkit52", "livelinkface", "ict-facekit"]
    assert load_mapping("arkit").targets == ARKIT_NAMES
    assert load_mapping("LLF").targets == LIVELINK_SHAPES
    assert load_mapping("ict-facekit").targets == ICT_NAMES


def test_livelink_preset_is_the_apps_column_order():
    header = shared_path("captures", "livelinkface", "jmtechart", "MySlate_3_Jason_Millers_iPhone.csv"
                         ).read_text().splitlines()[0].split(",")
    assert load_mapping("livelinkface").targets == header[2:54]


@pytest.mark.parametrize("data, message", [
    ([1, 2], "must be a JSON object"),
    ({"version": 1}, "not a facecap shape mapping"),
    ({**TOON, "version": 2}, "written by a newer facecap"),
    ({**TOON, "version": "1"}, "must be an integer"),
    ({**TOON, "rule": {}}, r"unknown key 'rule' \(did you mean 'rules'\?\)"),
    ({**TOON, "rules": {"Smiel": {"gain": 2}}},
     r"unknown target shape\(s\) in rules 'Smiel' \(did you mean 'Smile'\?\)"),
    ({**TOON, "rules": {"Smile": {"gian": 2}}}, r"unknown rule field 'gian' \(did you mean 'gain'\?\)"),
    ({**TOON, "rules": {"Smile": {"gain": "2"}}}, "Smile.gain: expected a finite number"),
    ({**TOON, "rules": {"Smile": {"range": [1, 0]}}}, "min 1 must be below max 0"),
    ({**TOON, "rules": {"Smile": {"curve": "easy"}}}, r"unknown curve 'easy' \(did you mean 'ease'"),
    ({**TOON, "rules": {"Smile": {"curve": -1}}}, "power curve needs p > 0"),
    ({**TOON, "rules": {"Smile": {"combine": "min"}}}, "unknown combine mode 'min'"),
    ({**TOON, "rules": {"Smile": {"sources": []}}}, "non-empty list of source shape names"),
    ({**TOON, "targets": ["a", "a"]}, "a listed more than once"),
    ({**TOON, "defaults": {"sources": ["x"]}}, "defaults: unknown rule field 'sources'"),
])
def test_bad_mapping_json(tmp_path, data, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(MappingError, match=message):
        load_mapping(path)


def test_malformed_json_and_unknown_preset(tmp_path):
    (tmp_path / "bad.json").write_text('{"format": "facecap-shape-mapping",\n "version": 1,,}')
    with pytest.raises(FacecapError, match=r"bad.json: not valid JSON \(line 2"):
        load_mapping(tmp_path / "bad.json")
    with pytest.raises(FacecapError, match="unknown mapping preset 'arkit53'; presets: arkit52"):
        load_mapping("arkit53")
    with pytest.raises(FacecapError, match="shape mapping JSON not found"):
        load_mapping(tmp_path / "missing.json")


# ---- CLI -----------------------------------------------------------------------------------------

def one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_cli_llf_take_to_ict_rig_and_back(tmp_path, ict_take, capsys):
    names, w = ict_take
    head = np.column_stack([np.linspace(-0.2, 0.2, T), np.zeros(T), np.linspace(0, 0.1, T)])
    take_path = tmp_path / "take.csv"
    write_livelink_csv(take_path, names, np.nan_to_num(w, nan=0.0), np.arange(T) / 60 + 100.0, head,
                       eye_ypr=np.full((T, 6), 0.05))
    take = read_livelink_csv(take_path)
    assert main(["retarget", "--weights", str(take_path), "--mapping", "ict", "--out", str(tmp_path / "ict.csv")]) == 0
    out = capsys.readouterr().out
    assert "source channels no target uses: TongueOut" in out and f"retargeted {T} frames" in out
    rig_take = read_livelink_csv(tmp_path / "ict.csv")
    assert rig_take.names == ICT_NAMES and rig_take.head_convention == "facecap"
    expected = retarget(take.weights, take.names, load_mapping("ict")).weights
    np.testing.assert_allclose(rig_take.weights, expected, atol=1e-9)
    np.testing.assert_allclose(rig_take.head_ypr, head * [-1, 1, -1], atol=1e-9)  # converted to facecap's signs
    assert main(["retarget", "--weights", str(tmp_path / "ict.csv"), "--mapping", "llf", "--format", "llf",
                 "--out", str(tmp_path / "back.csv")]) == 0
    assert "target shapes no source drives (held at their offset, default 0): TongueOut" in capsys.readouterr().out
    back = read_livelink_csv(tmp_path / "back.csv")
    assert back.names == take.names
    np.testing.assert_allclose(back.weights, take.weights, atol=2e-10)
    np.testing.assert_allclose(back.head_ypr, take.head_ypr, atol=1e-9)
    np.testing.assert_allclose(back.times, take.times, atol=1e-3)


def test_cli_target_names_and_rig(tmp_path, ict_take, capsys):
    names, w = ict_take
    write_weights_csv(tmp_path / "w.csv", names, w, np.arange(T) / 30)
    (tmp_path / "names.txt").write_text("jawOpen\nbrowInnerUp\nNotAShape\n")
    assert main(["retarget", "--weights", str(tmp_path / "w.csv"), "--mapping", "arkit", "--target-names",
                 str(tmp_path / "names.txt"), "--out", str(tmp_path / "a.csv")]) == 0
    assert "target shapes no source drives (held at their offset, default 0): NotAShape" in capsys.readouterr().out
    a = read_livelink_csv(tmp_path / "a.csv")
    assert a.names == ["jawOpen", "browInnerUp", "NotAShape"]
    assert np.isnan(a.weights[3]).all()  # the lost frame stays an empty row in the rig layout
    np.testing.assert_allclose(a.weights[:, 1], (col(names, w, "browInnerUp_L") + col(names, w, "browInnerUp_R")) / 2)
    rig = Rig(np.zeros((4, 3)), np.zeros((2, 4, 3)), ["mouthClose", "eyeBlinkLeft"])
    rig.save(tmp_path / "rig.npz")
    assert main(["retarget", "--weights", str(tmp_path / "w.csv"), "--mapping", "arkit",
                 "--target-rig", str(tmp_path / "rig.npz"), "--out", str(tmp_path / "b.csv")]) == 0
    b = read_livelink_csv(tmp_path / "b.csv")
    assert b.names == ["mouthClose", "eyeBlinkLeft"]
    np.testing.assert_allclose(b.weights[:, 1], col(names, w, "eyeBlink_L"))


def test_cli_bad_input(tmp_path, capsys):
    (tmp_path / "w.csv").write_text("Timecode,BlendShapeCount,Foo,Bar\n00:00:00:00.000,2,0.5,0.5\n")
    out = tmp_path / "out.csv"

    def error(mapping, *extra, weights=tmp_path / "w.csv"):
        return one_line_error(capsys, ["retarget", "--weights", str(weights), "--mapping", str(mapping),
                                       "--out", str(out), *extra])
    err = error("ict")  # no column matches any target: an error, never an all-zero file
    assert "no source channel drives any target of mapping 'ict-facekit'" in err and "Foo, Bar" in err
    assert "unknown mapping preset 'nope'" in error("nope")
    (tmp_path / "m.json").write_text("{not json")
    assert "m.json: not valid JSON (line 1" in error(tmp_path / "m.json")
    (tmp_path / "m.json").write_text(json.dumps({**TOON, "rules": {"Smile": {"gian": 1}}}))
    assert "unknown rule field 'gian'" in error(tmp_path / "m.json")
    (tmp_path / "m.json").write_text(json.dumps({**TOON, "targets": None}))
    assert "unknown target shape(s) in rules" in error(tmp_path / "m.json", "--target-names", "A,B")
    assert "Live Link Face CSV not found" in error("ict", weights=tmp_path / "missing.csv")
    assert not out.exists()
