"""Live Link Face CSV reading and writing."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import InputFileError
from solver.retarget.livelink import format_timecode, parse_timecode, read_livelink_csv, write_weights_csv
from tests.conftest import shared_path

HEADER = ("Timecode,BlendshapeCount,EyeBlinkLeft,JawOpen,HeadYaw,HeadPitch,HeadRoll,"
          "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll\n")


def test_timecode_counts_frames_at_60_per_second():
    assert parse_timecode("00:00:01:30.000") == pytest.approx(1.5)
    assert parse_timecode("00:00:00:01.500") == pytest.approx(1.5 / 60)
    assert parse_timecode("01:02:03:00") == pytest.approx(3723.0)
    for t in (0.0, 1 / 60, 12.345678, 86399.99):
        assert parse_timecode(format_timecode(t)) == pytest.approx(t, abs=1e-5)
    with pytest.raises(ValueError):
        parse_timecode("12:00:00")


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    names = ["browInnerUp_L", "jawOpen", "mouthLeft"]
    w = rng.uniform(0, 1, (40, 3))
    w[5] = np.nan  # a lost frame
    times = 2.0 + np.arange(40) / 30.0
    head = rng.uniform(-0.3, 0.3, (40, 3))
    frames = np.arange(40) + 7
    path = tmp_path / "out" / "weights.csv"
    write_weights_csv(path, names, w, times, head, frames)
    take = read_livelink_csv(path)
    assert take.names == names
    np.testing.assert_allclose(take.weights, w, atol=1e-9)
    assert np.isnan(take.weights[5]).all()
    np.testing.assert_allclose(take.times, times, atol=2e-5)
    np.testing.assert_allclose(take.head_ypr, head, atol=1e-9)
    np.testing.assert_array_equal(take.frames, frames)
    assert take.fps == 30
    header = path.read_text().splitlines()[0].split(",")
    assert header[:2] == ["Timecode", "BlendShapeCount"]
    assert header[-4:] == ["HeadYaw", "HeadPitch", "HeadRoll", "frame"]
    assert not list(path.parent.glob("*.tmp"))  # atomic write leaves no temp file


def test_write_rejects_mismatched_shapes(tmp_path):
    with pytest.raises(ValueError, match="weights must be"):
        write_weights_csv(tmp_path / "w.csv", ["a", "b"], np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="times"):
        write_weights_csv(tmp_path / "w.csv", ["a"], np.zeros((3, 1)), np.zeros(2))
    assert not (tmp_path / "w.csv").exists()


def test_header_variant_and_eye_columns(tmp_path):
    path = tmp_path / "take.csv"
    path.write_text(HEADER
                    + "10:00:00:00.000,2,0.1,0.5,0.01,0.02,0.03,0,0,0,0,0,0\n"
                    + "10:00:00:02.000,2,0.2,1.04,0.01,0.02,0.03,0,0,0,0,0,0\n"
                    + "10:00:00:04.000,2,0.3,0.6,0.01,0.02,0.03,0,0,0,0,0,0\n")
    take = read_livelink_csv(path)
    assert take.names == ["EyeBlinkLeft", "JawOpen"]
    assert take.weights[1, 1] == pytest.approx(1.04)  # values above 1 are kept
    assert take.fps == 30  # FF advances by 2 per row at 30 fps
    np.testing.assert_allclose(take.times - take.times[0], [0, 1 / 30, 2 / 30])
    np.testing.assert_allclose(take.head_ypr[0], [0.01, 0.02, 0.03])
    assert take.frames is None


@pytest.mark.parametrize("row, message", [
    ("10:00:00:02.000,2,0.2,0.5,0,0,0,0,0,0,0,0\n", r":3: row has 12 cells"),
    ("10:00:00:02.000,2,0.2,abc,0,0,0,0,0,0,0,0,0\n", r":3: column 'JawOpen' has 'abc'"),
    ("10:00:02.000,2,0.2,0.5,0,0,0,0,0,0,0,0,0\n", r":3: bad timecode"),
    ("10:00:00:00.000,2,0.2,0.5,0,0,0,0,0,0,0,0,0\n", r"every data row has the Timecode 10:00:00:00"),
])
def test_malformed_rows_name_the_line(tmp_path, row, message):
    path = tmp_path / "bad.csv"
    path.write_text(HEADER + "10:00:00:00.000,2,0.1,0.5,0,0,0,0,0,0,0,0,0\n" + row)
    with pytest.raises(InputFileError, match=message):
        read_livelink_csv(path)


def test_bad_files(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        read_livelink_csv(tmp_path / "missing.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputFileError, match="empty"):
        read_livelink_csv(tmp_path / "empty.csv")
    (tmp_path / "other.csv").write_text("frame,time,x0,y0\n0,0,1,2\n")
    with pytest.raises(InputFileError, match="no 'Timecode' column"):
        read_livelink_csv(tmp_path / "other.csv")
    (tmp_path / "frame.csv").write_text("Timecode,BlendShapeCount,frame,JawOpen\n10:00:00:00.000,1,0,0.1\n"
                                        "10:00:00:01.000,1,-5,0.2\n")
    with pytest.raises(InputFileError, match=r":3: column 'frame' has '-5', expected a video frame number"):
        read_livelink_csv(tmp_path / "frame.csv")
    (tmp_path / "header.csv").write_text(HEADER)
    with pytest.raises(InputFileError, match="no data rows"):
        read_livelink_csv(tmp_path / "header.csv")


@pytest.mark.parametrize("parts, n_frames, fps", [
    (("alexdjulin_rom", "alex_rom_3.csv"), 4030, 30),
    (("alexdjulin_rom", "alex_rom_4.csv"), 3809, 30),
    (("jmtechart", "MySlate_3_Jason_Millers_iPhone.csv"), 328, 60),
])
def test_real_takes(parts, n_frames, fps):
    path = shared_path("captures", "livelinkface", *parts)
    take = read_livelink_csv(path)
    assert take.weights.shape == (n_frames, 52)
    assert take.names[0] == "EyeBlinkLeft" and take.names[-1] == "TongueOut"
    assert take.fps == fps
    assert np.all(np.diff(take.times) >= 0)
    duration = take.times[-1] - take.times[0]
    assert duration == pytest.approx((n_frames - 1) / fps, rel=0.02)
    assert np.nanmin(take.weights) >= 0 and np.nanmax(take.weights) < 1.1
    assert np.isfinite(take.head_ypr).all()
