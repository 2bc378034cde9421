"""Whole-take (fixed-interval) smoothing in the capture session: a fast pulse (a blink) peaks on its
own frame, where the causal filters put it 1–2 frames late; lost frames stay lost; the pose is smoothed."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera
from solver.prior.terms import make_prior
from solver.prior.default import default_kde_for
from solver.rig import Rig
from solver.session import CaptureSession, _segments
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.pose import project

NAMES = ["jawOpen", "eyeBlinkLeft", "mouthSmileLeft"]
K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
FRONTAL = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def take():
    rng = np.random.default_rng(3)
    neutral = rng.normal(0, 1, (100, 3)) * [6, 7, 3] + [0, 0, 8]
    deltas = rng.normal(0, 0.8, (len(NAMES), 100, 3))
    rig = Rig(neutral, deltas, NAMES, np.arange(68) + 16)
    T = 60
    W = np.zeros((T, len(NAMES)))
    W[29:32, 1] = [0.6, 1.0, 0.6]                                  # a 3-frame blink peaking at 30
    W[:, 0] = 0.3 + 0.2 * np.sin(np.arange(T) / 9)
    pts = np.empty((T, 68, 2))
    for k in range(T):
        rvec = cv2.Rodrigues(FRONTAL @ cv2.Rodrigues(np.array([0, 0.15 * np.sin(k / 8), 0]))[0])[0].ravel()
        pts[k] = project(rig.shape(W[k])[rig.landmark_vertices], rvec, np.array([0.5, 0, 55.0]), K)
    pts += rng.normal(0, 0.3, pts.shape)
    pts[45] = np.nan
    return rig, pts, W


def _solve(rig, pts, smoothing):
    prior = make_prior(default_kde_for(NAMES))
    s = CaptureSettings(jaw_mode="fixed", smoothing=smoothing)
    src = TakeSource.from_arrays(pts, np.arange(len(pts)) / 30.0, fps=30.0)
    return CaptureSession(rig, Camera(800, 800, 319.5, 239.5, 640, 480), prior, s).run(src)


def test_blink_peaks_on_its_frame_with_fixed_interval_smoothing(take):
    rig, pts, W = take
    fixed, causal = _solve(rig, pts, "fixed-interval"), _solve(rig, pts, "causal")
    blink_f, blink_c = fixed.weights[:, 1], causal.weights[:, 1]
    assert int(np.nanargmax(blink_f)) == 30
    assert int(np.nanargmax(blink_c)) > 30                     # the causal filters lag
    assert np.nanmax(blink_f) > np.nanmax(blink_c)
    assert fixed.lost[45] and causal.lost[45]                   # a lost frame is not invented
    assert np.isfinite(fixed.quaternions[~fixed.lost]).all()


def test_segments_split_at_long_losses():
    ok = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1, 1], bool)
    assert _segments(ok, 2) == [slice(1, 5), slice(8, 10)]
    assert _segments(np.zeros(4, bool), 2) == []
