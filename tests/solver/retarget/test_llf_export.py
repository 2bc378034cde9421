"""True Live Link Face export (``write_livelink_csv``): the app's columns, units, signs and timecodes."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError
from solver.retarget.livelink import (EYE_COLUMNS, LIVELINK_COLUMNS, head_ypr_to_livelink, parse_timecode,
                             read_livelink_csv, write_livelink_csv)
from solver.names import ARKIT_NAMES
from solver.geometry.rotations import rvec_to_ypr
from tests.conftest import shared_path

REAL_TAKES = [("alexdjulin_rom", "alex_rom_3.csv"), ("alexdjulin_rom", "alex_rom_4.csv"),
              ("jmtechart", "MySlate_3_Jason_Millers_iPhone.csv")]
ICT_NAMES = sorted([n[:-4] + "_L" for n in ARKIT_NAMES if n.endswith("Left") and n[:-4] not in ("jaw", "mouth")]
                   + [n[:-5] + "_R" for n in ARKIT_NAMES if n.endswith("Right") and n[:-5] not in ("jaw", "mouth")]
                   + ["browInnerUp_L", "browInnerUp_R", "cheekPuff_L", "cheekPuff_R", "jawForward", "jawLeft",
                      "jawOpen", "jawRight", "mouthClose", "mouthFunnel", "mouthLeft", "mouthPucker", "mouthRight",
                      "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper"])


def llf_name(ict: str) -> str:
    """ICT name → Live Link column, written out by hand (independent of solver.names)."""
    base = ict[0].upper() + ict[1:]
    return base[:-2] + "Left" if base.endswith("_L") else base[:-2] + "Right" if base.endswith("_R") else base


def rows_of(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def head_rvec(yaw_about_y=0.0, pitch_about_x=0.0, roll_about_z=0.0):
    """OpenCV camera-from-model rvec of a head rotated right-handedly about the model axes."""
    H = (cv2.Rodrigues(np.array([0.0, yaw_about_y, 0.0]))[0] @ cv2.Rodrigues(np.array([pitch_about_x, 0.0, 0.0]))[0]
         @ cv2.Rodrigues(np.array([0.0, 0.0, roll_about_z]))[0])
    return cv2.Rodrigues(np.diag([1.0, -1.0, -1.0]) @ H)[0].ravel()


def test_ict_names_are_the_rig(ict_rig):
    assert ICT_NAMES == ict_rig.names  # the hand-written list above is ICT-FaceKit's


def test_written_take_reads_back_positionally_like_a_real_take(tmp_path):
    real_header = rows_of(shared_path("captures", "livelinkface", *REAL_TAKES[0]))[0]
    rng = np.random.default_rng(3)
    T = 20
    w = rng.uniform(0, 1, (T, len(ICT_NAMES)))
    ypr = rng.uniform(-0.4, 0.4, (T, 3))
    times = np.arange(T) / 30.0
    path = tmp_path / "take.csv"
    write_livelink_csv(path, ICT_NAMES, w, times, ypr, head_convention="facecap", fps=None)  # the source's rows
    rows = rows_of(path)
    # the same 63 columns in the same order as the app's own take (the count column spelt as today's app)
    assert rows[0] == [real_header[0], "BlendshapeCount", *real_header[2:]]
    pos = {name: i for i, name in enumerate(rows[0])}  # read by position, as consumers do
    col = {n: k for k, n in enumerate(ICT_NAMES)}
    for k, row in enumerate(rows[1:]):
        assert len(row) == 63 and all(cell != "" for cell in row)
        assert row[pos["Timecode"]] == f"00:00:00:{2 * k:02d}.000"  # FF counts at 60/s in a 30 fps take
        assert row[pos["BlendshapeCount"]] == "61"
        v = {name: float(row[i]) for name, i in pos.items() if i >= 2}
        for name, j in col.items():
            if llf_name(name) in v:
                assert v[llf_name(name)] == pytest.approx(w[k, j], abs=1e-9)
        for merged in ("BrowInnerUp", "CheekPuff"):
            lo = merged[0].lower() + merged[1:]
            assert v[merged] == pytest.approx((w[k, col[lo + "_L"]] + w[k, col[lo + "_R"]]) / 2, abs=1e-9)
        assert v["TongueOut"] == 0.0
        assert [v[c] for c in EYE_COLUMNS] == [0.0] * 6
        assert [v["HeadYaw"], v["HeadPitch"], v["HeadRoll"]] == pytest.approx(
            [-ypr[k, 0], ypr[k, 1], -ypr[k, 2]], abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("spelling", ["BlendShapeCount", "BlendshapeCount"])
@pytest.mark.parametrize("parts", REAL_TAKES, ids=[p[1] for p in REAL_TAKES])
def test_real_take_round_trip(tmp_path, parts, spelling):
    text = shared_path("captures", "livelinkface", *parts).read_text()
    assert text.startswith("Timecode,BlendShapeCount,")
    src = tmp_path / "in.csv"
    src.write_text(text.replace("BlendShapeCount", spelling, 1))
    take = read_livelink_csv(src)
    assert take.count_column == spelling
    out = tmp_path / "out.csv"
    write_livelink_csv(out, take.names, take.weights, take.times, take.head_ypr, take.eye_ypr,
                       count_column=take.count_column, fps=None)
    back = read_livelink_csv(out)
    assert back.names == take.names and back.count_column == spelling
    np.testing.assert_allclose(back.weights, take.weights, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back.head_ypr, take.head_ypr, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back.eye_ypr, take.eye_ypr, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back.times, take.times, rtol=0, atol=1e-3)
    assert out.read_text() == src.read_text()  # in fact byte for byte what the app wrote


def test_reader_reads_eye_columns():
    path = shared_path("captures", "livelinkface", *REAL_TAKES[2])
    take = read_livelink_csv(path)
    rows = rows_of(path)
    header = rows[0]
    for j, name in enumerate(EYE_COLUMNS):
        expected = [float(r[header.index(name)]) for r in rows[1:]]
        np.testing.assert_array_equal(take.eye_ypr[:, j], expected)
    assert take.head_convention == "livelink"


def test_head_signs_follow_the_app(tmp_path):
    """HeadYaw > 0 turning to the performer's right, HeadPitch > 0 chin down, HeadRoll > 0 tilting to
    the left shoulder (model +x is the performer's left, +y up, +z out of the face)."""
    a = 0.3
    cases = {  # rotation → expected (HeadYaw, HeadPitch, HeadRoll)
        "turn right (face normal toward -x)": (head_rvec(yaw_about_y=-a), [a, 0, 0]),
        "chin down (face normal toward -y)": (head_rvec(pitch_about_x=a), [0, a, 0]),
        "tilt to left shoulder (top toward +x)": (head_rvec(roll_about_z=-a), [0, 0, a]),
    }
    ypr = np.array([rvec_to_ypr(r) for r, _ in cases.values()])
    path = tmp_path / "t.csv"
    write_livelink_csv(path, ["jawOpen"], np.zeros((3, 1)), np.arange(3) / 30, ypr, head_convention="facecap", fps=None)
    take = read_livelink_csv(path)
    np.testing.assert_allclose(take.head_ypr, [e for _, e in cases.values()], atol=1e-9)
    np.testing.assert_allclose(head_ypr_to_livelink(head_ypr_to_livelink(ypr)), ypr)


def solve_like(T=10):
    """A solve result: rig names, (T, N) weights with NaN rows for lost frames, times from 0."""
    names = ["jawOpen", "eyeBlink_L", "eyeBlink_R"]
    w = np.column_stack([np.linspace(0, 0.9, T), np.full(T, 0.2), np.full(T, 0.4)])
    head = np.column_stack([np.linspace(0, 0.09, T), np.zeros(T), np.zeros(T)])
    w[[0, 4, 5]] = np.nan
    head[[0, 4, 5]] = np.nan
    return names, w, np.arange(T) / 30.0, head


@pytest.mark.parametrize("lost, jaw, tc_rows", [
    ("hold", [0.1, 0.1, 0.2, 0.3, 0.3, 0.3, 0.6, 0.7, 0.8, 0.9], 10),
    ("interpolate", [0.1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9], 10),
    ("zero", [0.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.6, 0.7, 0.8, 0.9], 10),
    ("drop", [0.1, 0.2, 0.3, 0.6, 0.7, 0.8, 0.9], 7),
])
def test_lost_frames_never_leave_empty_cells(tmp_path, lost, jaw, tc_rows):
    names, w, times, head = solve_like()
    path = tmp_path / "t.csv"
    write_livelink_csv(path, names, w, times, head, head_convention="facecap", lost=lost, fps=None)
    rows = rows_of(path)[1:]
    assert len(rows) == tc_rows and all(c != "" for r in rows for c in r)
    take = read_livelink_csv(path)
    np.testing.assert_allclose(take.weights[:, take.names.index("JawOpen")], jaw, atol=1e-9)
    np.testing.assert_allclose(take.weights[:, take.names.index("EyeBlinkRight")], np.where(
        np.array(jaw) == 0, 0.0, 0.4) if lost == "zero" else 0.4, atol=1e-9)
    np.testing.assert_allclose(take.head_ypr[:, 0], -np.array(jaw) / 10, atol=1e-9)  # yaw tracks jaw here
    expected_times = times if lost != "drop" else np.delete(times, [0, 4, 5])
    np.testing.assert_allclose(take.times, expected_times, atol=1e-3)


def test_a_channel_never_tracked_is_written_zero(tmp_path):
    w = np.column_stack([np.linspace(0, 1, 5), np.full(5, np.nan)])  # mouthClose never solved
    w[2] = np.nan  # and one lost frame
    path = tmp_path / "t.csv"
    write_livelink_csv(path, ["jawOpen", "mouthClose"], w, np.arange(5) / 30, lost="drop", fps=None)
    take = read_livelink_csv(path)
    assert take.n_frames == 4
    np.testing.assert_allclose(take.weights[:, take.names.index("JawOpen")], [0, 0.25, 0.75, 1])
    assert (take.weights[:, take.names.index("MouthClose")] == 0).all()


def test_timecode_start_and_values_format(tmp_path):
    path = tmp_path / "t.csv"
    w = np.array([[-1e-12, 1.05], [-0.2, 0.5]])
    write_livelink_csv(path, ["mouthClose", "jawOpen"], w, [0.0, 1 / 60], head_ypr=[[-1e-13, 0, 0]] * 2,
                       start_time="13:13:04:31.652")
    rows = rows_of(path)
    assert [r[0] for r in rows[1:]] == ["13:13:04:31.652", "13:13:04:32.652"]
    assert parse_timecode(rows[2][0]) - parse_timecode(rows[1][0]) == pytest.approx(1 / 60)
    cells = [c for r in rows[1:] for c in r[2:]]
    assert not any(c.startswith("-0.0000000000") for c in cells)
    assert all(len(c.split(".")[1]) == 10 for c in cells)  # '%.10f' like the app
    take = read_livelink_csv(path)
    j, c = take.names.index("JawOpen"), take.names.index("MouthClose")
    assert take.weights[0, j] == pytest.approx(1.05)  # above 1 is kept, as the app does
    assert take.weights[1, c] == 0.0  # negatives are written 0
    assert len(take.names) == 52 and LIVELINK_COLUMNS[:2] == ["Timecode", "BlendshapeCount"]


def test_bad_input(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("keep me")
    with pytest.raises(FacecapError, match="matches a Live Link Face channel"):
        write_livelink_csv(path, ["foo", "bar"], np.zeros((2, 2)), [0, 1])
    with pytest.raises(FacecapError, match="no tracked frame"):
        write_livelink_csv(path, ["jawOpen"], np.full((2, 1), np.nan), [0, 1])
    with pytest.raises(ValueError, match="weights must be"):
        write_livelink_csv(path, ["jawOpen"], np.zeros((2, 2)), [0, 1])
    with pytest.raises(ValueError, match="head_ypr must be"):
        write_livelink_csv(path, ["jawOpen"], np.zeros((2, 1)), [0, 1], head_ypr=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="count_column"):
        write_livelink_csv(path, ["jawOpen"], np.zeros((2, 1)), [0, 1], count_column="Count")
    with pytest.raises(ValueError, match="lost must be"):
        write_livelink_csv(path, ["jawOpen"], np.zeros((2, 1)), [0, 1], lost="skip")
    assert path.read_text() == "keep me"  # nothing half-written
    assert not list(tmp_path.glob("*.tmp"))
