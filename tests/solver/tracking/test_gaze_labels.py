"""Gaze against hand labels of real footage (issue 19): the reading of the eyeLook weights back into
angles, the label checks, and (slow, shared data) the default solve of the labelled clips."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solver.evaluation.gaze_labels import (
    angles_from_eyelook,
    check_gaze_labels,
    image_sign_checks,
    image_yaw_agreement,
    take_angles,
)
from solver.tracking.gaze import EYELOOK_SHAPES, eyelook_weights
from tests.conftest import shared_path

LABELS = Path(__file__).resolve().parents[3] / "benchmarks" / "labels"


def _ict_names() -> list[str]:
    """ICT-style names of the eight eyeLook shapes plus an unrelated one."""
    names = [s.replace("Right", "_R").replace("Left", "_L") for s in EYELOOK_SHAPES]
    return ["jawOpen"] + names[::-1]


def test_angles_from_eyelook_inverts_the_weights_with_their_signs():
    # right eye 20° toward his left, 10° down; left eye 15° toward his left (vergence), 10° down;
    # then both 12° toward his right and 8° up
    deg = np.array([[[20.0, 10.0], [15.0, 10.0]], [[-12.0, -8.0], [-12.0, -8.0]]])
    w = eyelook_weights(np.radians(deg))
    names = _ict_names()
    W = np.zeros((2, len(names)))
    for k, shape in enumerate(EYELOOK_SHAPES):
        W[:, names.index(shape.replace("Right", "_R").replace("Left", "_L"))] = w[:, k]
    np.testing.assert_allclose(angles_from_eyelook(names, W), deg, atol=1e-9)
    # toward his left is In for the right eye, Out for the left eye
    assert W[0, names.index("eyeLookIn_R")] > 0 and W[0, names.index("eyeLookOut_L")] > 0


def test_angles_from_eyelook_names_a_rig_without_the_shapes():
    from solver.errors import FacecapError

    with pytest.raises(FacecapError, match="eyeLook"):
        angles_from_eyelook(["jawOpen"], np.zeros((3, 1)))


def _track(T: int, yaw: float, pitch: float) -> np.ndarray:
    A = np.zeros((T, 2, 2))
    A[:, :, 0], A[:, :, 1] = yaw, pitch
    return A


@pytest.mark.parametrize("label,yaw,pitch", [("left", 10, 0), ("right", -10, 0), ("down", 0, 10), ("up", 0, -10)])
def test_direction_segments_need_the_labelled_sign(label, yaw, pitch):
    labels = {"segments": [{"frames": [2, 7], "gaze": label}]}
    assert all(c.passed for c in check_gaze_labels(labels, _track(10, yaw, pitch)))
    # the same glance mirrored (or its pitch flipped) fails on both eyes
    checks = check_gaze_labels(labels, _track(10, -yaw, -pitch))
    assert len(checks) == 2 and not any(c.passed for c in checks)
    # too small to count as the glance
    assert not any(c.passed for c in check_gaze_labels(labels, _track(10, 0.1 * yaw, 0.1 * pitch)))


def test_lens_segments_fail_on_a_false_glance_and_an_unseen_segment():
    labels = {"segments": [{"frames": [0, 9], "gaze": "lens"}]}
    A = _track(10, 1.0, -1.0)
    assert all(c.passed for c in check_gaze_labels(labels, A))
    A[3:6, 1, 0] = 25.0                    # the left eye glances 25° for 3 of 10 frames
    failed = [c.what for c in check_gaze_labels(labels, A) if not c.passed]
    assert failed == ["left eye yaw: 90th percentile of abs <= 15° (median +1.0°)"]
    assert not any(c.passed for c in check_gaze_labels(labels, np.full((10, 2, 2), math.nan)))


def test_image_yaw_agreement_catches_a_mirrored_yaw():
    rng = np.random.default_rng(3)
    T = 40
    points = np.zeros((T, 68, 2))
    points[:, 36], points[:, 39] = (100.0, 100.0), (130.0, 100.0)     # his right eye (image left)
    points[:, 42], points[:, 45] = (170.0, 100.0), (200.0, 100.0)
    yaw = rng.uniform(-20, 20, T)                                    # degrees, + = his left
    eyes = np.zeros((T, 2, 3))
    # the iris moves toward image right by r·sin(yaw), r = a third of the eye's width
    eyes[:, 0, 0] = 115.0 + 10.0 * np.sin(np.radians(yaw)) + rng.normal(0, 0.5, T)
    eyes[:, 1, 0] = 185.0 + 10.0 * np.sin(np.radians(yaw)) + rng.normal(0, 0.5, T)
    eyes[:, :, 1], eyes[:, :, 2] = 100.0, 1.0
    A = _track(T, 0.0, 0.0)
    A[:, :, 0] = yaw[:, None]
    assert (image_yaw_agreement(points, eyes, A, range(T)) > 0.9).all()
    A[:, :, 0] *= -1                                                 # the solver mirrors the yaw
    assert (image_yaw_agreement(points, eyes, A, range(T)) < -0.9).all()
    labels = {"segments": [{"frames": [0, T - 1], "gaze": "lens"}]}
    assert not any(c.passed for c in image_sign_checks(labels, points, eyes, A))
    assert np.isnan(image_yaw_agreement(points, eyes, A, [0, 1])).all()   # too few frames


def test_the_label_files_gaze_keys_are_well_formed():
    from solver.evaluation.gaze_labels import DIRECTIONS

    found = 0
    for path in sorted(LABELS.glob("*.json")):
        gaze = json.loads(path.read_text(encoding="utf-8")).get("gaze")
        if gaze is None:
            continue
        found += 1
        for seg in gaze["segments"]:
            assert seg["gaze"] == "lens" or seg["gaze"] in DIRECTIONS
            assert 0 <= seg["frames"][0] <= seg["frames"][1]
        assert set(gaze.get("absent", [])) <= set(DIRECTIONS)
        assert not {s["gaze"] for s in gaze["segments"]} & set(gaze.get("absent", []))
    assert found >= 2


@pytest.mark.slow
@pytest.mark.parametrize("label_file", ["single_face.json", "face_noface.json"])
def test_default_solve_passes_the_gaze_labels(label_file, tmp_path):
    """``python -m solver solve --video … --rig ICT`` (default detector, prior and gaze) keeps
    every labelled segment's gaze (the labelled sign for a glance, no false glance on the lens) and
    the yaw's sign against the iris points of `python -m solver landmarks` (same detector)."""
    from solver.cli import main
    from solver.landmarks.io import read_landmarks
    from solver.retarget.livelink import read_livelink_csv

    labels = json.loads((LABELS / label_file).read_text(encoding="utf-8"))
    video = shared_path(labels["video"])
    rig = shared_path("rigs", "ict_facekit")
    out, lm = tmp_path / "solve.csv", tmp_path / "landmarks.csv"
    assert main(["solve", "--video", str(video), "--rig", str(rig), "--out", str(out),
                 "--no-quality", "--quiet"]) == 0
    assert main(["landmarks", "--video", str(video), "--out", str(lm)]) == 0
    angles = take_angles(read_livelink_csv(out))
    track = read_landmarks(lm)
    assert (track.frames == np.arange(len(track.frames))).all()      # rows are the video's frames
    checks = check_gaze_labels(labels["gaze"], angles)
    checks += image_sign_checks(labels["gaze"], track.points, track.eyes, angles)
    assert len(checks) == 10 and all(c.passed for c in checks), [c for c in checks if not c.passed]
    # a blink is not a glance: around every labelled shut-eye segment (the lids closing, shut and
    # reopening cover the iris) the eyeLook weights stay within what the steady, open-eyed gaze of
    # the labelled lens segments reads (its noise), plus 0.05 (a 0.54 eyeLookDown spike before the hold)
    take = read_livelink_csv(out)
    looks = [i for i, n in enumerate(take.names) if "eyelook" in n.lower()]
    frames = np.asarray(take.frames if take.frames is not None else np.arange(len(take.weights)))
    shut = [seg["frames"] for seg in labels["segments"] if seg["label"] == "eyes_shut"]
    near = np.zeros(len(frames), bool)
    for a, b in shut:
        near |= (frames >= a - 3) & (frames <= b + 3)
    steady = np.zeros(len(frames), bool)
    for seg in labels["gaze"]["segments"]:
        if seg["gaze"] == "lens":
            steady |= (frames >= seg["frames"][0]) & (frames <= seg["frames"][1])
    steady &= ~near
    if shut:
        assert near.any() and steady.any()
        assert np.nanmax(take.weights[near][:, looks]) <= np.nanmax(take.weights[steady][:, looks]) + 0.05
