"""Gaze from iris centres: known answers on drawn eyes, calibration, the coupled filter, the eyeLook
weights and Live Link eye angles, and the session's hook."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.geometry.camera import Camera
from solver.landmarks.eyes import eyes_from_image
from solver.retarget.livelink import read_livelink_csv
from solver.rig import Rig
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.gaze import (EYELOOK_SHAPES, ConstantVelocityKalman, EyeModel,
                                  GazeFilter, calibration_offset, eye_visibility, eyelook_columns,
                                  eyelook_weights, gaze_from_livelink, livelink_eye_ypr, smooth_gaze, solve_gaze)
from tests.solver.synthetic_eyes import K, SIZE, face_landmarks, render

GRID = [(0, 0), (15, 0), (-15, 0), (0, 10), (0, -10), (20, 12), (-25, -8), (10, -15), (30, 0), (0, 20), (0, -20)]
HEADS = [(0, 0), (20, 0), (-15, 10)]


def _measure(gaze, head, seed=0):
    img, pts, rvec, tvec, L = render([gaze, gaze], head, seed=seed)
    return np.degrees(solve_gaze(EyeModel.from_corners(L), eyes_from_image(img, pts), pts, rvec, tvec, K)[:, :2])


def test_known_gaze_is_recovered_from_drawn_eyes():
    """Iris discs turned by known angles (yaw ±30°, pitch ±20°) under heads turned up to 20°,
    located by Timm & Barth and solved on the eyeball model: mean error ≤ 1.5°, worst ≤ 5° (the
    worst is pitch 20°, with the iris half under a lid)."""
    err = np.array([_measure(g, h) - np.array([g, g]) for g in GRID for h in HEADS])
    assert np.isfinite(err).all()
    assert np.abs(err).mean() <= 1.5
    assert np.abs(err).max() <= 5.0
    # the sign is right wherever the eye is turned by 10° or more
    for g, e in zip([g for g in GRID for _ in HEADS], err):
        for axis in range(2):
            if abs(g[axis]) >= 10:
                assert np.sign(e[:, axis] + g[axis]).tolist() == [np.sign(g[axis])] * 2


def test_mediapipe_style_exact_centres_give_exact_angles():
    """With the true iris centre (as MediaPipe's iris points give it) the model inverts exactly."""
    from tests.solver.synthetic_eyes import _project, eyeball_centres, gaze_direction

    L = face_landmarks()
    for head in HEADS:
        _img, pts, rvec, tvec, _ = render([(0, 0), (0, 0)], head)
        for yaw, pitch in [(12, -7), (-28, 15)]:
            g = gaze_direction(yaw, pitch)
            iris = _project(eyeball_centres(L) + 1.0 * g, rvec, tvec)
            eyes = np.c_[iris, np.ones(2)]
            got = np.degrees(solve_gaze(EyeModel.from_corners(L), eyes, pts, rvec, tvec, K)[:, :2])
            np.testing.assert_allclose(got, [[yaw, pitch]] * 2, atol=0.05)


def test_calibration_makes_the_lens_frames_look_into_the_lens():
    raw = np.zeros((5, 2, 4))
    raw[:, :, 0] = np.radians([[5, 1]] * 5)        # a performer-specific bias of 4–5° in yaw ...
    raw[:, :, 1] = np.radians([[-3, -2]] * 5)
    raw[:, :, 2] = np.radians([[1, -3]] * 5)       # ... while the lens is 1° / −3° away from each eye
    raw[4, :, 0] += np.radians(20)                 # one glance aside
    off = np.degrees(calibration_offset(raw))
    np.testing.assert_allclose(off, [[4, -2.5], [4, -2.5]], atol=1e-9)
    off = np.degrees(calibration_offset(raw, np.array([False, False, False, False, True])))
    np.testing.assert_allclose(off[:, 0], [24, 24], atol=1e-9)
    one = raw.copy()
    one[:, 1] = np.nan                             # a never-seen eye borrows the other's offset
    assert np.allclose(calibration_offset(one)[1], calibration_offset(one)[0])


def test_filter_couples_the_eyes_so_a_lost_iris_does_not_flip():
    f = GazeFilter(30.0)
    conv = math.radians(4.0)
    out = None
    for k in range(30):
        raw = np.array([[0.2 + conv / 2, 0.1], [0.2 - conv / 2, 0.1]])
        out = f.step(raw, np.ones(2), k / 30)
    np.testing.assert_allclose(out[:, 0], [0.2 + conv / 2, 0.2 - conv / 2], atol=1e-3)
    for k in range(30, 40):                        # left iris lost, right one keeps reporting
        out = f.step(np.array([[0.2 + conv / 2, 0.1], [np.nan, np.nan]]), np.array([1.0, 0.0]), k / 30)
    np.testing.assert_allclose(out[:, 0], [0.2 + conv / 2, 0.2 - conv / 2], atol=2e-3)
    # a wild disagreement is held to the vergence limits (−3° … 15°)
    f2 = GazeFilter(30.0)
    for k in range(60):
        out = f2.step(np.array([[0.6, 0.0], [-0.6, 0.0]]), np.ones(2), k / 30)
    assert np.degrees(out[0, 0] - out[1, 0]) == pytest.approx(15.0, abs=0.2)
    assert out[0, 1] == out[1, 1]                  # pitch is shared
    for k in range(60, 60 + 11):                   # no eye for longer than max_lost: nothing
        out = f2.step(np.full((2, 2), np.nan), np.zeros(2), k / 30)
    assert np.isnan(out).all()


def test_the_vergence_holds_still_through_frames_without_both_eyes():
    """A detector's iris drifting as the lids narrow starts the vergence moving; then one iris, then
    both, go unseen. The vergence is held where it was (it used to keep its velocity: 15° → 25°
    on ``bench_real.py``'s james clip, the eyes crossed), stays within the limits, and survives a
    reset after the face is lost (it had restarted at 0, giving one eye's look to both)."""
    f = GazeFilter(30.0)
    conv = math.radians(4.0)
    for k in range(30):
        f.step(np.array([[conv / 2, 0.0], [-conv / 2, 0.0]]), np.ones(2), k / 30)
    for k in range(30, 40):                       # the right iris drifts inward: 4° → 14°
        drift = conv / 2 + math.radians(1.0) * (k - 29)
        out = f.step(np.array([[drift, 0.0], [-conv / 2, 0.0]]), np.ones(2), k / 30)
    last = out[0, 0] - out[1, 0]
    for k in range(40, 70):                       # the right iris lost, the left one steady
        out = f.step(np.array([[np.nan, np.nan], [-conv / 2, 0.0]]), np.array([0.0, 1.0]), k / 30)
        assert out[0, 0] - out[1, 0] == pytest.approx(last, abs=1e-9)
    for k in range(70, 75):                       # both lost, briefly
        out = f.step(np.full((2, 2), np.nan), np.zeros(2), k / 30)
        assert out[0, 0] - out[1, 0] == pytest.approx(last, abs=1e-9)
    for k in range(75, 90):                       # lost for longer than max_lost: reset
        out = f.step(np.full((2, 2), np.nan), np.zeros(2), k / 30)
    assert np.isnan(out).all()
    out = f.step(np.array([[np.nan, np.nan], [0.1, 0.0]]), np.array([0.0, 1.0]), 3.0)
    assert out[1, 0] == pytest.approx(0.1) and out[0, 0] - out[1, 0] == pytest.approx(last, abs=1e-6)
    assert math.radians(-3.0) <= last <= math.radians(15.0)


def test_a_takes_vergence_stays_between_a_far_target_and_the_lens():
    """Irises that drift together as the lids narrow (a smile) would cross the eyes: the take's
    vergence is held between parallel eyes (a far target) and the lens's vergence, each 1° wider,
    while a look past the lens (parallel eyes) is still read."""
    lens = math.radians(5.0)
    T = 60
    angles = np.zeros((T, 2, 2))
    angles[:, 0, 0], angles[:, 1, 0] = lens / 2, -lens / 2           # at the lens
    angles[20:40, 0, 0] += math.radians(6.0)                          # both irises drift inward
    angles[20:40, 1, 0] -= math.radians(6.0)
    angles[45:, :, 0] = math.radians(15.0)                            # a look aside, past the lens
    times = np.arange(T) / 30.0
    out = np.degrees(smooth_gaze(angles, np.ones((T, 2)), times, 30.0, lens))
    verg = out[:, 0, 0] - out[:, 1, 0]
    assert verg.max() <= 6.0 + 1e-9 and verg[25:40].min() > 5.5      # held at the lens + 1°
    assert abs(verg[55:]).max() < 1.0 and abs(out[55:, :, 0] - 15.0).max() < 1.5
    free = np.degrees(smooth_gaze(angles, np.ones((T, 2)), times, 30.0))   # no lens: up to 15°
    assert (free[:, 0, 0] - free[:, 1, 0]).max() > 12.0


def test_a_wrong_iris_against_a_steady_one_is_not_averaged_in():
    """dlib's pupil found on a corner reads a gaze 60–100° off while the other eye agrees with the
    track: the filter keeps the consistent eye instead of splitting the difference."""
    f = GazeFilter(30.0)
    for k in range(30):
        out = f.step(np.array([[0.3, 0.1], [0.3, 0.1]]), np.ones(2), k / 30)
    for k in range(30, 33):
        out = f.step(np.array([[0.3, 0.1], [-1.2, 0.8]]), np.ones(2), k / 30)
    np.testing.assert_allclose(out[:, 0].mean(), 0.3, atol=0.01)
    np.testing.assert_allclose(out[:, 1], 0.1, atol=0.01)
    # without the rule the average (−0.45 rad of conjugate yaw) would have pulled the estimate away
    g = GazeFilter(30.0)
    g.disagreement = math.inf
    for k in range(33):
        bad = k >= 30
        ref = g.step(np.array([[0.3, 0.1], [-1.2 if bad else 0.3, 0.8 if bad else 0.1]]), np.ones(2), k / 30)
    assert ref[:, 0].mean() < 0.0


def test_a_doubtful_eye_alone_nudges_the_estimate_and_a_far_eye_counts_less():
    def after_jump(trust: float) -> float:
        f = GazeFilter(30.0)
        for k in range(30):
            f.step(np.zeros((2, 2)), np.ones(2), k / 30)
        out = f.step(np.array([[0.3, 0.0], [np.nan, np.nan]]), np.array([trust, 0.0]), 1.0)
        return float(out[0, 0])

    assert 0 < after_jump(0.1) < 0.5 * after_jump(1.0)
    # the Kalman step: variance measurement_noise² / trust
    a, b = ConstantVelocityKalman(1, 1.0, 0.1, 1 / 30), ConstantVelocityKalman(1, 1.0, 0.1, 1 / 30)
    for kf in (a, b):
        kf.update([0.0], 0.0)
    assert a.update([1.0], 1 / 30, trust=0.25)[0] < b.update([1.0], 1 / 30)[0]
    # visibility: the square of each eye's width over the wider one's
    pts = np.zeros((2, 68, 2))
    pts[:, 39, 0], pts[:, 42, 0], pts[:, 45, 0] = 30.0, 50.0, 80.0       # 30 px and 30 px
    pts[1, 39, 0] = 15.0                                                 # the right eye half as wide
    vis = eye_visibility(pts, np.array([False, False]))
    np.testing.assert_allclose(vis, [[1.0, 1.0], [0.25, 1.0]])
    assert np.isnan(eye_visibility(pts, np.array([True, False]))[0]).all()
    assert eye_visibility(None, np.zeros(0, bool)) is None


def test_a_gaze_facing_into_the_head_is_dropped():
    """An iris point outside the eyeball's silhouette on a head turned 50° gives a 'gaze' more than
    90° from the head's axis: dropped (NaN), not kept as a wild angle."""
    L = face_landmarks()
    model = EyeModel.from_corners(L)
    head = np.array([0.0, np.radians(50.0), 0.0])
    tvec = np.array([0.0, 0.0, 60.0])
    # project the eyeball centres, then put the iris points well outside the eyeball's silhouette
    # on the side facing away from the camera
    import cv2

    centres, _ = cv2.projectPoints(model.centres, head, tvec, K, None)
    centres = centres.reshape(2, 2)
    r_px = model.radius[0] * K[0, 0] / tvec[2]
    eyes = np.c_[centres + [[-3 * r_px, 0.0]] * 2, np.ones(2)]
    got = solve_gaze(model, eyes, None, head, tvec, K)
    assert np.isnan(got[:, :2]).all(), np.degrees(got)


def test_eyelook_weights_signs_and_scale():
    # right eye looks toward the performer's left (yaw > 0) = In; the left eye the same way = Out
    w = eyelook_weights(np.radians([[[17.2, 15.9], [17.2, 15.9]]]))[0]
    got = dict(zip(EYELOOK_SHAPES, w.round(3)))
    assert got["eyeLookInRight"] == got["eyeLookOutLeft"] == 0.5
    assert got["eyeLookDownRight"] == got["eyeLookDownLeft"] == 0.5
    assert got["eyeLookOutRight"] == got["eyeLookInLeft"] == got["eyeLookUpLeft"] == 0.0
    assert eyelook_weights(np.radians([[[-90, -90], [-90, -90]]])).max() == 1.0
    cols = eyelook_columns(["jawOpen", "eyeLookUp_L", "eyeLookInRight", "EyeLookOutLeft"])
    assert cols == {1: EYELOOK_SHAPES.index("eyeLookUpLeft"), 2: EYELOOK_SHAPES.index("eyeLookInRight"),
                    3: EYELOOK_SHAPES.index("eyeLookOutLeft")}


def test_livelink_eye_angles_follow_the_app_and_round_trip():
    a = np.radians([[[10.0, 5.0], [6.0, 5.0]]])
    llf = livelink_eye_ypr(a)[0]
    # LeftEyeYaw rises as the left eye looks toward the performer's right (EyeLookInLeft)
    assert llf[0] == pytest.approx(-math.radians(6)) and llf[1] == pytest.approx(math.radians(5))
    assert llf[2] == llf[5] == 0.0
    np.testing.assert_allclose(gaze_from_livelink(livelink_eye_ypr(a)), a)


def _eye_rig() -> Rig:
    """A rig whose 68 landmark vertices are the drawn face and whose shapes include the eyeLooks."""
    L = face_landmarks()
    names = ["jawOpen", "eyeLookUp_L", "eyeLookDown_L", "eyeLookIn_L", "eyeLookOut_L",
             "eyeLookUp_R", "eyeLookDown_R", "eyeLookIn_R", "eyeLookOut_R"]
    deltas = np.zeros((len(names), 68, 3))
    deltas[0, 48:68, 1] = -1.0
    for k in range(1, len(names)):   # tiny lid motion so the shapes are not degenerate
        deltas[k, 37 + 6 * (k > 4): 42 + 6 * (k > 4), 1] = 0.02 * (1 if k % 2 else -1)
    return Rig(L, deltas, names, landmark_vertices=np.arange(68))


LENS = math.degrees(math.atan2(3.0, 40.5))   # the lens's yaw from each eyeball centre (frontal head)
AT_LENS = "lens"


def _take(gazes, lens_frames=None):
    """A take of drawn frames; a gaze "lens" is both eyes looking into the lens (converged)."""
    pts, eyes = [], {}
    for k, g in enumerate(gazes):
        img, p, *_ = render([(LENS, 0), (-LENS, 0)] if g == AT_LENS else [g, g], seed=k)
        pts.append(p)
        eyes[k] = eyes_from_image(img, p)
    take = TakeSource.from_arrays(np.array(pts), np.arange(len(gazes)) / 30.0, image_size=SIZE)
    take.eyes, take.lens_frames = eyes, lens_frames
    return take


def test_session_writes_gaze_eyelooks_and_livelink_eye_columns(tmp_path):
    gazes = [AT_LENS] * 12 + [(20, 0)] * 8 + [(0, 12)] * 8 + [AT_LENS] * 6   # mostly at the lens
    rig = _eye_rig()
    camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], *SIZE)
    result = CaptureSession(rig, camera, None, CaptureSettings(prior_method="ridge", jaw_mode="fixed")).run(_take(gazes))
    deg = np.degrees(result.gaze)
    # at the lens: its direction in the solved head frame (the head pose's own error stays in it)
    np.testing.assert_allclose(deg[10, :, 0], [LENS, -LENS], atol=2.0)
    assert deg[10, 0, 0] - deg[10, 1, 0] == pytest.approx(2 * LENS, abs=1.0)
    assert abs(deg[10, :, 1]).max() < 1.5
    np.testing.assert_allclose(deg[17:20, :, 0], 20, atol=3)   # toward the performer's left
    np.testing.assert_allclose(deg[25:28, :, 1], 12, atol=3)   # looking down
    col = {n: i for i, n in enumerate(rig.names)}
    w = result.weights
    assert (w[17:20, col["eyeLookOut_L"]] > 0.4).all() and (w[17:20, col["eyeLookIn_R"]] > 0.4).all()
    assert (w[17:20, col["eyeLookIn_L"]] == 0).all()
    assert (w[25:28, col["eyeLookDown_L"]] > 0.2).all() and (w[25:28, col["eyeLookUp_R"]] == 0).all()
    result.write_livelink_csv(tmp_path / "llf.csv", fps=None)   # the take's own rows: compared one to one
    back = read_livelink_csv(tmp_path / "llf.csv")
    np.testing.assert_allclose(gaze_from_livelink(back.eye_ypr), np.nan_to_num(result.gaze), atol=1e-9)
    off = CaptureSession(rig, camera, None, CaptureSettings(prior_method="ridge", jaw_mode="fixed", gaze=False)).run(_take(gazes))
    assert off.gaze is None and read_livelink_csv_zero(off, tmp_path)


def read_livelink_csv_zero(result, tmp_path) -> bool:
    result.write_livelink_csv(tmp_path / "off.csv")
    return not read_livelink_csv(tmp_path / "off.csv").eye_ypr.any()


def test_marked_lens_frames_set_the_zero_and_bad_marks_are_an_error():
    gazes = [(15, 0)] * 10 + [AT_LENS] * 4         # mostly looking aside: the median would be wrong
    rig = _eye_rig()
    camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], *SIZE)
    session = CaptureSession(rig, camera, None, CaptureSettings(prior_method="ridge", jaw_mode="fixed"))
    median = session.run(_take(gazes))
    marked = session.run(_take(gazes, lens_frames=[10, 11, 12, 13]))
    assert abs(np.degrees(median.gaze[5, :, 0]).mean()) < 2.0    # the median took "aside" as the lens
    np.testing.assert_allclose(np.degrees(marked.gaze[5, :, 0]), 15, atol=2)   # the marks put it right
    with pytest.raises(FacecapError, match="looking into the lens"):
        session.run(_take(gazes, lens_frames=[500]))


def test_plain_float_kalman_is_polykalman_order_one():
    from solver.tracking.gaze import ConstantVelocityKalman
    from solver.tracking.kalman import PolyKalman

    rng = np.random.default_rng(3)
    a, b = ConstantVelocityKalman(2, 100.0, 0.06, 1 / 30), PolyKalman(2, order=1, process_noise=100.0,
                                                                      measurement_noise=0.06, dt=1 / 30)
    for k in range(40):
        t = k / 30 + (0.01 if k == 20 else 0.0)
        if k % 7 == 3:
            np.testing.assert_allclose(a.predict(t), b.predict(t), atol=1e-12)
        else:
            z = rng.normal(0, 0.1, 2)
            np.testing.assert_allclose(a.update(z, t), b.update(z, t), atol=1e-12)


def test_calibration_moves_a_misplaced_eyeball_to_the_performers_eye():
    """The rig's eyeballs 4 mm too low and 2 mm to the side: raw angles carry a ~25° offset and a
    compressed range; moved by the lens frames, a 25° glance reads 25° again (within 0.5°)."""
    from solver.tracking.gaze import calibrate_model, raw_gaze
    from tests.solver.synthetic_eyes import _project, eyeball_centres, gaze_direction

    L = face_landmarks()
    rvec, tvec = render([(0, 0), (0, 0)])[2:4]
    truth = [(LENS, 0.0), (-LENS, 0.0)] * 3 + [(25.0, -15.0), (25.0, -15.0)]
    iris = np.array([_project(eyeball_centres(L)[e % 2][None] + gaze_direction(*truth[e]), rvec, tvec)[0]
                     for e in range(len(truth))]).reshape(-1, 2, 2)
    eyes = np.concatenate([iris, np.ones((len(iris), 2, 1))], axis=2)
    T = len(eyes)
    rv, tv = np.tile(rvec, (T, 1)), np.tile(tvec, (T, 1))
    model = EyeModel.from_corners(L)
    model.centres = model.centres + [[0.2, -0.4, 0.0], [0.2, -0.4, 0.0]]
    solve = lambda m: raw_gaze(m, eyes, None, rv, tv, K)   # noqa: E731
    raw = solve(model)
    assert np.degrees(raw[0, 0, 1] - raw[0, 0, 3]) < -20          # looks far up while at the lens
    lens_frames = np.array([True] * 3 + [False])
    _moved, raw = calibrate_model(model, raw, lens_frames, solve)
    got = np.degrees(raw[3, :, :2] - calibration_offset(raw, lens_frames))
    np.testing.assert_allclose(got, [[25, -15], [25, -15]], atol=0.5)


def test_solve_command_reads_iris_columns_and_writes_live_link_eye_angles(tmp_path, capsys):
    import json

    from solver.cli import main
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    gazes = [AT_LENS] * 8 + [(20, 0)] * 6
    take = _take(gazes)
    pts = np.array([p for _, _, p in take.frames])
    eyes = np.array([take.eyes[k] for k in range(len(gazes))])
    write_landmarks_csv(tmp_path / "lm.csv", LandmarkTrack(np.arange(len(gazes)), np.arange(len(gazes)) / 30,
                                                           pts, *SIZE, eyes=eyes))
    _eye_rig().save(tmp_path / "rig.npz")
    (tmp_path / "cam.json").write_text(json.dumps(dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)))
    base = ["solve", "--rig", str(tmp_path / "rig.npz"), "--landmarks", str(tmp_path / "lm.csv"),
            "--camera", str(tmp_path / "cam.json"), "--prior-method", "ridge", "--jaw-mode", "fixed",
            "--format", "llf", "--no-quality", "--quiet"]
    assert main(base + ["--out", str(tmp_path / "on.csv"), "--gaze-lens-frames", "0-7"]) == 0
    on = read_livelink_csv(tmp_path / "on.csv")
    yaw = -on.eye_ypr[:, 0]                                      # LeftEyeYaw = −(facecap yaw)
    assert np.degrees(yaw[-1]) == pytest.approx(20, abs=3)
    assert on.weights[-1, on.names.index("EyeLookOutLeft")] > 0.4
    assert main(base + ["--out", str(tmp_path / "off.csv"), "--no-gaze"]) == 0
    assert not read_livelink_csv(tmp_path / "off.csv").eye_ypr.any()
    assert main(base + ["--out", str(tmp_path / "bad.csv"), "--gaze-lens-frames", "a-b"]) == 2
    assert "--gaze-lens-frames" in capsys.readouterr().err


def test_blinks_hold_the_gaze_instead_of_reading_a_sinking_iris():
    """A lid closing over the iris drags its detected centre down; the frames around a shut eye
    are held (:func:`~solver.tracking.gaze.blink_frames`), and a hold keeps the last gaze rather
    than extrapolating a velocity."""
    from solver.tracking.gaze import blink_frames, eye_openness

    T = 40
    times = np.arange(T) / 30.0
    pts = np.tile(face_landmarks()[None, :, :2], (T, 1, 1)).astype(np.float64)
    ear0 = eye_openness(pts[:1], np.zeros(1, bool))[0]
    shut = [18, 19, 20]
    for k, f in zip([16, 17, 18, 19, 20, 21, 22], [0.8, 0.45, 0.2, 0.1, 0.2, 0.45, 0.8]):
        for eye in (np.arange(36, 42), np.arange(42, 48)):      # both lids toward the corner line
            centre = pts[k, eye, 1].mean()
            pts[k, eye, 1] = centre + f * (pts[k, eye, 1] - centre)
    lost = np.zeros(T, bool)
    lost[30] = True
    held = blink_frames(pts, lost, times)
    ear = eye_openness(pts, lost)
    assert np.isnan(ear[30]).all() and np.allclose(ear[0], ear0)
    assert held[shut].all()                                  # shut
    assert held[16:23].all() and not held[:15].any() and not held[24:].any()   # ± 2 frames (0.07 s)
    # the filter: steady gaze, then a held stretch keeps the last value exactly
    f = GazeFilter(30.0)
    for k in range(15):
        f.step(np.array([[0.1 + 0.002 * k, 0.05]] * 2), np.ones(2), times[k])
    before = f.step(np.array([[0.13, 0.05]] * 2), np.ones(2), times[15])
    for k in range(16, 23):
        out = f.step(np.full((2, 2), np.nan), np.zeros(2), times[k])
        np.testing.assert_allclose(out, before)


def test_a_calibrated_rest_pitched_by_the_rigs_nose_does_not_read_as_eyes_looking_up(monkeypatch):
    """A rig whose nose juts 2 cm and sits 6 mm lower than the performer's: the rest posed on the
    inner points is pitched, and the offsets hold that pitch in every frame. The eyes, at the lens
    with a frontal head, then read as looking up unless their angles are measured against the
    head that all 68 points pose (:func:`solver.fitting.neutral.rest_head_rotation`); the head's
    Live Link angles are turned with them."""
    from solver.fitting import neutral

    base = _eye_rig()
    L = base.neutral.copy()
    L[27:36, 2] += 2.0
    L[27:36, 1] -= 0.6
    rig = Rig(L, base.deltas, base.names, landmark_vertices=np.arange(68))
    camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], *SIZE)
    gazes = [AT_LENS] * 12 + [(20, 0)] * 8 + [(0, 12)] * 8 + [AT_LENS] * 6
    session = CaptureSession(rig, camera, None, CaptureSettings(prior_method="ridge", jaw_mode="fixed"))
    measured = session.run(_take(gazes))
    monkeypatch.setattr(neutral, "rest_head_rotation", lambda *a, **k: np.eye(3))
    unturned = session.run(_take(gazes))
    def pitch(r):   # the eyes' pitch at the lens (truth: 0)
        return abs(np.degrees(r.gaze[:12, :, 1])).mean()

    assert pitch(unturned) > 6.0                       # the model's pitch, read as a look up
    assert pitch(measured) < 0.75 * pitch(unturned)
    np.testing.assert_allclose(np.degrees(measured.gaze[17:20, :, 0]), 20, atol=3)   # looks still read
    head = np.degrees(measured.head_ypr()[:12, 1]).mean(), np.degrees(unturned.head_ypr()[:12, 1]).mean()
    assert abs(head[0]) < abs(head[1]) - 2.0           # the head's pitch is the performer's, nearer 0


def test_a_held_look_down_is_no_blink_but_eyes_held_shut_are():
    """Lids narrowed for longer than a blink lasts are a look down (or a squint): the gaze reads
    its iris and the take's shut level ignores it; lids surely shut stay shut however long, and a
    brief dip is a blink (:func:`~solver.tracking.gaze.blinks`)."""
    from solver.tracking.gaze import BLINK_MAX_SECONDS, blink_frames, blinks, eye_openness
    from solver.tracking.lids import closed_levels

    T = 150                                   # mostly open: the take's median is the open eye
    times = np.arange(T) / 30.0
    pts = np.tile(face_landmarks()[None, :, :2], (T, 1, 1)).astype(np.float64)
    squeeze = np.ones(T)
    squeeze[10:13] = [0.5, 0.1, 0.5]          # a blink, 0.1 s
    squeeze[30:60] = 0.45                     # a look down held 1 s: narrower than the blink rule
    squeeze[90:110] = 0.15                    # eyes held shut 0.7 s
    for k in range(T):
        for eye in (np.arange(36, 42), np.arange(42, 48)):
            centre = pts[k, eye, 1].mean()
            pts[k, eye, 1] = centre + squeeze[k] * (pts[k, eye, 1] - centre)
    lost = np.zeros(T, bool)
    ear = eye_openness(pts, lost)
    b = blinks(ear, times)
    assert b[10:13].all() and not b[30:60].any() and b[90:110].all()
    assert not b[:10].any() and not b[13:30].any() and not b[60:90].any() and not b[110:].any()
    assert blinks(ear, None)[30:60].all()                # without times: every narrowed frame
    b_short = blinks(ear, times, max_seconds=0.05)        # too long for that: only its surely shut frame
    assert not b_short[[10, 12]].any() and b_short[11].all()
    assert BLINK_MAX_SECONDS < 30 / 30.0
    held = blink_frames(pts, lost, times)
    assert not held[32:58].any() and held[11].all()      # the look's iris is read, the blink's not
    levels = closed_levels(pts, lost, times)              # the shut level: the blink and the shut eyes
    np.testing.assert_allclose(levels, np.median([ear[11], ear[95]], axis=0), rtol=1e-9)
    assert (closed_levels(pts, lost) <= ear[35] + 1e-12).all()   # no times: the look counted too


def _held_ear(levels: tuple[float, float], T: int = 180, hold: slice = slice(30, 150), noise: float = 0.015,
              open_ear: float = 0.33) -> np.ndarray:
    """(T, 2) eye aspect ratios: open at ``open_ear``, held at ``levels`` × open over ``hold`` with
    ``noise`` of detector-like jitter on both eyes."""
    rng = np.random.default_rng(3)
    ear = np.full((T, 2), open_ear) + rng.normal(0.0, 0.004, (T, 2))
    ear[hold] = np.asarray(levels) * open_ear + rng.normal(0.0, noise, (hold.stop - hold.start, 2))
    return ear


def test_eyes_shut_for_most_of_a_take_are_shut_against_the_rest_and_through_their_noise():
    """Eyes held shut for 4 s of a 6 s take (a performer crying with her eyes shut): the take's
    median is then shut, so against it the shut eyes were no blink. Against the rest's open level
    (:func:`~solver.tracking.gaze.open_levels`) the held run is eyes held shut, all of it, although
    its noise crosses the frame-wise line; the eye that reads less shut (MediaPipe's left eye on
    ``single_face.mp4``: 0.36 of open) is shut with the other. A held look down is not, with the
    same noise (before :func:`~solver.tracking.gaze.narrowed_runs` its pieces counted as blinks)."""
    from solver.tracking.gaze import blinks, open_levels
    from solver.tracking.lids import closed_levels

    times, hold = np.arange(180) / 30.0, slice(30, 150)
    rest = np.zeros(180, bool)
    rest[:30] = True
    ear = _held_ear((0.28, 0.37))
    level = open_levels(ear, rest)
    np.testing.assert_allclose(level, 0.33, atol=0.005)
    assert np.nanmedian(ear, axis=0).max() < 0.15                      # the take's median is shut
    shut = blinks(ear, times, open_level=level)
    assert shut[hold].all() and not shut[:30].any() and not shut[150:].any()
    assert not blinks(ear, times)[hold].all()                          # against the take's median: not
    look = _held_ear((0.47, 0.47))                                     # a held look down
    assert not blinks(look, times, open_level=open_levels(look, rest))[hold].any()
    wink = _held_ear((0.2, 1.0))                                       # one eye shut: only that one
    shut = blinks(wink, times, open_level=open_levels(wink, rest))
    assert shut[hold, 0].all() and not shut[:, 1].any()
    lost = _held_ear((1.0, 1.0))                                       # two blinks, the face lost between
    lost[40:43] = lost[80:83] = 0.45 * 0.33                          # brief, not surely shut
    lost[43:80] = np.nan
    shut = blinks(lost, times, open_level=open_levels(lost, rest))
    assert shut[40:43].all() and shut[80:83].all()                     # a lost gap joins no runs
    # the shut level of eyes held shut is where they are held, not their noisiest frame
    levels = closed_levels(_ear_points(ear), np.zeros(180, bool), times, rest)
    np.testing.assert_allclose(levels, np.median(ear[hold], axis=0), atol=0.01)
    assert (levels > ear[hold].min(axis=0) + 0.02).all()


def _ear_points(ear: np.ndarray) -> np.ndarray:
    """(T, 68, 2) drawn landmarks whose lids are squeezed to give aspect ratios ``ear`` (T, 2)."""
    from solver.landmarks.eyes import EYE_POINTS, eye_aspect_ratio

    base = face_landmarks()[:, :2].astype(np.float64)
    pts = np.tile(base[None], (len(ear), 1, 1))
    for e, idx in enumerate(EYE_POINTS):
        idx = list(idx)
        centre, r0 = base[idx, 1].mean(), eye_aspect_ratio(base[idx])
        pts[:, idx, 1] = centre + (ear[:, e:e + 1] / r0) * (base[idx, 1] - centre)
    return pts


def _lid_look_rig() -> Rig:
    """The drawn face with eyeBlink (upper lid onto the lower) and ICT-like eyeLooks: eyeLookDown
    lowers the upper lid by 60 % of a blink and the lower lid a little; the other looks barely
    move the lids."""
    L = face_landmarks()
    names = ["jawOpen", "eyeBlink_R", "eyeBlink_L", "eyeLookUp_L", "eyeLookDown_L", "eyeLookIn_L",
             "eyeLookOut_L", "eyeLookUp_R", "eyeLookDown_R", "eyeLookIn_R", "eyeLookOut_R"]
    col = {n: i for i, n in enumerate(names)}
    D = np.zeros((len(names), 68, 3))
    D[0, 48:68, 1] = -1.0
    for side, first in (("R", 36), ("L", 42)):
        for u, lo in ((first + 1, first + 5), (first + 2, first + 4)):
            gap = L[lo, 1] - L[u, 1]
            D[col[f"eyeBlink_{side}"], u, 1] = gap
            D[col[f"eyeLookDown_{side}"], u, 1] = 0.6 * gap
            D[col[f"eyeLookDown_{side}"], lo, 1] = 0.1 * gap
            D[col[f"eyeLookUp_{side}"], u, 1] = -0.2 * gap
        for look in ("In", "Out"):
            D[col[f"eyeLook{look}_{side}"], first + 1: first + 6, 0] = 0.02
    return Rig(L, D, names, landmark_vertices=np.arange(68))


def test_a_held_look_down_solves_as_a_look_not_a_blink():
    """A performer looks down 20° for a second; the upper lids follow the eyes (the rig's own
    eyeLookDown at that angle). The gaze reads the look, and the blink is only what the lids close
    beyond it: none (before :func:`~solver.tracking.lids.lids_beyond_the_look`: eyeBlink 0.31 on
    top of the look, the lid lowered twice)."""
    from solver.tracking.gaze import EYELOOK_FULL_DEG
    from tests.solver.synthetic_eyes import _project, eyeball_centres, gaze_direction, head_pose

    rig = _lid_look_rig()
    col = {n: i for i, n in enumerate(rig.names)}
    rvec, tvec = head_pose()
    camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], *SIZE)
    pitch = [0.0] * 30 + [20.0] * 30 + [0.0] * 30
    down = np.array(pitch) / EYELOOK_FULL_DEG[1]
    centres = eyeball_centres(face_landmarks())
    pts, eyes = [], {}
    for k, p in enumerate(pitch):
        w = np.zeros(rig.n_shapes)
        w[[col["eyeLookDown_L"], col["eyeLookDown_R"]]] = down[k]
        pts.append(_project(rig.neutral + np.tensordot(w, rig.deltas, 1), rvec, tvec))
        g = gaze_direction(0.0, p)
        iris = _project(centres + 1.0 * g, rvec, tvec)
        eyes[k] = np.c_[iris, np.ones(2)]
    take = TakeSource.from_arrays(np.array(pts), np.arange(len(pitch)) / 30.0, image_size=SIZE)
    take.eyes = eyes
    result = CaptureSession(rig, camera, None, CaptureSettings(prior_method="ridge", jaw_mode="fixed")).run(take)
    W = result.weights
    looking = slice(40, 58)
    assert (W[looking, col["eyeLookDown_L"]] > 0.4).all() and (W[looking, col["eyeLookDown_R"]] > 0.4).all()
    assert W[looking, col["eyeBlink_L"]].max() < 0.1 and W[looking, col["eyeBlink_R"]].max() < 0.1
    assert W[:25, col["eyeBlink_L"]].max() < 0.05                   # the rest stays open
