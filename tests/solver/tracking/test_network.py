"""solver.tracking.network: the detector's own blendshape scores as a measurement of the shapes 68
points barely see, measured from the take's level; and the scores' collection from MediaPipe."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera
from solver.landmarks import mediapipe_source as mb
from solver.landmarks.scores import TakeScores
from solver.prior.terms import RidgePrior
from solver.rig import Rig
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.network import QUIET_SHAPES, network_targets
from solver.tracking.pose import project
from tests.conftest import has_task_model, shared_path
from tests.solver.synthetic_eyes import FRONTAL, face_landmarks

CAMERA = Camera.guess(640, 480)
T_FRONT = np.array([0.0, 0.0, 40.0])
RVEC = cv2.Rodrigues(FRONTAL)[0].ravel()
NAMES = ["cheekPuff_L", "cheekPuff_R", "jawOpen"]
SCORE_NAMES = ["cheekPuff", "jawOpen", "mouthSmileLeft"]


def puff_rig() -> Rig:
    """cheekPuff moves the cheeks' contour points outward by a fraction of a pixel (barely seen);
    jawOpen drops the chin and the lower lip (well seen)."""
    L = face_landmarks()
    D = np.zeros((len(NAMES), 68, 3))
    D[0, 1:6, 0], D[1, 11:16, 0] = -0.02, 0.02
    D[2, 5:12, 1] = -1.0
    D[2, 55:60, 1] = -0.8
    return Rig(L, D, NAMES, landmark_vertices=np.arange(68))


def test_targets_are_measured_from_the_takes_median_and_only_for_quiet_shapes():
    s = TakeScores()
    for f, (puff, jaw) in enumerate([(0.2, 0.1)] * 6 + [(0.6, 0.9), (1.0, 0.9)]):
        s.add(f, SCORE_NAMES, np.array([puff, jaw, 0.8]))
    t = network_targets(s, NAMES)
    assert set(t) == set(range(8))
    assert t[0] == [(0, 0.0, 1.0), (1, 0.0, 1.0)]             # the take's level reads as rest
    assert t[6] == [(0, pytest.approx(0.5), 1.0), (1, pytest.approx(0.5), 1.0)]
    assert t[7] == [(0, pytest.approx(1.0), 1.0), (1, pytest.approx(1.0), 1.0)]
    # the jaw and the smile are the landmarks' to measure: never targets
    assert {c for row in t.values() for c, _, _ in row} == {0, 1}
    assert "jawOpen" not in QUIET_SHAPES and not any(n.startswith("mouthSmile") for n in QUIET_SHAPES)


def test_blinks_are_measured_from_the_takes_open_level_to_its_fullest_blinks():
    """Each eye from its own range: the right eye's blinks peak at 0.5 (the network's reading of
    this performer's shut eye), read as 1; the left eye never leaves its level: no target."""
    names = ["eyeBlink_L", "eyeBlink_R", "jawOpen"]
    s = TakeScores()
    right = np.full(100, 0.2)
    right[[20, 21, 22, 60, 61, 62]] = [0.35, 0.5, 0.35, 0.35, 0.5, 0.35]
    for f in range(100):
        s.add(f, ["eyeBlinkLeft", "eyeBlinkRight"], np.array([0.3 + 0.01 * (f % 3), right[f]]))
    t = network_targets(s, names)
    assert {c for row in t.values() for c, _, _ in row} == {1}                      # the right eye only
    got = {f: v for f, row in t.items() for c, v, k in row}
    assert got[0] == 0.0 and got[21] == pytest.approx(1.0, abs=0.02) and got[20] == pytest.approx(0.5, abs=0.05)
    assert all(k == 5.0 for row in t.values() for _, _, k in row)
    assert network_targets(s, names, blink_scale=0.0) is None                        # blinks off: none left


def test_no_scores_or_no_quiet_shape_on_the_rig_gives_no_targets():
    assert network_targets(None, NAMES) is None and network_targets(TakeScores(), NAMES) is None
    s = TakeScores()
    s.add(0, SCORE_NAMES, np.array([0.5, 0.5, 0.5]))
    assert network_targets(s, ["jawOpen", "mouthSmile_L"]) is None
    with pytest.raises(ValueError, match="names differ"):
        s.add(1, ["jawOpen"], np.array([0.5]))


def _puff_take(weights: np.ndarray, scores: TakeScores | None) -> TakeSource:
    rig = puff_rig()
    rng = np.random.default_rng(1)
    pts = np.array([project(rig.neutral + np.tensordot(w, rig.deltas, axes=1), RVEC, T_FRONT, CAMERA.K)
                    + rng.normal(0, 0.3, (68, 2)) for w in weights])
    take = TakeSource.from_arrays(pts, np.arange(len(weights)) / 30.0)
    take.neutral_frames, take.scores = list(range(10)), scores
    return take


def test_the_networks_puff_joins_the_fit_and_the_rest_stays_at_rest():
    """A take that puffs its cheeks (too little for the landmarks to show) and opens its jaw: with
    the network's scores the solved puff follows them; without, it stays near 0. The network's
    resting level (0.15) is not read as a puff, and its jawOpen is not taken."""
    T = 60
    W = np.zeros((T, 3))
    W[30:40, :2] = 1.0
    W[45:55, 2] = 0.6
    scores = TakeScores()
    for f in range(T):
        scores.add(f, SCORE_NAMES, np.array([0.95 if 30 <= f < 40 else 0.15, 0.0, 0.0]))

    def solve(weight, s=scores):
        settings = CaptureSettings(jaw_mode="fixed", gaze=False, network_weight=weight)
        return CaptureSession(puff_rig(), CAMERA, RidgePrior(50.0), settings).run(_puff_take(W, s)).weights

    without, with_term = solve(0.0), solve(200.0)
    assert without[30:40, :2].mean() < 0.3
    assert with_term[30:40, :2].mean() > 0.7
    assert np.abs(with_term[:30, :2]).max() < 0.05 and np.abs(with_term[40:, :2]).max() < 0.05
    # the jaw is measured by the landmarks alone: the network's 0 there changes nothing
    np.testing.assert_allclose(with_term[45:55, 2], without[45:55, 2], atol=0.02)
    assert with_term[45:55, 2].mean() == pytest.approx(0.6, abs=0.08)
    np.testing.assert_allclose(solve(200.0, None), without, atol=1e-9)    # no scores: as before


@pytest.mark.slow
@pytest.mark.skipif(not mb._package_dirs("mediapipe"), reason="mediapipe not installed")
def test_a_mediapipe_video_take_collects_the_networks_scores():
    if not has_task_model():     # it ships with the extension, not always here
        pytest.skip("no face_landmarker.task")
    take = TakeSource.from_video(shared_path("videos", "single_face.mp4"), "mediapipe", eyes=False, scores=True)
    frames = [f for f, _, p in take.restricted(0, 5).frames if p is not None]
    scores = take.scores
    assert scores.error is None and sorted(scores.by_frame) == frames and len(frames) == 6
    assert len(scores.names) == 51 and "cheekPuff" in scores.names and "_neutral" not in scores.names
    values = np.array(list(scores.by_frame.values()))
    assert values.min() >= 0.0 and values.max() <= 1.0
    assert TakeSource.from_video(shared_path("videos", "single_face.mp4"), "mediapipe").scores is None   # not asked for
    dlib = TakeSource.from_video(shared_path("videos", "single_face.mp4"), "dlib", eyes=False, scores=True)
    assert [f for f, _, p in dlib.restricted(0, 2).frames if p is not None] == sorted(dlib.scores.by_frame) == [0, 1, 2]


def test_a_landmark_files_scores_reach_the_take(tmp_path):
    from solver.landmarks.io import LandmarkTrack, read_landmarks, write_landmarks_csv

    rig = puff_rig()
    pts = np.array([project(rig.neutral, RVEC, T_FRONT, CAMERA.K)] * 4)
    track = LandmarkTrack(np.arange(4), np.arange(4) / 30.0, pts, 640, 480)
    track.scores = TakeScores()
    for f in range(4):
        track.scores.add(f, SCORE_NAMES, np.array([0.2, 0.0, 0.0]))
    write_landmarks_csv(tmp_path / "scored.csv", track)
    take = TakeSource.from_track(read_landmarks(tmp_path / "scored.csv"))
    assert take.scores.names == SCORE_NAMES and sorted(take.scores.by_frame) == [0, 1, 2, 3]


def test_scores_are_asked_for_only_when_the_solve_reads_them():
    assert CaptureSettings().uses_network_scores
    assert not CaptureSettings(network_weight=0.0).uses_network_scores
    assert not CaptureSettings(neutral_calibration="off").uses_network_scores   # nothing to measure from
    assert not CaptureSettings(actor_calibration="online").uses_network_scores
    assert CaptureSettings(actor_calibration="take").uses_network_scores


def test_the_tasks_landmarkers_own_scores_come_with_its_face_without_a_second_pass():
    """On the Tasks API the scores come with the landmarks: those of the face the source follows
    (here the larger of two), and no second landmarker is loaded."""
    from solver.landmarks.detectors import MediaPipeSource

    class TasksMesh:
        api = "face_landmarker"
        last_scores_: list = []

        def detect(self, rgb):
            small = np.c_[np.linspace(0.1, 0.2, 478), np.linspace(0.1, 0.3, 478)]
            large = np.c_[np.linspace(0.4, 0.9, 478), np.linspace(0.2, 0.9, 478)]
            self.last_scores_ = [(["cheekPuff"], np.array([0.1])), (["cheekPuff"], np.array([0.7]))]
            return [small, large]

        def close(self):
            pass

    src = MediaPipeSource(fallback=False)
    src._mesh = TasksMesh()
    image = np.zeros((200, 200, 3), np.uint8)
    assert src.process(image, 0) is not None
    names, values = src.scores(image)
    assert names == ["cheekPuff"] and values.tolist() == [0.7]
    assert not src._scorers and src.scores_error_ is None
