"""Iris / pupil centres: Timm & Barth on drawn eyes, MediaPipe's iris points, closed eyes, and the
optional iris columns of landmark files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from solver.errors import InputFileError
from solver.landmarks.eyes import (CLOSED_EAR, eye_aspect_ratio, eyes_from_image, eyes_from_mediapipe,
                                   locate_pupil)
from solver.landmarks.io import (IRIS_COLUMNS, LandmarkCsvWriter, LandmarkTrack, read_landmarks,
                                 write_landmarks_csv, write_landmarks_json)
from solver.take import TakeSource
from tests.solver.synthetic_eyes import render


def _drawn_eye(cx: float, cy: float, noise: float = 4.0, seed: int = 1):
    """A 200×120 eye: almond lids (sclera 220 on skin 160), iris r = 14 px at (cx, cy), pupil r = 6."""
    img = np.full((120, 200), 160, np.uint8)
    lids = np.array([[40, 60], [75, 42], [125, 42], [160, 60], [125, 78], [75, 78]], float)
    eye = np.full_like(img, 220)
    cv2.circle(eye, (int(round(cx * 16)), int(round(cy * 16))), 14 * 16, 90, -1, cv2.LINE_AA, 4)
    cv2.circle(eye, (int(round(cx * 16)), int(round(cy * 16))), 6 * 16, 25, -1, cv2.LINE_AA, 4)
    mask = np.zeros_like(img)
    cv2.fillConvexPoly(mask, lids.astype(np.int32), 1)
    img = np.where(mask > 0, eye, img)
    rng = np.random.default_rng(seed)
    img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img, lids


@pytest.mark.parametrize("cx, cy", [(100, 60), (80.3, 57.6), (122.5, 63.2), (95.0, 52.0)])
def test_timm_barth_finds_the_pupil_within_a_pixel(cx, cy):
    img, lids = _drawn_eye(cx, cy)
    centre, conf = locate_pupil(img, lids)
    assert np.hypot(*(centre - (cx, cy))) < 1.0
    assert conf > 0.5


def test_a_closed_eye_has_no_centre_and_an_open_one_has():
    img, pts, *_ = render([(10, 0), (10, 0)], closed=(True, False))
    assert eye_aspect_ratio(pts[36:42]) < CLOSED_EAR < eye_aspect_ratio(pts[42:48])
    eyes = eyes_from_image(img, pts)
    assert np.isnan(eyes[0]).all() and np.isfinite(eyes[1]).all()


def test_mediapipe_iris_centres_are_kept_and_closed_eyes_dropped():
    _img, pts, *_ = render([(0, 0), (0, 0)])
    raw = np.zeros((478, 2))
    raw[468], raw[473] = (11.0, 12.0), (21.0, 22.0)
    eyes = eyes_from_mediapipe(raw, pts)
    assert eyes.tolist() == [[11.0, 12.0, 1.0], [21.0, 22.0, 1.0]]
    _img, shut, *_ = render([(0, 0), (0, 0)], closed=(False, True))
    assert np.isnan(eyes_from_mediapipe(raw, shut)[1]).all()
    assert np.isnan(eyes_from_mediapipe(raw[:468], pts)).all()   # no iris points: no eyes


def _track(with_eyes: bool) -> LandmarkTrack:
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 300, (3, 68, 2)).round(3)
    pts[1] = np.nan
    eyes = np.array([[[10.5, 20.25, 0.9], [30.0, 40.0, 1.0]], [[np.nan] * 3] * 2,
                     [[np.nan] * 3, [31.0, 41.0, 0.5]]]) if with_eyes else None
    return LandmarkTrack([0, 1, 2], [0.0, 1 / 30, 2 / 30], pts, 640, 360, eyes=eyes)


@pytest.mark.parametrize("writer, suffix", [(write_landmarks_csv, ".csv"), (write_landmarks_json, ".json")])
def test_iris_columns_round_trip_and_old_files_still_read(tmp_path, writer, suffix):
    track = _track(True)
    writer(tmp_path / f"eyes{suffix}", track)
    back = read_landmarks(tmp_path / f"eyes{suffix}")
    np.testing.assert_allclose(back.eyes, track.eyes, atol=1e-3)
    np.testing.assert_allclose(back.points, track.points, atol=1e-3)
    writer(tmp_path / f"old{suffix}", _track(False))
    old = read_landmarks(tmp_path / f"old{suffix}")
    assert old.eyes is None and old.get_eyes(0) is None
    if suffix == ".csv":
        assert IRIS_COLUMNS[0] not in (tmp_path / "old.csv").read_text()


def test_streamed_csv_with_eyes_reads_back_and_a_take_carries_them(tmp_path):
    path = tmp_path / "s.csv"
    pts = np.full((68, 2), 5.0)
    with LandmarkCsvWriter(path, 640, 360, eyes=True) as w:
        w.write(0, 0.0, pts, np.array([[1, 2, 0.5], [np.nan] * 3]))
        w.write(1, 0.04, None, None)
    track = read_landmarks(path)
    assert track.eyes[0, 0].tolist() == [1.0, 2.0, 0.5] and np.isnan(track.eyes[0, 1]).all()
    take = TakeSource.from_track(track)
    assert list(take.eyes) == [0] and take.eyes[0][0, 2] == 0.5


def test_bad_iris_cells_are_one_clear_error(tmp_path):
    track = _track(True)
    write_landmarks_csv(tmp_path / "e.csv", track)
    text = (tmp_path / "e.csv").read_text().replace("10.500", "ten", 1)
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(InputFileError, match="iris_rx"):
        read_landmarks(tmp_path / "bad.csv")
    obj = json.loads(json.dumps({"frames": [{"frame": 0, "time": 0.0, "points": None, "eyes": [[1, 2]]}]}))
    (tmp_path / "bad.json").write_text(json.dumps(obj))
    with pytest.raises(InputFileError, match="eyes"):
        read_landmarks(tmp_path / "bad.json")
