"""Issue 17: a frame range to solve (``--start``/``--end``, settings ``frame_start``/``frame_end``),
applied in one place (the session) for every entry point, with one clear error for a bad range."""

from __future__ import annotations

import numpy as np
import pytest

from solver.cli import main
from solver.errors import FacecapError
from solver.geometry.camera import Camera
from solver.landmarks.io import read_landmarks
from solver.retarget.livelink import read_livelink_csv
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from tests.solver import test_solve_cli
from tests.solver.test_solve_cli import run_error, solve_args

setup = test_solve_cli.setup        # the solve tests' fixture: a small rig, camera and landmark file


def test_the_range_solves_only_those_frames_at_their_true_times(setup, capsys):
    d, _W = setup
    assert main(solve_args(d, "--no-prior", "--jaw-mode", "fixed", "--start", "3", "--end", "8")) == 0
    assert "solved 6 frames (1 without a face)" in capsys.readouterr().out
    take = read_livelink_csv(d / "w.csv")
    assert take.weights.shape[0] == 6
    whole = read_landmarks(d / "lm.csv")
    np.testing.assert_allclose(take.times - take.times[0], whole.times[3:9] - whole.times[3], atol=2e-3)


def test_the_range_gives_the_whole_solves_weights_on_its_frames(setup):
    """Frames before the range are not read: the range's first frame is solved as a first frame,
    so only later frames are compared, loosely (the filters restart there)."""
    d, _W = setup
    rig_args = ["--no-prior", "--jaw-mode", "fixed"]
    assert main(solve_args(d, *rig_args, out="all.csv")) == 0
    assert main(solve_args(d, *rig_args, "--start", "6", out="part.csv")) == 0
    whole, part = read_livelink_csv(d / "all.csv"), read_livelink_csv(d / "part.csv")
    assert part.weights.shape[0] == 6
    assert np.abs(part.weights[-3:] - whole.weights[-3:]).mean() < 0.05


@pytest.mark.parametrize("words, message", [
    (["--start", "8", "--end", "3"], "empty frame range"),
    (["--start", "40"], "outside the take (frames 0–11)"),
    (["--end", "-2"], "--end must be a whole number"),
])
def test_a_bad_range_is_one_clear_error(setup, capsys, words, message):
    d, _W = setup
    err = run_error(capsys, solve_args(d, "--no-prior", *words))
    assert message in err


def test_a_range_between_the_takes_frames_is_one_clear_error():
    """Frame numbers the take skips (a landmark file of frames 0–4 and 20–24): the range 10–15 holds none."""
    frames = np.r_[0:5, 20:25]
    rng = np.random.default_rng(0)
    from solver.rig import Rig

    rig = Rig(rng.normal(0, 5, (80, 3)), rng.normal(0, 0.5, (1, 80, 3)), ["jawOpen"], landmark_vertices=np.arange(68))
    take = TakeSource.from_arrays(np.full((10, 68, 2), np.nan), frames / 30, frames)
    session = CaptureSession(rig, Camera.guess(640, 480), None, CaptureSettings(frame_start=10, frame_end=15))
    with pytest.raises(FacecapError, match="no frame of the take is in the frame range 10–15"):
        session.run(take)


def test_reading_stops_after_the_range():
    """A video take is not decoded past the range's end."""
    read = []

    def frames():
        for f in range(100):
            read.append(f)
            yield f, f / 30, None
    take = TakeSource(frames(), 100, (640, 480), 30.0, "v", (0, 99)).restricted(2, 4)
    assert [f for f, _, _ in take.frames] == [2, 3, 4]
    assert read == [0, 1, 2, 3, 4, 5]


def test_a_video_take_detects_only_the_frames_of_the_range(tmp_path):
    """Frames before the range are decoded but not detected; nothing after it is decoded."""
    import cv2

    from solver.landmarks.source import LandmarkSource

    path = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    for i in range(12):
        writer.write(np.full((48, 64, 3), 20 * i % 256, np.uint8))
    writer.release()

    class Counting(LandmarkSource):
        seen: list = []

        def process(self, image, index=0):
            self.seen.append(index)
            return None
    source = Counting()
    take = TakeSource.from_video(path, detector=source).restricted(3, 5)
    assert [f for f, _, _ in take.frames] == [3, 4, 5]
    assert source.seen == [3, 4, 5]
