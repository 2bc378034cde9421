"""Scores of the real-detector benchmark: clips from a take, events, lag, neutral bias, false
activation, hand-label checks; the closing-eyelid shading of the warp; the textured scan render."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.evaluation.real_bench import (DRIVEN, best_lag, check_labels, events, group_columns,
                                          livelink_clip, peak_scores, score_take)

NAMES = ["eyeBlink_L", "eyeBlink_R", "jawOpen", "mouthSmile_L", "mouthSmile_R", "cheekPuff_L", "mouthPucker"]


def bump(n: int, centre: int, width: float, height: float = 1.0) -> np.ndarray:
    t = np.arange(n)
    return height * np.exp(-0.5 * ((t - centre) / width) ** 2)


def toy_truth(n: int = 120) -> np.ndarray:
    W = np.zeros((n, len(NAMES)))
    W[:, 0] = W[:, 1] = bump(n, 40, 1.5)          # a blink
    W[:, 2] = bump(n, 80, 6.0, 0.8)               # jaw
    W[:, 3] = W[:, 4] = bump(n, 60, 8.0, 0.6)     # smile
    W[:20] = 0.0                                   # true neutral at the start
    return W


def test_livelink_clip_pads_fades_and_keeps_only_driven_channels():
    names = list(DRIVEN) + ["cheekPuff"]
    take = np.full((50, len(names)), 0.7)
    clip = livelink_clip(names, take, [(10, 30), (35, 45)], pad=5, ramp=3)
    assert clip.shape == (5 + 20 + 5 + 10 + 5, len(names))
    assert np.all(clip[:5] == 0) and np.all(clip[25:30] == 0) and np.all(clip[-5:] == 0)
    assert np.all(clip[:, -1] == 0)                        # cheekPuff is not driven
    seg = clip[5:25, 0]
    assert seg[0] < seg[1] < seg[2] < seg[3] == pytest.approx(0.7)   # faded in
    assert seg[-1] < seg[-2] < seg[-3] < seg[-4] == pytest.approx(0.7)  # and out


def test_livelink_clip_rejects_bad_windows_and_missing_channels():
    with pytest.raises(FacecapError, match="outside"):
        livelink_clip(list(DRIVEN), np.zeros((10, len(DRIVEN))), [(5, 20)])
    with pytest.raises(FacecapError, match="no 'jawOpen'"):
        livelink_clip(["eyeBlinkLeft"], np.zeros((10, 1)), [(0, 5)], driven=("jawOpen",))


def test_events_and_lag():
    assert events(np.zeros(5)) == []
    c = bump(60, 30, 2.0)
    assert events(c) == [(28, 33)]
    late = np.roll(c, 3)
    assert best_lag(c, late, 20, 40) == 3
    assert best_lag(c, np.roll(c, -2), 20, 40) == -2
    assert best_lag(c, np.zeros(60), 20, 40) == 0             # a flat solve has no lag


def test_peak_scores_ratio_and_lag():
    t = bump(80, 40, 2.0)
    (ratio, lag), = peak_scores(t, 0.5 * np.roll(t, 2))
    assert ratio == pytest.approx(0.5, abs=1e-6) and lag == 2
    assert peak_scores(0.1 * t, t) == []                       # too small a truth to score
    s = np.roll(t, 1)
    s[38:44] = np.nan                                          # lost frames count as 0
    assert peak_scores(t, s)[0][0] < 0.5


def test_score_take_perfect_and_biased():
    T = toy_truth()
    perfect = score_take(NAMES, T, T)
    assert perfect.neutral_mean == pytest.approx(0, abs=1e-6) and perfect.false_max == 0
    assert perfect.peak == {"blink": pytest.approx(1.0), "smile": pytest.approx(1.0), "jaw": pytest.approx(1.0)}
    assert perfect.lag == {"blink": 0, "smile": 0, "jaw": 0}
    S = 0.5 * np.roll(T, 1, axis=0)
    S[:, 5] = 0.3                                              # a false cheek puff everywhere
    S[5, :] = np.nan                                           # one lost frame
    s = score_take(NAMES, T, S)
    assert s.n_lost == 1
    assert s.neutral_mean == pytest.approx(0.3 / len(NAMES)) and s.neutral_worst == "cheekPuff_L"
    assert s.false_max == pytest.approx(0.3) and s.false_worst == "cheekPuff_L"
    assert s.false_mean == pytest.approx(0.15)                 # puff 0.3, pucker 0
    assert s.peak["blink"] == pytest.approx(0.5, abs=0.02) and s.lag["blink"] == 1


def test_score_take_3d_error_uses_the_rig():
    from solver.rig import Rig

    rng = np.random.default_rng(0)
    deltas = np.zeros((len(NAMES), 80, 3))
    deltas[2, :, 1] = -1.0                                     # jawOpen moves every vertex 1 unit
    rig = Rig(rng.normal(0, 5, (80, 3)), deltas, NAMES, landmark_vertices=np.arange(68))
    T = toy_truth()
    S = T.copy()
    S[:, 2] += 0.1
    assert score_take(NAMES, T, S, rig).error_3d == pytest.approx(0.1, rel=1e-5)


def test_score_take_shape_mismatch():
    with pytest.raises(FacecapError):
        score_take(NAMES, np.zeros((5, len(NAMES))), np.zeros((5, 2)))


def test_group_columns_match_both_naming_styles():
    assert group_columns(NAMES)["blink"] == [0, 1]
    arkit = ["eyeBlinkLeft", "eyeBlinkRight", "browInnerUp", "browDownLeft", "jawOpen"]
    cols = group_columns(arkit)
    assert cols["blink"] == [0, 1] and cols["brows"] == [2, 3] and cols["jaw"] == [4]


LABELS = {"segments": [
    {"frames": [0, 9], "label": "neutral", "checks": [
        {"shapes": "all", "stat": "mean", "op": "<=", "value": 0.1},
        {"shapes": ["jawOpen"], "stat": "mean", "op": "<=", "value": 0.15}]},
    {"frames": [10, 12], "label": "eyes_shut", "checks": [
        {"shapes": ["eyeBlink"], "stat": "max", "op": ">=", "value": 0.6}]},
    {"frames": [15, 19], "label": "no_face", "checks": [
        {"shapes": "lost", "stat": "fraction", "op": ">=", "value": 0.9}]}]}


def test_check_labels_counts_each_side_and_lost_frames():
    W = np.zeros((20, len(NAMES)))
    W[11, 0] = 0.9                                             # left eye shut, right eye not
    W[15:] = np.nan                                            # no face at the end
    res = check_labels(LABELS, NAMES, W)
    assert [r.passed for r in res] == [True, True, True, False, True]
    assert [r.what.split()[0] for r in res[2:4]] == ["eyeBlinkLeft", "eyeBlinkRight"]
    assert res[-1].value == 1.0
    W[:, 2] = 0.9                                              # jaw open on the neutral frames
    W[15:] = 0.0                                               # a face found where there is none
    res = check_labels(LABELS, NAMES, W)
    assert [r.passed for r in res] == [False, False, True, False, False]


def test_check_labels_are_the_same_checks_for_any_naming():
    labels = {"segments": [{"frames": [0, 4], "label": "never", "checks": [
        {"shapes": ["cheekPuff"], "stat": "max", "op": "<=", "value": 0.2},
        {"shapes": ["eyeBlink"], "stat": "max", "op": "<=", "value": 0.2}]}]}
    ict = ["cheekPuff_L", "cheekPuff_R", "eyeBlink_L", "eyeBlink_R"]
    arkit = ["cheekPuff", "eyeBlinkLeft", "eyeBlinkRight"]
    W = np.zeros((5, 4))
    W[2, 1] = 0.5                                              # the right half of a split puff fires
    a = check_labels(labels, ict, W)
    b = check_labels(labels, arkit, np.zeros((5, 3)))
    assert [r.what for r in a] == [r.what for r in b] == [
        "cheekPuff max <= 0.2", "eyeBlinkLeft max <= 0.2", "eyeBlinkRight max <= 0.2"]
    assert [r.passed for r in a] == [False, True, True] and a[0].value == 0.5
    labels["segments"][0]["checks"].pop(0)
    one_blink = check_labels(labels, ["eyeBlink"], np.zeros((5, 1)))   # unsided: serves both sides
    assert [r.what.split()[0] for r in one_blink] == ["eyeBlinkLeft", "eyeBlinkRight"]


def test_check_labels_lost_face_fails_shape_checks():
    res = check_labels(LABELS, NAMES, np.full((20, len(NAMES)), np.nan))
    assert [r.passed for r in res] == [False, False, False, False, True]


def test_check_labels_rejects_unknown_shapes_and_ops():
    bad = {"segments": [{"frames": [0, 1], "label": "x", "checks": [
        {"shapes": ["tongueOut"], "stat": "max", "op": ">=", "value": 0.5}]}]}
    with pytest.raises(FacecapError, match="no shape"):
        check_labels(bad, NAMES, np.zeros((3, len(NAMES))))
    bad["segments"][0]["checks"][0].update(shapes=["jawOpen"], op="==")
    with pytest.raises(FacecapError, match="op"):
        check_labels(bad, NAMES, np.zeros((3, len(NAMES))))


def test_real_label_files_parse_and_name_known_shapes():
    import json
    from pathlib import Path

    folder = Path(__file__).resolve().parents[3] / "benchmarks" / "labels"
    files = sorted(folder.glob("*.json"))
    assert files
    arkit = ["eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "mouthSmileRight", "jawOpen", "eyeWideLeft",
             "eyeWideRight", "cheekPuff", "mouthPucker", "jawLeft", "jawRight"]
    for f in files:
        labels = json.loads(f.read_text(encoding="utf-8"))
        res = check_labels(labels, arkit, np.zeros((200, len(arkit))))
        assert len(res) >= 8
