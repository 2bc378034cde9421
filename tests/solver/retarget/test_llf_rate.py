"""Live Link Face files that real consumers play correctly (issue 17).

NeuroSync_Player (``animation_loader.load_animation``) drops the column named exactly
``BlendshapeCount`` (the current app's spelling) and both it and pylivelinkface's
``send_recording.py`` stream the rows at a fixed 60 per second, ignoring the timecodes. facecap
therefore writes the current spelling and, by default, 60 rows per second at the take's true times.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from solver.cli import main
from solver.retarget.livelink import (COUNT_COLUMN, LLF_FPS, LIVELINK_SHAPES, parse_llf_fps, read_livelink_csv,
                                      resample_rows, write_livelink_csv)
from tests.conftest import shared_path

SOURCE_RATES = [24000 / 1001, 30.0, 60.0]


def play_like_a_live_link_player(path):
    """What NeuroSync_Player and pylivelinkface do with a file: read the header, drop the columns
    named exactly ``Timecode`` and ``BlendshapeCount`` (a missing one is an error, as pandas'
    ``drop`` raises KeyError), then play one row every 1/60 s whatever the timecodes say.

    Returns the column names, the time each row is shown (s from the start) and the (rows, 61) values.
    """
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    drop = {header.index("Timecode"), header.index("BlendshapeCount")}   # ValueError when absent
    keep = [i for i in range(len(header)) if i not in drop]
    values = np.array([[float(r[i]) for i in keep] for r in rows[1:]])
    return [header[i] for i in keep], np.arange(len(values)) / 60.0, values


def smooth_take(fps: float, seconds: float = 2.0, lost=()):
    """Frames of a take at ``fps``: jawOpen and the head yaw follow known smooth curves of time."""
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    jaw = 0.5 + 0.4 * np.sin(2 * np.pi * 0.8 * t)
    yaw = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    w = np.column_stack([jaw, np.full(n, 0.25)])
    head = np.column_stack([yaw, np.zeros(n), np.zeros(n)])
    w[list(lost)] = np.nan
    return ["jawOpen", "eyeBlink_L"], w, t, head


def test_the_player_reproduction_can_fail(tmp_path):
    """The stand-in player rejects the older spelling, as NeuroSync_Player does."""
    path = tmp_path / "old.csv"
    write_livelink_csv(path, *smooth_take(30)[:3], count_column="BlendShapeCount")
    with pytest.raises(ValueError):
        play_like_a_live_link_player(path)


@pytest.mark.parametrize("fps", SOURCE_RATES, ids=["23.976", "30", "60"])
def test_players_see_the_true_duration_and_values(tmp_path, fps):
    names, w, t, head = smooth_take(fps)
    path = tmp_path / "take.csv"
    write_livelink_csv(path, names, w, t, head, head_convention="facecap")    # the default: 60 rows/s
    columns, shown, values = play_like_a_live_link_player(path)
    assert columns == [*LIVELINK_SHAPES, "HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                       "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]
    duration = len(t) / fps                                   # the frames' duration, the last one included
    assert abs(len(shown) / 60.0 - duration) <= 1 / 120      # played at 60/s: the take's true duration
    jaw = values[:, columns.index("JawOpen")]
    np.testing.assert_allclose(jaw, np.interp(shown, t, w[:, 0]), atol=1e-9)   # linear between frames
    on_curve = shown <= t[-1]
    true_jaw = 0.5 + 0.4 * np.sin(2 * np.pi * 0.8 * shown)
    bound = (1 / fps) ** 2 / 8 * 0.4 * (2 * np.pi * 0.8) ** 2  # linear interpolation: h²/8 · max |f''|
    assert np.abs(jaw - true_jaw)[on_curve].max() <= bound + 1e-9   # the row shown at time s is the take at s
    yaw = values[:, columns.index("HeadYaw")]                 # the head is resampled too (app's sign: −yaw)
    np.testing.assert_allclose(yaw, -np.interp(shown, t, head[:, 0]), atol=1e-9)
    assert (values[:, columns.index("EyeBlinkLeft")] == 0.25).all()


@pytest.mark.parametrize("fps", SOURCE_RATES, ids=["23.976", "30", "60"])
def test_resampled_take_reads_back_at_60_with_true_timecodes(tmp_path, fps):
    names, w, t, head = smooth_take(fps, seconds=1.5)
    path = tmp_path / "take.csv"
    write_livelink_csv(path, names, w, t, head, head_convention="facecap", start_time="10:00:00:00.000")
    take = read_livelink_csv(path)
    assert take.fps == 60 and take.count_column == COUNT_COLUMN == "BlendshapeCount"
    rel = take.times - take.times[0]
    np.testing.assert_allclose(rel, np.arange(take.n_frames) / 60, atol=2e-5)   # FF advances by 1 per row
    assert take.times[0] == pytest.approx(36000.0)
    np.testing.assert_allclose(take.weights[:, take.names.index("JawOpen")], np.interp(rel, t, w[:, 0]), atol=1e-6)
    if fps == 60:                                             # already the app's rate: the rows as they are
        assert take.n_frames == len(t)
        np.testing.assert_allclose(take.weights[:, take.names.index("JawOpen")], w[:, 0], atol=1e-9)


def test_source_rate_and_other_rates(tmp_path):
    names, w, t, head = smooth_take(30)
    path = tmp_path / "take.csv"
    write_livelink_csv(path, names, w, t, fps=None)
    take = read_livelink_csv(path)
    assert take.n_frames == len(t) and take.fps == 30
    lines = path.read_text().splitlines()
    assert [ln.split(",")[0] for ln in lines[1:3]] == ["00:00:00:00.000", "00:00:00:02.000"]  # FF at 60/s
    write_livelink_csv(path, names, w, t, fps=24)
    take = read_livelink_csv(path)
    assert take.fps == 24 and take.n_frames == round(len(t) / 30 * 24)


@pytest.mark.parametrize("lost", ["hold", "interpolate", "zero", "drop"])
def test_lost_frames_follow_the_policy_when_resampled(tmp_path, lost):
    names, w, t, head = smooth_take(30, seconds=1.0, lost=[10, 11])
    path = tmp_path / "take.csv"
    write_livelink_csv(path, names, w, t, head, head_convention="facecap", lost=lost)
    take = read_livelink_csv(path)
    rel = take.times - take.times[0]
    jaw = take.weights[:, take.names.index("JawOpen")]
    assert np.isfinite(jaw).all()
    gap = (rel >= t[10] - 1e-6) & (rel < t[12] - 1e-6)        # rows shown while frames 10, 11 were lost
    if lost == "drop":
        assert not gap.any() and take.n_frames == 60 - 4      # their 4 rows left out, the rest at their times
        ok = np.flatnonzero(~np.isnan(w[:, 0]))
        np.testing.assert_allclose(jaw, np.interp(rel, t[ok], w[ok, 0]), atol=1e-6)
        return
    assert take.n_frames == 60 and gap.sum() == 4
    expected = {"hold": w[9, 0], "zero": 0.0}
    if lost == "interpolate":
        ok = np.flatnonzero(~np.isnan(w[:, 0]))
        np.testing.assert_allclose(jaw, np.interp(rel, t[ok], w[ok, 0]), atol=1e-6)
    else:
        np.testing.assert_allclose(jaw[gap][:3], expected[lost], atol=1e-6)   # the last gap row blends into frame 12


def test_angles_are_not_interpolated_the_long_way_round():
    t, v = resample_rows([0, 1 / 30], [[3.1], [-3.1]], 60.0, angle_columns=[0])
    assert len(t) == 4 and np.abs(v[:, 0]).min() > 3.08       # through ±π, not through 0


@pytest.mark.parametrize("spelling", ["BlendShapeCount", "BlendshapeCount"])
def test_both_spellings_read_and_the_current_one_written(tmp_path, spelling):
    text = shared_path("captures", "livelinkface", "jmtechart", "MySlate_3_Jason_Millers_iPhone.csv").read_text()
    src = tmp_path / "in.csv"
    src.write_text(text.replace("BlendShapeCount", spelling, 1))
    take = read_livelink_csv(src)
    assert take.count_column == spelling and take.fps == 60
    out = tmp_path / "out.csv"
    write_livelink_csv(out, take.names, take.weights, take.times, take.head_ypr, take.eye_ypr)
    back = read_livelink_csv(out)
    assert back.count_column == "BlendshapeCount"
    assert out.read_text() == src.read_text().replace(spelling, "BlendshapeCount", 1)   # a 60 fps take: same rows
    write_livelink_csv(out, take.names, take.weights, take.times, count_column="BlendShapeCount")
    assert read_livelink_csv(out).count_column == "BlendShapeCount"   # an older consumer can still ask for it


def test_retarget_writes_a_30fps_take_at_60_unless_told(tmp_path, capsys):
    src = shared_path("captures", "livelinkface", "alexdjulin_rom", "alex_rom_4.csv")
    take = read_livelink_csv(src)
    assert take.fps == 30 and take.count_column == "BlendShapeCount"
    out = tmp_path / "out.csv"
    assert main(["retarget", "--weights", str(src), "--mapping", "llf", "--format", "llf", "--out", str(out)]) == 0
    columns, shown, values = play_like_a_live_link_player(out)
    duration = take.times[-1] - take.times[0] + 1 / 30
    assert abs(len(shown) / 60 - duration) <= 1 / 120
    jaw = take.weights[:, take.names.index("JawOpen")]
    np.testing.assert_allclose(values[:, columns.index("JawOpen")],
                               np.interp(shown, take.times - take.times[0], jaw), atol=1e-6)
    assert main(["retarget", "--weights", str(src), "--mapping", "llf", "--format", "llf", "--llf-fps", "source",
                 "--out", str(out)]) == 0
    assert read_livelink_csv(out).n_frames == take.n_frames
    assert main(["retarget", "--weights", str(src), "--mapping", "llf", "--llf-fps", "fast", "--out", str(out)]) == 2
    assert "--llf-fps" in capsys.readouterr().err           # one error line (bad flags exit 2)


def test_parse_llf_fps():
    assert parse_llf_fps(None) == LLF_FPS == 60
    assert parse_llf_fps(" Source ") is None and parse_llf_fps("29.97") == 29.97
    for bad in ("0", "-5", "nan", "inf", "fast", "5000"):
        with pytest.raises(ValueError, match="source"):
            parse_llf_fps(bad)
