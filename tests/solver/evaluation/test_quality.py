"""Per-frame quality report: pose jumps, flags, the sidecar CSV and the plot."""

from __future__ import annotations

import csv
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver.evaluation.quality import (COLUMNS, flag_frames, most_active, plot_quality, pose_jumps, quality_path,
                            write_quality_csv)
from solver.result import TakeResult


def make_result(T: int = 60) -> TakeResult:
    t = np.arange(T) / 30.0
    yaw = np.radians(0.5) * np.arange(T)                 # 0.5° per frame about y
    rvecs = Rotation.from_euler("y", yaw[:, None]).as_rotvec()
    tvecs = np.column_stack([np.zeros(T), np.zeros(T), np.full(T, 55.0)])
    W = np.column_stack([np.linspace(0, 1, T), np.full(T, 0.1), np.zeros(T)])
    lost = np.zeros(T, bool)
    lost[20:25] = True
    W[lost] = np.nan
    reproj = np.full(T, 1.5)
    reproj[lost] = np.nan
    return TakeResult(names=["jawOpen", "eyeBlink_L", "browDown_L"], frames=np.arange(T), times=t,
                      weights=W, lost=lost, recovered=np.isin(np.arange(T), [25]), rvecs=rvecs, tvecs=tvecs,
                      quaternions=np.full((T, 4), np.nan), reprojection_error_px=reproj,
                      reprojection_max_px=2 * reproj, prior_energy=np.full(T, 3.0),
                      prior_log_density=np.full(T, -1.0), landmark_confidence=np.full(T, np.nan))


def test_pose_jumps_measure_from_the_previous_solved_frame():
    r = make_result()
    r.tvecs[40:] += [3.0, 0, 0]                            # a 3 cm jump at frame 40
    deg, cm = pose_jumps(r)
    assert np.isnan(deg[0]) and np.isnan(deg[20:25]).all()
    assert deg[1] == pytest.approx(0.5) and deg[25] == pytest.approx(0.5 * 6)   # 19 → 25 across the loss
    assert cm[40] == pytest.approx(3.0) and cm[41] == pytest.approx(0.0)


def test_flags_above_the_thresholds_never_lost_frames():
    r = make_result()
    r.reprojection_error_px[10] = 9.0
    r.rvecs[50] = Rotation.from_euler("y", np.radians(0.5 * 50 + 20)).as_rotvec()   # a 20° pop
    flagged = flag_frames(r, reprojection_threshold_px=5.0, jump_threshold=(5.0, 2.0))
    assert flagged.tolist() == [10, 50, 51]                # 25 (3° across the loss) is under 5°
    flagged = flag_frames(r, reprojection_threshold_px=5.0, jump_threshold=(2.0, 2.0))
    assert 25 in flagged and not set(flagged) & set(range(20, 25))


def test_quality_csv_columns_and_values(tmp_path):
    r = make_result()
    path = write_quality_csv(quality_path(tmp_path / "take.csv"), r, 5.0, (5.0, 2.0))
    assert path.name == "take.quality.csv" and [p.name for p in tmp_path.iterdir()] == ["take.quality.csv"]
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == COLUMNS and len(rows) == 60
    assert rows[0]["pose_jump_deg"] == "" and float(rows[1]["pose_jump_deg"]) == pytest.approx(0.5)
    assert rows[21]["lost"] == "1" and rows[21]["reprojection_mean_px"] == ""
    assert rows[25]["recovered"] == "1" and rows[3]["landmark_confidence"] == ""
    assert float(rows[3]["reprojection_max_px"]) == 3.0 and float(rows[3]["prior_log_likelihood"]) == -1.0


def test_plot_shades_lost_frames(tmp_path):
    r = make_result()
    assert most_active(r, 2) == [0, 1]
    path = plot_quality(tmp_path / "q.png", r, n_shapes=2, size=(900, 500))
    img = cv2.imread(str(path))
    assert img.shape == (500, 900, 3)
    # the lost span (frames 20–24 of 0–59) is shaded grey inside the weight panel
    left, right = 80, 900 - 170
    x = int(left + (22 / 59) * (right - left))
    col = img[60:200, x]
    assert ((col == 225).all(1)).mean() > 0.8
