"""Neutral calibration (solver.fitting.neutral and the session's two passes): a performer whose face
is not the rig's rests at zero, with marked neutral frames or found ones, and what is not at rest."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError
from solver.fitting.neutral import landmark_modes, neutral_offsets, rest_candidates
from solver.geometry.camera import Camera
from solver.prior.terms import GaussianPrior, RidgePrior, SumPrior, TemporalPrior, prior_at_rest
from solver.rig import Rig
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.pose import project

CAMERA = Camera.guess(640, 480)
#: camera-from-rig: the rig's +z (out of the face) toward the camera, +y up → image up
R_FRONT = np.diag([1.0, -1.0, -1.0])
T_FRONT = np.array([0.0, 0.0, 55.0])
REST = 30            # the take's first frames are at rest


def face_rig(seed: int = 0) -> Rig:
    """A 68-point 'face' (a rounded cloud) with 8 smooth-ish shapes."""
    rng = np.random.default_rng(seed)
    neutral = np.c_[rng.uniform(-6, 6, 68), rng.uniform(-8, 5, 68), np.zeros(68)]
    neutral[:, 2] = 3.0 - 0.06 * neutral[:, 0] ** 2 - 0.03 * neutral[:, 1] ** 2
    deltas = rng.normal(0, 0.6, (8, 68, 3)) * [1.0, 1.0, 0.3]
    return Rig(neutral, deltas, [f"shape{i}" for i in range(8)], landmark_vertices=np.arange(68))


def performer_take(rig: Rig, seed: int = 1, offset_cm: float = 0.15, noise_px: float = 0.3):
    """(landmarks (T, 68, 2), times, true weights (T, N)): another face (every landmark moved by
    ~``offset_cm``) at rest for :data:`REST` frames, then held expressions of one or two shapes."""
    rng = np.random.default_rng(seed)
    # partly along the shapes (a face that looks like an expression of the rig), partly not
    look = rng.uniform(0.2, 0.5, rig.n_shapes) * (rng.random(rig.n_shapes) < 0.5)
    face = (rig.neutral.astype(np.float64) + np.tensordot(look, rig.deltas.astype(np.float64), axes=1)
            + rng.normal(0, offset_cm, (68, 3)) * [1.0, 1.0, 0.3])
    T = 120
    W = np.zeros((T, rig.n_shapes))
    for start in range(REST, T, 10):
        shapes = rng.choice(rig.n_shapes, size=rng.integers(1, 3), replace=False)
        W[start:start + 10, shapes] = rng.uniform(0.3, 0.9, len(shapes))
    pts = np.empty((T, 68, 2))
    for k in range(T):
        rvec = cv2.Rodrigues(cv2.Rodrigues(np.array([0.05 * np.sin(k / 15), 0.12 * np.sin(k / 23), 0.0]))[0]
                             @ R_FRONT)[0]
        X = face + np.tensordot(W[k], rig.deltas.astype(np.float64), axes=1)
        pts[k] = project(X, rvec, T_FRONT, CAMERA.K) + rng.normal(0, noise_px, (68, 2))
    return pts, np.arange(T) / 30.0, W


def solve(rig, pts, times, mode="auto", marked=None, prior=None):
    take = TakeSource.from_arrays(pts, times)
    take.neutral_frames = marked
    settings = CaptureSettings(jaw_mode="fixed", neutral_calibration=mode, gaze=False)
    return CaptureSession(rig, CAMERA, prior if prior is not None else RidgePrior(2.0), settings).run(take)


@pytest.fixture(scope="module")
def scene():
    rig = face_rig()
    pts, times, W = performer_take(rig)
    return rig, pts, times, W


def test_another_face_rests_at_zero_with_found_or_marked_rest(scene):
    rig, pts, times, W = scene
    off = solve(rig, pts, times, "off")
    found = solve(rig, pts, times)
    marked = solve(rig, pts, times, marked=list(range(REST)))
    rest_off = np.abs(off.weights[:REST]).mean()
    assert rest_off > 0.08                                       # another face reads as expressions
    for r in (found, marked):
        assert np.abs(r.weights[:REST]).mean() < 0.25 * rest_off
        # and the expressions are read from the performer's rest, closer to the truth
        assert np.abs(r.weights - W).mean() < 0.6 * np.abs(off.weights - W).mean()
    assert marked.neutral_source == "marked frames" and found.neutral_source is not None
    assert off.neutral_offsets is None and found.neutral_offsets.shape == (68, 3)
    # the frames taken as at rest are told, in the form --neutral-frames reads back
    from solver.options import parse_frame_list

    assert set(found.rest_frames) <= set(range(REST)) and len(found.rest_frames) >= 10
    told = found.rest_summary().split("at rest in frames ")[1]
    assert parse_frame_list(told) == sorted(found.rest_frames)
    assert marked.rest_summary() == "marked frames" and off.rest_summary() is None


def test_marked_frames_without_a_face_are_a_clear_error(scene):
    rig, pts, times, _ = scene
    lost = pts.copy()
    lost[:5] = np.nan
    with pytest.raises(FacecapError, match="marked neutral"):
        solve(rig, lost, times, marked=[0, 1, 2, 3, 4])


def test_offsets_move_the_neutral_onto_the_rest_frames(scene):
    rig, pts, times, _ = scene
    r = solve(rig, pts, times, "off")
    off = neutral_offsets(rig, CAMERA, r.landmarks[:REST], r.rvecs[:REST], r.tvecs[:REST], "fixed")
    again = neutral_offsets(Rig(rig.neutral + off, rig.deltas, rig.names, landmark_vertices=np.arange(68)),
                            CAMERA, r.landmarks[:REST], r.rvecs[:REST], r.tvecs[:REST], "fixed")
    assert np.abs(again).max() < 0.02 * np.abs(off).max() + 1e-3   # nothing left to move


def test_mode_is_the_frequent_position_not_the_mean():
    rng = np.random.default_rng(0)
    samples = rng.normal(0, 0.01, (100, 68, 3))
    samples[:40] += 1.0                                      # 40 % of frames hold another position
    m = landmark_modes(samples)
    assert np.abs(m).max() < 0.02 and np.abs(np.median(samples, 0)).max() < 1.0
    cands = rest_candidates(samples, np.arange(100) / 30.0)
    assert "every frame" in cands and "first second" in cands
    assert any(np.abs(c - 1.0).max() < 0.05 for c in cands.values())   # the held position's cluster


def test_prior_at_rest_keeps_the_covariance_and_drops_the_mean():
    mean = np.array([0.3, 0.1])
    g = GaussianPrior(mean, np.diag([0.04, 0.09]), lam=4.0)
    s = SumPrior(g, TemporalPrior(300.0))
    r = prior_at_rest(s)
    gr = r.terms[0]
    assert np.allclose(gr.mean, 0) and np.allclose(gr.precision, g.precision) and np.allclose(g.mean, mean)
    assert r.terms[1] is not s.terms[1] and r.terms[1].weight == 300.0
    assert gr.value_grad_hess(np.zeros(2))[0] == 0.0
    ridge = RidgePrior(2.0)
    assert prior_at_rest(ridge) is ridge and prior_at_rest(None) is None


def test_the_rest_head_rotation_is_the_identity_for_the_rigs_own_face():
    """Frames of the rig's own face at rest: the inner points and all 68 pose it alike."""
    from solver.fitting.neutral import rest_head_rotation

    rig = face_rig()
    rvec = cv2.Rodrigues(R_FRONT)[0].ravel()
    rng = np.random.default_rng(5)
    pts = np.array([project(rig.neutral.astype(np.float64), rvec, T_FRONT, CAMERA.K) + rng.normal(0, 0.2, (68, 2))
                    for _ in range(5)])
    M = rest_head_rotation(rig, CAMERA, pts, np.tile(rvec, (5, 1)), np.tile(T_FRONT, (5, 1)))
    assert np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))) < 0.5
    none = rest_head_rotation(rig, CAMERA, pts[:0], np.zeros((0, 3)), np.zeros((0, 3)))   # no rest frame
    assert np.array_equal(none, np.eye(3))


def test_rest_frames_are_the_nearest_quarter_and_at_least_three():
    from solver.fitting.neutral import REST_FRACTION, rest_frames

    rng = np.random.default_rng(2)
    rest = rng.normal(0, 0.1, (68, 3))
    samples = np.repeat(rest[None], 40, axis=0) + rng.normal(0, 0.01, (40, 68, 3))
    samples[::2] += 0.5                                       # every other frame holds an expression
    near = rest_frames(samples, rest)
    assert len(near) == round(REST_FRACTION * 40) and (near % 2 == 1).all()
    assert len(rest_frames(samples[:4], rest)) == 3           # a short take still gives three



def _eye_ratio(p: np.ndarray) -> float:
    return (np.linalg.norm(p[1] - p[5]) + np.linalg.norm(p[2] - p[4])) / (2 * np.linalg.norm(p[0] - p[3]))


def _held_take(src, dst, pick, seconds: float, jitter_px: float = 0.5, at_start: bool = False,
               lids: float = 1.0) -> slice:
    """``src``'s landmark file with the frame ``pick(points (T, 68, 2))`` chooses held for
    ``seconds`` (repeated, with ``jitter_px`` of detector-like noise on every point) in its place,
    or ``at_start`` before the take's first frame, its lid points squeezed to ``lids`` of their
    opening (about each eye's centre line); the held frames' slice."""
    lines = src.read_text().splitlines()
    names, rows = lines[1].split(","), [r.split(",") for r in lines[2:]]
    xy = [(names.index(f"x{i}"), names.index(f"y{i}")) for i in range(68)]
    pts = np.array([[[float(r[a]), float(r[b])] for a, b in xy] for r in rows])
    k, n, rng = int(pick(pts)), round(seconds * 30), np.random.default_rng(0)
    frame = pts[k].copy()
    for eye in (list(range(36, 42)), list(range(42, 48))):
        centre = frame[eye, 1].mean()
        frame[eye, 1] = centre + lids * (frame[eye, 1] - centre)
    held = [list(rows[k]) for _ in range(n)]
    for r in held:
        for (a, b), (x, y) in zip(xy, frame):
            r[a], r[b] = f"{x + rng.normal(0, jitter_px):.3f}", f"{y + rng.normal(0, jitter_px):.3f}"
    out = held + rows if at_start else rows[:k] + held + rows[k + 1:]
    for f, r in enumerate(out):
        r[0], r[1] = str(f), f"{f / 30:.6f}"
    dst.write_text("\n".join(lines[:2] + [",".join(r) for r in out]) + "\n")
    return slice(0, n) if at_start else slice(k, k + n)


@pytest.fixture(scope="module")
def single_face_landmarks(tmp_path_factory):
    """``single_face.mp4``'s landmark file from the default detector (``python -m solver landmarks``)."""
    from solver.cli import main
    from tests.conftest import shared_path

    out = tmp_path_factory.mktemp("single_face") / "lm.csv"
    assert main(["landmarks", "--video", str(shared_path("videos", "single_face.mp4")), "--out", str(out)]) == 0
    return out


def _solve_held(landmarks, tmp_path, pick, seconds: float = 4.0, at_start: bool = False, lids: float = 1.0):
    """Solve ``landmarks`` with ``pick``'s frame held for ``seconds`` (4 s: of the take's 6.4 s) as
    a user does (``solve --landmarks``, the default prior and neutral calibration); (take, held slice)."""
    from solver.cli import main
    from solver.retarget.livelink import read_livelink_csv
    from tests.conftest import shared_path

    held = _held_take(landmarks, tmp_path / "held.csv", pick, seconds, at_start=at_start, lids=lids)
    assert main(["solve", "--rig", str(shared_path("rigs", "ict_facekit")), "--landmarks",
                 str(tmp_path / "held.csv"), "--quiet", "--no-quality", "--out", str(tmp_path / "w.csv")]) == 0
    return read_livelink_csv(tmp_path / "w.csv"), held


@pytest.mark.slow
def test_eyes_held_shut_for_most_of_a_take_are_not_its_rest(single_face_landmarks, tmp_path):
    """``single_face.mp4``'s real blink held shut for 4 s, as a performer crying with her eyes
    shut. Each candidate rest used to be scored by its mean over the trial frames, so a state held
    in most frames won by its count: the shut eyes became the rest (eyeBlink 0.00 on them,
    eyeWide 1.0 and mouthFrown 0.93 on the open face). Each state of the face now counts once
    (:func:`solver.fitting.neutral.pick_rest`). And the eyes read fully shut: against the take's
    median aspect ratio (then shut) the hold was no blink, and its lids read 0.85 / 0.82 against the
    rig's closure; now against the rest's eyes (:func:`solver.tracking.gaze.open_levels`) it is eyes
    held shut, at its own level (0.91 / 0.96)."""
    take, held = _solve_held(single_face_landmarks, tmp_path,
                             lambda p: np.argmin([_eye_ratio(q[36:42]) + _eye_ratio(q[42:48]) for q in p]))
    col = lambda *names: [take.names.index(n) for n in names]  # noqa: E731
    assert (np.median(take.weights[held][:, col("eyeBlink_L", "eyeBlink_R")], axis=0) > 0.88).all()   # shut
    assert take.weights[:16, col("eyeWide_L", "eyeWide_R")].max() < 0.3                 # open is not wide
    assert take.weights[:16].mean() < 0.1                                               # rest is rest


@pytest.mark.slow
def test_a_smile_held_for_most_of_a_take_is_not_its_rest(single_face_landmarks, tmp_path):
    """The clip's widest mouth (its smile) held for 4 s: before, it became the rest (median
    mouthSmile 0.004 over the hold)."""
    take, held = _solve_held(single_face_landmarks, tmp_path, _widest_mouth)
    col = lambda *names: [take.names.index(n) for n in names]  # noqa: E731
    assert np.median(take.weights[held][:, col("mouthSmile_L", "mouthSmile_R")]) > 0.7
    assert take.weights[:16, col("mouthFrown_L", "mouthFrown_R", "mouthPucker")].max() < 0.3
    assert take.weights[:16].mean() < 0.1


def _widest_mouth(p):
    return np.argmax(np.linalg.norm(p[:, 54] - p[:, 48], axis=1) / np.linalg.norm(p[:, 45] - p[:, 36], axis=1))


@pytest.mark.slow
@pytest.mark.parametrize("what", ["smile", "blink"])
def test_a_take_that_opens_with_an_expression_held_still_finds_its_rest(single_face_landmarks, tmp_path, what):
    """The take opens with an expression held for 2 s (a performer who starts sad and looking
    down): its first second is then that expression, and single_face's own rest (its first 0.6 s,
    before the smile it holds for most of the clip) is a state of 12–14 % of the frames. Clusters
    of under 15 % were no candidate rest, so the rig's neutral (the held smile: mean |w| 0.101 over
    the clip's first 16 frames, the smile itself 0.66) or the clip's smile (after a held blink:
    0.238 there, the held smile 0.01) was taken; clusters of 8 % now are
    (:data:`solver.fitting.neutral.MIN_CANDIDATE_FRACTION`, with
    :data:`~solver.fitting.neutral.BRIEF_REST_MARGIN`)."""
    pick = _widest_mouth if what == "smile" else (
        lambda p: np.argmin([_eye_ratio(q[36:42]) + _eye_ratio(q[42:48]) for q in p]))
    take, held = _solve_held(single_face_landmarks, tmp_path, pick, seconds=2.0, at_start=True)
    col = lambda *names: [take.names.index(n) for n in names]  # noqa: E731
    resting = take.weights[held.stop + 4:held.stop + 16]        # the clip's own first frames, settled
    assert resting.mean() < 0.05, resting.mean()
    assert np.median(take.weights[held][:, col("mouthSmile_L", "mouthSmile_R")]) > 0.85   # both hold a smile


@pytest.mark.slow
def test_a_take_that_opens_with_narrowed_lids_rests_with_open_eyes(single_face_landmarks, tmp_path):
    """The take opens with the lids narrowed to half their opening for 2 s (a sad look down) over
    the clip's resting face. The face's states barely see the eyes, so the look was taken for the
    rest and the clip's own open eyes read eyeWide 0.98; a candidate now also comes with its eyes
    open (:data:`solver.fitting.neutral.NARROWED_REST`)."""
    take, held = _solve_held(single_face_landmarks, tmp_path, lambda p: 5, seconds=2.0, at_start=True, lids=0.5)
    col = lambda *names: [take.names.index(n) for n in names]  # noqa: E731
    resting = take.weights[held.stop + 4:held.stop + 16]
    assert resting[:, col("eyeWide_L", "eyeWide_R")].max() < 0.3
    assert resting.mean() < 0.05, resting.mean()
    assert take.weights[held.stop:, col("eyeBlink_L", "eyeBlink_R")].max() > 0.9      # the clip's blink
