"""A rest taken from another take of the performer (``TakeSource.rest_take``, ``--rest-take``): a
take that never rests keeps the expression it opens with, and the ways it can be misused are errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.errors import FacecapError
from solver.prior.terms import RidgePrior
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.pose import project
from tests.solver.fitting.test_neutral import CAMERA, R_FRONT, T_FRONT, face_rig

HELD = 45                # the take opens with one expression held this long


def performer(rig, seed: int = 3) -> np.ndarray:
    """Another face than the rig's: every landmark moved by ~1.5 mm, partly along the shapes."""
    rng = np.random.default_rng(seed)
    look = rng.uniform(0.2, 0.4, rig.n_shapes) * (rng.random(rig.n_shapes) < 0.5)
    return (rig.neutral.astype(np.float64) + np.tensordot(look, rig.deltas.astype(np.float64), axes=1)
            + rng.normal(0, 0.15, (68, 3)) * [1.0, 1.0, 0.3])


def frames_of(rig, face, W, seed: int, camera=CAMERA) -> np.ndarray:
    """(T, 68, 2) landmarks of ``face`` making expressions ``W`` while the head sways."""
    rng = np.random.default_rng(seed)
    pts = np.empty((len(W), 68, 2))
    for k in range(len(W)):
        rvec = cv2.Rodrigues(cv2.Rodrigues(np.array([0.05 * np.sin(k / 15), 0.12 * np.sin(k / 23), 0.0]))[0]
                             @ R_FRONT)[0]
        X = face + np.tensordot(W[k], rig.deltas.astype(np.float64), axes=1)
        pts[k] = project(X, rvec, T_FRONT, camera.K) + rng.normal(0, 0.3, (68, 2))
    return pts


def never_resting_weights(n_shapes: int, seed: int = 4) -> np.ndarray:
    """A take with no rest: shape 2 held at 0.7 for :data:`HELD` frames, then other expressions."""
    rng = np.random.default_rng(seed)
    W = np.zeros((120, n_shapes))
    W[:HELD, 2] = 0.7
    for start in range(HELD, 120, 15):
        shapes = rng.choice(n_shapes, size=2, replace=False)
        W[start:start + 15, shapes] = rng.uniform(0.3, 0.8, 2)
    return W


@pytest.fixture(scope="module")
def scene():
    rig = face_rig()
    face = performer(rig)
    W = never_resting_weights(rig.n_shapes)
    take_pts = frames_of(rig, face, W, seed=5)
    rest_pts = frames_of(rig, face, np.zeros((40, rig.n_shapes)), seed=6)   # the same face at rest
    return rig, W, take_pts, rest_pts


def solve(rig, pts, rest=None, settings=None, rest_frames=None, neutral_frames=None, camera=CAMERA):
    take = TakeSource.from_arrays(pts, np.arange(len(pts)) / 30.0, label="take")
    take.neutral_frames = neutral_frames
    if rest is not None:
        take.rest_take = TakeSource.from_arrays(rest, np.arange(len(rest)) / 30.0, label="rest.csv")
        take.rest_take.neutral_frames = rest_frames
    settings = settings or CaptureSettings(jaw_mode="fixed", gaze=False)
    return CaptureSession(rig, camera, RidgePrior(2.0), settings).run(take)


def test_a_take_that_never_rests_keeps_its_opening_expression_with_a_rest_take(scene):
    rig, W, take_pts, rest_pts = scene
    own = solve(rig, take_pts)
    rest = solve(rig, take_pts, rest_pts)
    err_own = np.abs(own.weights[:HELD] - W[:HELD]).mean()
    err_rest = np.abs(rest.weights[:HELD] - W[:HELD]).mean()
    # found in the take, no rest is the performer's (here the rig's neutral wins: its face reads as
    # expressions); from the rest take the held expression reads as itself
    assert abs(np.median(rest.weights[:HELD, 2]) - 0.7) < 0.1 and err_rest < 0.3 * err_own
    assert np.abs(rest.weights - W).mean() < 0.3 * np.abs(own.weights - W).mean()
    # where the rest came from is told, with the rest take's own frames at rest
    summary = rest.rest_summary()
    assert summary.startswith("the rest take rest.csv (") and "at rest in its frames" in summary
    assert not len(rest.rest_frames) and rest.rest_mask() is None
    assert len(rest.rest_take_frames) and set(rest.rest_take_frames) <= set(range(len(rest_pts)))
    # the open eyes a blink drops from are the rest take's
    from solver.tracking.gaze import eye_openness, open_levels

    at_rest = np.isin(np.arange(len(rest_pts)), rest.rest_take_frames)
    np.testing.assert_allclose(rest.rest_open_level, open_levels(eye_openness(rest_pts, np.zeros(40, bool)), at_rest),
                               rtol=0.01)   # the take's own: 5–11 % off


def test_marked_frames_of_the_rest_take_are_its_rest(scene):
    rig, W, take_pts, rest_pts = scene
    marked = solve(rig, take_pts, rest_pts, rest_frames=list(range(10)))
    assert marked.rest_summary() == "the rest take rest.csv (marked frames)"
    assert np.median(marked.weights[:HELD, 2]) > 0.5
    with pytest.raises(FacecapError, match="rest.csv: none of the frames marked neutral"):
        solve(rig, take_pts, rest_pts, rest_frames=[500])


def test_a_rest_take_at_another_resolution_is_measured_in_its_own_camera(scene):
    rig, W, take_pts, _ = scene
    from solver.geometry.camera import Camera

    half = Camera.guess(320, 240)
    rest_small = frames_of(rig, performer(rig), np.zeros((40, rig.n_shapes)), seed=6, camera=half)
    take = TakeSource.from_arrays(take_pts, np.arange(len(take_pts)) / 30.0, image_size=(640, 480))
    take.rest_take = TakeSource.from_arrays(rest_small, np.arange(40) / 30.0, image_size=(320, 240))
    r = CaptureSession(rig, CAMERA, RidgePrior(2.0), CaptureSettings(jaw_mode="fixed", gaze=False)).run(take)
    assert np.median(r.weights[:HELD, 2]) > 0.5
    take = TakeSource.from_arrays(take_pts, np.arange(len(take_pts)) / 30.0, image_size=(640, 480))
    take.rest_take = TakeSource.from_arrays(rest_small, np.arange(40) / 30.0, image_size=(320, 320), label="sq")
    with pytest.raises(FacecapError, match="sq: its images are 320x320, the take's 640x480"):
        CaptureSession(rig, CAMERA, RidgePrior(2.0), CaptureSettings(jaw_mode="fixed", gaze=False)).run(take)


def test_a_rest_take_that_cannot_be_used_is_a_clear_error(scene):
    rig, _, take_pts, rest_pts = scene
    with pytest.raises(FacecapError, match="neutral frames mark the take's own rest"):
        solve(rig, take_pts, rest_pts, neutral_frames=[0, 1])
    with pytest.raises(FacecapError, match="neutral calibration is off"):
        solve(rig, take_pts, rest_pts, CaptureSettings(jaw_mode="fixed", gaze=False, neutral_calibration="off"))
    with pytest.raises(FacecapError, match="online actor calibration"):
        solve(rig, take_pts, rest_pts, CaptureSettings(jaw_mode="fixed", gaze=False, actor_calibration="online"))
    empty = np.full_like(rest_pts, np.nan)
    empty[0] = rest_pts[0]
    with pytest.raises(FacecapError, match="rest.csv: the rest take has a face in 1 of its 40 frames"):
        solve(rig, take_pts, empty)
