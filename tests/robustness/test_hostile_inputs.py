"""The corpus of hostile inputs users reported (issue: 68 of 216 gave no clear line or changed a
file): each case now ends in one clear error line with every file intact, or in a warning and a
correct result. The batch's cases are in ``test_hostile_batch.py``."""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.robustness.hostile_helpers import (JAW, NAMES, NOT_UTF8, T, assert_one_line_error, assert_untouched, make_case,
                             snapshot, solve_argv, write_flat_video, write_track)
from solver.cli import main
from solver.landmarks.io import LandmarkTrack, read_landmarks
from solver.retarget.livelink import read_livelink_csv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return make_case(tmp_path_factory.mktemp("hostile"))


@pytest.fixture
def case(base, tmp_path):
    for p in base.iterdir():
        shutil.copy(p, tmp_path / p.name)
    return tmp_path


def run(capsys, argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def error_of(capsys, argv, *fragments):
    code, _out, err = run(capsys, argv)
    return assert_one_line_error(code, err, *fragments)


def case_points(case):
    return read_landmarks(case / "lm.csv").points


# ----------------------------------------------------------------------------- encodings
@pytest.mark.parametrize("flag", ["camera", "landmark-vertices", "landmarks"])
def test_non_utf8_input_is_one_line(case, capsys, flag):
    (case / "bad").write_bytes(NOT_UTF8)
    before = snapshot(case)
    error_of(capsys, solve_argv(case, **{flag: case / "bad"}), "not a text file (not UTF-8)")
    assert_untouched(case, before)


def test_non_utf8_capture_in_train_prior(case, capsys):
    (case / "bad.csv").write_bytes(NOT_UTF8)
    before = snapshot(case)
    error_of(capsys, ["train-prior", "--rig", case / "rig.npz", "--captures", case / "bad.csv",
                      "--out", case / "p2.npz"], "not a text file (not UTF-8)")
    assert_untouched(case, before)


# ----------------------------------------------------------------------------- outputs never replace inputs
def test_train_prior_out_equal_to_capture(case, capsys):
    before = snapshot(case)
    error_of(capsys, ["train-prior", "--rig", case / "rig.npz", "--captures", case / "train.csv",
                      "--out", case / "train.csv"], "is also an input")
    assert_untouched(case, before)


@pytest.mark.parametrize("spelling", ["same", "symlink", "dotted"])
def test_solve_out_equal_to_landmarks(case, capsys, spelling):
    out = {"same": case / "lm.csv", "dotted": case / "." / "lm.csv", "symlink": case / "link.csv"}[spelling]
    if spelling == "symlink":
        os.symlink(case / "lm.csv", out)
    before = snapshot(case)
    error_of(capsys, solve_argv(case, out=out), "is also an input")
    assert_untouched(case, before)


def test_capture_matching_no_rig_shape(case, capsys):
    from solver.retarget.livelink import write_weights_csv

    write_weights_csv(case / "other.csv", ["foo", "bar"], np.random.default_rng(0).uniform(0, 1, (40, 2)),
                      np.arange(40) / 30)
    before = snapshot(case)
    error_of(capsys, ["train-prior", "--rig", case / "rig.npz", "--captures", case / "other.csv",
                      "--out", case / "p2.npz"], "matches a shape of the rig")
    assert_untouched(case, before)


# ----------------------------------------------------------------------------- mismatched inputs
def test_landmarks_of_another_video_are_refused():
    from solver.validate import check_track_for_video
    from solver.errors import InputFileError

    pts = np.full((169, 68, 2), 100.0)
    other = LandmarkTrack(np.arange(169), np.arange(169) / 30, pts, 960, 540)
    with pytest.raises(InputFileError, match="960x540 images but v.mp4 is 640x360"):
        check_track_for_video(other, 640, 360, 72, 30.0, False, "L.csv", "v.mp4")
    no_size = LandmarkTrack(np.arange(169), np.arange(169) / 30, pts)
    with pytest.raises(InputFileError, match="frames up to 168 but v.mp4 has about 72"):
        check_track_for_video(no_size, 640, 360, 72, 30.0, False, "L.csv", "v.mp4")
    slow = LandmarkTrack(np.arange(72), np.arange(72) / 24, pts[:72], 640, 360)
    with pytest.raises(InputFileError, match="24.000 frames/s but v.mp4 at 30.000"):
        check_track_for_video(slow, 640, 360, 72, 30.0, False, "L.csv", "v.mp4")
    check_track_for_video(LandmarkTrack(np.arange(72), np.arange(72) / 30, pts[:72], 640, 360),
                          640, 360, 72, 30.0, False, "L.csv", "v.mp4")  # its own video: fine


def test_image_folder_of_mixed_sizes(tmp_path, capsys):
    from solver.errors import InputFileError
    from solver.landmarks.video import open_video

    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(4):
        size = (360, 640) if k < 2 else (540, 960)
        cv2.imwrite(str(folder / f"f{k:02d}.png"), np.full(size + (3,), 80, np.uint8))
    with pytest.raises(InputFileError, match="f02.png: is 960x540 but the folder's first image is 640x360"):
        list(open_video(folder))
    pytest.importorskip("dlib")
    error_of(capsys, ["landmarks", "--video", folder, "--no-cnn", "--out", tmp_path / "L.csv"],
             "must have the same size")
    assert not (tmp_path / "L.csv").exists() and not list(tmp_path.glob(".*tmp*"))


def test_camera_of_another_resolution_is_rescaled(case, capsys):
    """Same aspect ratio: the intrinsics scale with the image (identical solve); another aspect
    ratio is an error (see solver.validate.check_camera_for_image for why not a warning)."""
    (case / "cam2x.json").write_text(json.dumps(dict(fx=1600, fy=1600, cx=639.5, cy=479.5, width=1280, height=960)))
    assert main(solve_argv(case, out="a.csv")) == 0
    assert main(solve_argv(case, out="b.csv", camera=case / "cam2x.json")) == 0
    np.testing.assert_allclose(read_livelink_csv(case / "b.csv").weights, read_livelink_csv(case / "a.csv").weights,
                               atol=1e-6)
    capsys.readouterr()
    (case / "hd.json").write_text(json.dumps(dict(fx=1500, fy=1500, cx=959.5, cy=539.5, width=1920, height=1080)))
    error_of(capsys, solve_argv(case, out="c.csv", camera=case / "hd.json"),
             "calibrated for 1920x1080", "take is 640x480", "calibrate at the take's size")
    assert not (case / "c.csv").exists()


# ----------------------------------------------------------------------------- damaged .npz files
def _corrupt(src: Path, dst: Path, how: str) -> Path:
    data = bytearray(src.read_bytes())
    if how == "truncated":
        data = data[: len(data) // 2]
    elif how == "bad crc":
        with zipfile.ZipFile(src) as zf:
            info = max(zf.infolist(), key=lambda i: i.file_size)
        k = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200  # inside its data
        data[k] ^= 0xFF
    elif how == "text":
        data = bytearray(b"this is not a zip file\n")
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("how", ["truncated", "bad crc", "text"])
@pytest.mark.parametrize("flag", ["rig", "prior"])
def test_damaged_npz(case, capsys, flag, how):
    bad = _corrupt(case / f"{flag}.npz", case / f"bad_{flag}.npz", how)
    before = snapshot(case)
    argv = solve_argv(case, **{flag: bad})
    if flag == "prior":
        argv = [a for a in argv if a not in ("--prior-method", "ridge")]
    error_of(capsys, argv, str(bad))
    assert_untouched(case, before)


def test_damaged_aam(case, tmp_path, capsys):
    from solver.errors import InputFileError
    from solver.landmarks.aam import AAM

    np.savez(case / "aam.npz", format=np.array("facecap-aam-1"), mean_shape=np.zeros((68, 2)),
             shape_basis=np.zeros((3, 136)), blob=np.zeros(5000))
    for how in ("truncated", "bad crc", "text"):
        bad = _corrupt(case / "aam.npz", case / f"aam_{how}.npz", how)
        with pytest.raises(InputFileError, match="not a readable AAM .npz|damaged"):
            AAM.load(bad)
    video = write_flat_video(case / "v.mp4", 5)
    before = snapshot(case)
    error_of(capsys, solve_argv(case, landmarks=None, video=video, aam=case / "aam_bad crc.npz"), "aam_bad crc.npz")
    assert_untouched(case, before)


def test_npz_header_announcing_more_than_it_holds(tmp_path):
    """A member whose header says (10¹², ) float64 is refused before anything is allocated."""
    from solver.errors import InputFileError
    from solver.fileio import read_npz

    header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    header["shape"] = (10**12,)
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as zf:
        with zf.open("neutral.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(fh, header)
            fh.write(b"\0" * 64)
    with pytest.raises(InputFileError, match="announces 8000000000000 bytes"):
        read_npz(tmp_path / "huge.npz", "rig")
    np.savez(tmp_path / "obj.npz", a=np.array([{"x": 1}], dtype=object))
    with pytest.raises(InputFileError, match="Python objects"):
        read_npz(tmp_path / "obj.npz", "rig")


# ----------------------------------------------------------------------------- one bad frame
def _jaw(path):
    return read_livelink_csv(path).weights[:, NAMES.index("jawOpen")]


@pytest.mark.parametrize("damage, reason", [
    (lambda p: p * 1e9, "coordinates beyond"),
    (lambda p: p * 1e300, "coordinates beyond"),
    (lambda p: p.mean(0) + 3.0 * (p - p.mean(0)), "size jumped"),
    (lambda p: p + [300.0, 0.0], "face radii"),
    (lambda p: np.full_like(p, 7.0), "collapsed"),
    (lambda p: p[::-1].copy(), "shape changed"),                  # landmarks in the wrong order
    (lambda p: p.mean(0) + (p - p.mean(0)) @ [[0.0, 1.0], [-1.0, 0.0]], "turned 90°"),
])
def test_one_absurd_frame_is_rejected_not_spoiling_the_take(case, capsys, damage, reason):
    pts = case_points(case)
    assert main(solve_argv(case, out="clean.csv")) == 0
    pts[7] = damage(pts[7])
    write_track(case / "bad.csv", pts)
    code, out, err = run(capsys, solve_argv(case, landmarks=case / "bad.csv", out="w.csv"))
    assert code == 0, err
    warning = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert len(warning) == 1 and "1 of 30 frames rejected" in warning[0] and "frame 7" in warning[0]
    assert reason in warning[0], warning[0]
    jaw, clean = _jaw(case / "w.csv"), _jaw(case / "clean.csv")
    assert np.isnan(jaw[7])                                       # the rejected frame is lost
    ok = np.arange(T) != 7
    assert np.abs(jaw[ok] - clean[ok]).max() < 0.03               # every other frame as without it
    assert np.abs(jaw[ok] - JAW).max() < 0.1


def test_one_12px_outlier_landmark_is_not_rejected(case):
    from solver.session import CaptureSession
    from solver.take import TakeSource, resolve_camera
    from solver.prior.terms import RidgePrior
    from solver.rig import Rig

    pts = case_points(case)
    pts[12, 30] += 12.0
    rig = Rig.load(case / "rig.npz")
    take = TakeSource.from_track(LandmarkTrack(np.arange(T), np.arange(T) / 30, pts, 640, 480))
    result = CaptureSession(rig, resolve_camera(str(case / "cam.json"), (640, 480)), RidgePrior(5)).run(take)
    assert result.n_rejected == 0 and not result.warnings and result.n_lost == 0


def test_take_with_nothing_solved_warns(case, capsys):
    pts = case_points(case) * 1e9
    write_track(case / "bad.csv", pts)
    code, _out, err = run(capsys, solve_argv(case, landmarks=case / "bad.csv"))
    assert code == 0
    assert "no frame was solved" in err and "30 of 30 frames rejected" in err
    assert np.isnan(read_livelink_csv(case / "w.csv").weights).all()


# ----------------------------------------------------------------------------- frame order
@pytest.mark.parametrize("frames, times, message", [
    ([0, 1, 1, 3], [0.0, 0.1, 0.2, 0.3], "row 3 (frame 1) repeats the row before"),
    ([0, 2, 1, 3], [0.0, 0.1, 0.2, 0.3], "row 3 (frame 1) goes backwards"),
    ([0, 1, 2, 3], [0.0, 0.1, 0.05, 0.3], "times 0.1 → 0.05"),
    ([0, 1, 2, 3], [0.0, 0.1, 0.1, 0.3], "repeats the row before (times"),
])
def test_duplicated_unsorted_frames_and_backwards_times(case, capsys, frames, times, message):
    pts = case_points(case)[:4]
    lines = (case / "lm.csv").read_text().splitlines()[:2]
    rows = [f"{f},{t}," + ",".join(f"{v:.3f}" for v in p.ravel()) for f, t, p in zip(frames, times, pts)]
    (case / "bad.csv").write_text("\n".join(lines + rows) + "\n")
    before = snapshot(case)
    error_of(capsys, solve_argv(case, landmarks=case / "bad.csv"), message, "must increase strictly")
    assert_untouched(case, before)


# ----------------------------------------------------------------------------- not regular files
def test_fifo_as_landmarks_does_not_hang(case):
    os.mkfifo(case / "pipe.csv")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "solver", *map(str, solve_argv(case, landmarks=case / "pipe.csv"))],
                       capture_output=True, text=True, env=env, timeout=120)
    assert_one_line_error(r.returncode, r.stderr, "is a FIFO (named pipe), not a regular file")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_as_landmarks(case, capsys):
    error_of(capsys, solve_argv(case, landmarks="/dev/zero"), "is a device or socket")


def test_oversized_text_input(case, capsys):
    with open(case / "huge.csv", "wb") as fh:
        fh.truncate(3 << 30)  # sparse: 3 GiB announced, nothing stored
    error_of(capsys, solve_argv(case, landmarks=case / "huge.csv"), "is too large for a landmark file")


# ----------------------------------------------------------------------------- camera and landmark vertices
@pytest.mark.parametrize("camera, message", [
    (dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480, dist=[0.1, 0.01, 0.0]), "'dist' has 3 coefficients"),
    (dict(fx=1e308, fy=800, cx=319.5, cy=239.5, width=640, height=480), "focal lengths fx=1e+308"),
    (dict(fx=800, fy=800, cx=1e9, cy=239.5, width=640, height=480), "principal point"),
    (dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640.5, height=480), "whole pixel counts"),
    (dict(fx=True, fy=800, cx=319.5, cy=239.5, width=640, height=480), "must be numbers"),
    (dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480, dist=[1e5, 0, 0, 0]), "implausible"),
])
def test_bad_camera_values(case, capsys, camera, message):
    (case / "cam.json").write_text(json.dumps(camera))
    error_of(capsys, solve_argv(case), message)
    assert not (case / "w.csv").exists()


@pytest.mark.parametrize("indices, message", [
    ([10] * 68, "index 10 is listed 68 times"),
    (list(range(10, 77)) + [10], "index 10 is listed 2 times (landmarks 0, 67)"),
    ([True] * 68, "expected a JSON list of 68 vertex indices"),
])
def test_bad_landmark_vertices(case, capsys, indices, message):
    (case / "lmv.json").write_text(json.dumps(indices))
    error_of(capsys, solve_argv(case), message)


def test_collinear_landmark_vertices(case, capsys):
    from solver.rig import Rig

    rig = Rig.load(case / "rig.npz")
    neutral = rig.neutral.copy()
    neutral[rig.landmark_vertices] = np.linspace(0, 1, 68)[:, None] * [1.0, 2.0, 0.5]
    Rig(neutral, rig.deltas, rig.names, rig.landmark_vertices).save(case / "line.npz")
    error_of(capsys, solve_argv(case, rig=case / "line.npz"), "lie on one point or one line")


# ----------------------------------------------------------------------------- other commands
def test_train_aam_absurd_ref_iod_fails_at_once(case, capsys):
    write_track(case / "l.csv", case_points(case))
    t = time.perf_counter()
    error_of(capsys, ["train-aam", "--video", case / "lm.csv", "--landmarks", case / "l.csv",
                      "--ref-iod", "1e6", "--out", case / "m.npz"], "--ref-iod must be a number from 16 to 256")
    assert time.perf_counter() - t < 5 and not (case / "m.npz").exists()
    error_of(capsys, ["train-aam", "--video", case / "lm.csv", "--landmarks", case / "l.csv",
                      "--ref-iod", "nan", "--out", case / "m.npz"], "--ref-iod must be")


@pytest.mark.parametrize("square", ["nan", "inf", "-1", "0"])
def test_calibrate_bad_square(tmp_path, capsys, square):
    error_of(capsys, ["calibrate", "--images", tmp_path, "--square", square, "--out", tmp_path / "c.json"],
             "--square must be a number > 0")


# ----------------------------------------------------------------------------- output locations
def test_unwritable_output_folder_fails_before_the_work(case, capsys):
    error_of(capsys, solve_argv(case, out="/proc/facecap-test/w.csv"), "cannot create files in /proc")


def test_full_disk_is_found_before_the_work(case, capsys, monkeypatch):
    import errno

    import solver.fileio as fileio

    def full(_fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(fileio.os, "fsync", full)
    error_of(capsys, solve_argv(case), "cannot write in", "No space left on device")
    assert not (case / "w.csv").exists()


def test_failing_final_write_keeps_the_old_output(case, capsys, monkeypatch):
    import errno

    import solver.fileio as fileio

    (case / "w.csv").write_text("old result\n")
    real_replace = os.replace

    def full(src, dst):
        if str(dst).endswith("w.csv"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst)
    monkeypatch.setattr(fileio.os, "replace", full)
    error_of(capsys, solve_argv(case), "w.csv: cannot write (No space left on device); free some space")
    assert (case / "w.csv").read_text() == "old result\n"
    assert not [p for p in case.iterdir() if ".tmp" in p.name]


@pytest.mark.parametrize("argv_of, name", [
    (lambda d: solve_argv(d), "w.csv"),
    (lambda d: ["train-prior", "--rig", d / "rig.npz", "--captures", d / "train.csv", "--out", d / "p.npz"], "p.npz"),
])
def test_outputs_have_normal_permissions(case, capsys, argv_of, name):
    old = os.umask(0o027)
    try:
        assert main([str(a) for a in argv_of(case)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((case / name).stat().st_mode) == 0o640


# ----------------------------------------------------------------------------- warnings
def test_prior_matching_few_shapes_warns(case, capsys):
    from solver.retarget.livelink import write_weights_csv

    rng = np.random.default_rng(2)
    write_weights_csv(case / "jaw.csv", ["jawOpen"], rng.uniform(0, 1, (60, 1)), np.arange(60) / 30)
    code, out, err = run(capsys, ["train-prior", "--rig", case / "rig.npz", "--captures", case / "jaw.csv",
                                  "--out", case / "p.npz"])
    assert code == 0, err
    line, = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert "move only 1 of the rig's 6 shapes" in line and "mouthSmileLeft" in line


# ----------------------------------------------------------------------------- SIGTERM / Ctrl-C
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_leaves_no_temporary_file_and_the_old_output(tmp_path, sig, code):
    """``landmarks`` streams rows to a temporary CSV; a signal mid-video removes it, keeps the old
    output and exits 128 + the signal number."""
    pytest.importorskip("dlib")
    # long enough that the run is surely still streaming when the signal comes: with 400 frames
    # (~6 s here) one CI simulation on a loaded machine saw the run finish first (exit 0, bpy 5.3.1's
    # venv); not reproduced in 14 tries, but the margin costs nothing, the run is stopped anyway
    video = write_flat_video(tmp_path / "v.mp4", 4000, (320, 240))
    out = tmp_path / "L.csv"
    out.write_text("old\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "solver", "landmarks", "--video", str(video), "--no-cnn",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    deadline = time.time() + 120
    def staged():   # the rows stream into a temporary file in the run's staging folder
        return list(tmp_path.glob(".facecap-stage.*/.L.csv.*.tmp*")) + list(tmp_path.glob(".L.csv.*.tmp*"))

    while not staged() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert ("terminated" if sig == signal.SIGTERM else "interrupted") in stderr and "Traceback" not in stderr
    assert out.read_text() == "old\n"
    assert not list(tmp_path.glob(".L.csv.*")) and not list(tmp_path.glob(".facecap-stage.*"))


# ----------------------------------------------------------------------------- a hostile-input sweep (fuzz)
@pytest.mark.parametrize("step, rate", [(1e6, "1e-06"), (1e-5, "1e+05")])
def test_times_at_an_absurd_rate_are_one_line(case, capsys, step, rate):
    """Times 10⁶ s apart ended ``--format llf`` in a ZeroDivisionError (and a manifest's take in
    'internal error'); 10⁻⁵ s apart were taken for a 100,000 fps take (10⁻⁹ s apart wrote a Live
    Link file whose every timecode was 00:00:00:00.000)."""
    write_track(case / "bad.csv", case_points(case), times=np.arange(T) * step)
    before = snapshot(case)
    error_of(capsys, solve_argv(case, landmarks=case / "bad.csv") + ["--format", "llf"],
             f"{rate} frames per second", "must be seconds")
    assert_untouched(case, before)


def test_a_take_slower_than_half_a_frame_per_second_resamples(case, capsys):
    """A take at 0.02 frames/s (an image folder at ``--fps 0.02``) is legal; its Live Link rows
    were a ZeroDivisionError (its rate was rounded to 0)."""
    write_track(case / "slow.csv", case_points(case)[:3], times=np.arange(3) * 50.0)
    code, _out, err = run(capsys, solve_argv(case, landmarks=case / "slow.csv", out="w.csv")
                          + ["--format", "llf", "--neutral-calibration", "off"])
    assert code == 0, err
    assert len(read_livelink_csv(case / "w.csv").times) == 9000     # 150 s at 60 rows/s


def test_a_video_damaged_midway_warns_that_its_take_ends_early(tmp_path):
    """A file whose data is zeroed from a third of the way on decoded 13 of its 40 frames and then
    ended, as if the take were 13 frames long (landmarks, solve: exit 0, no word); now one warning
    per reader says so. The whole file, and a reader stopped early, warn nothing."""
    import warnings

    from solver.errors import FacecapWarning
    from solver.landmarks.video import open_video

    data = bytearray(write_flat_video(tmp_path / "v.mp4", 40).read_bytes())
    moov = data.find(b"moov")
    cut = int(moov * 0.3)
    data[cut:moov - 8] = bytes(moov - 8 - cut)
    (tmp_path / "cut.mp4").write_bytes(bytes(data))
    reader = open_video(tmp_path / "cut.mp4")
    with pytest.warns(FacecapWarning, match=r"decoding stopped after 13 of the 40 frames .* only frames 0–12"):
        assert len(list(reader)) == 13
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(list(reader)) == 13                       # once per reader
        assert len(list(open_video(tmp_path / "v.mp4"))) == 40
        assert len(list(open_video(tmp_path / "cut.mp4").frames(limit=5))) == 5


def test_an_output_among_an_input_folders_frames_or_meshes_is_refused(case, capsys):
    """``fit-actor --rig SET --out SET/expressions/`` wrote the actor's neutral.obj among the
    template's expressions (the input rig then had a shape named 'neutral'); ``calibrate --images
    DIR --out DIR/b0.png`` replaced a photo with JSON, ``landmarks --video DIR --overlay
    DIR/f000.png`` a frame with the contact sheet. Each is refused before any work; a camera JSON
    beside the photos is fine."""
    from solver.rig import Rig, write_obj_set

    write_obj_set(Rig.load(case / "rig.npz"), case / "set")
    (case / "frames").mkdir()
    for k in range(3):
        cv2.imwrite(str(case / "frames" / f"f{k:03d}.png"), np.full((48, 64, 3), 90, np.uint8))
    before = snapshot(case)
    for argv in (["fit-actor", "--rig", case / "set", "--landmark-vertices", case / "lmv.json", "--landmarks",
                  case / "lm.csv", "--no-prior", "--out", f"{case / 'set' / 'expressions'}/"],
                 ["calibrate", "--images", case / "frames", "--out", case / "frames" / "f000.png"],
                 ["landmarks", "--video", case / "frames", "--overlay", case / "frames" / "f000.png",
                  "--out", case / "l.csv"]):
        error_of(capsys, argv, "is in the input folder", "write it to another folder")
    assert_untouched(case, before)
    code, _out, err = run(capsys, ["calibrate", "--images", case / "frames", "--out", case / "frames" / "cam.json"])
    assert "is in the input folder" not in err                 # fails later: no checkerboard in them


@pytest.mark.parametrize("names, message", [
    (["jawOpen", "jawopen"], "several shapes are named jawOpen, jawopen"),
    (["jawOpen", " "], "shape 2 has an empty name"),
])
def test_shape_names_the_weights_csv_cannot_tell_apart_are_refused(case, capsys, names, message):
    """A rig with shapes 'jawOpen' and 'jawopen' (or one named '') solved, and wrote a weights CSV
    that retarget and evaluate then refused ('appears 2 times') or misread (a column without a name)."""
    from solver.rig import Rig

    rig = Rig.load(case / "rig.npz")
    Rig(rig.neutral, rig.deltas[:2], names, rig.landmark_vertices).save(case / "names.npz")
    before = snapshot(case)
    error_of(capsys, solve_argv(case, rig=case / "names.npz"), message)
    assert_untouched(case, before)


def test_a_rig_whose_shapes_move_no_landmark_is_refused(case, capsys):
    """Every expression equal to the neutral (or shapes that move only vertices off the 68
    landmarks) solved with exit 0, every weight 0 on every frame."""
    from solver.rig import Rig

    rig = Rig.load(case / "rig.npz")
    deltas = rig.deltas.copy()
    deltas[:, rig.landmark_vertices] = 0.0
    Rig(rig.neutral, deltas, rig.names, rig.landmark_vertices).save(case / "still.npz")
    before = snapshot(case)
    error_of(capsys, solve_argv(case, rig=case / "still.npz"), "none of the rig's 6 shapes moves any of its 68")
    assert_untouched(case, before)


def test_evaluate_mesh_flags_with_weights_ground_truth_are_refused(case, capsys):
    """``--gt-landmarks``/``--correspondences``/``--gt-frame`` align ground-truth meshes; with
    ``--gt-weights`` they were ignored without a word, even naming a file that does not exist."""
    argv = ["evaluate", "--rig", case / "rig.npz", "--weights", case / "train.csv", "--gt-weights", case / "train.csv"]
    error_of(capsys, argv + ["--gt-landmarks", case / "missing.json"], "--gt-landmarks is only for --gt-meshes")
    error_of(capsys, argv + ["--correspondences", case / "c.json", "--gt-frame", "3"],
             "--correspondences, --gt-frame are only for --gt-meshes")
