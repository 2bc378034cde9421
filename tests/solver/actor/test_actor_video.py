"""Actor calibration from landmarks (solver.actor.calibration, actor_fit, actor_identity) on a small
synthetic face rig: known identity offsets recovered, clear errors, optional neutral frames."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.spatial import Delaunay

from solver.actor.joint_fit import FrameSet, JointProblem
from solver.actor.identity import IdentityBasis
from solver.actor.calibration import (MIN_FRAMES, OnlineActorCalibration, fit_actor_from_landmarks,
                                select_frames, track_take)
from solver.geometry.camera import Camera
from solver.errors import FacecapError
from solver.prior.terms import RidgePrior
from solver.geometry.align import umeyama
from solver.rig import Rig

CAM = Camera(800.0, 800.0, 319.5, 239.5, 640, 480)
FLIP = np.diag([1.0, -1.0, -1.0])


def bumps(X, rng, n, radius, scale):
    """A smooth random vector field on points X: Gaussian bumps at random points of X."""
    c = X[rng.choice(len(X), n, replace=False)]
    g = np.exp(-((X[:, None] - c[None]) ** 2).sum(2) / (2 * radius ** 2))
    return g @ rng.normal(0, scale, (n, 3))


def face_rig(seed=0, n_shapes=8):
    """A face-sized (cm) curved surface with 68 spread landmark vertices and smooth shapes."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 25))
    keep = u ** 2 + v ** 2 <= 1.0
    u, v = u[keep], v[keep]
    X = np.c_[7 * u, 9 * v, 4 * np.cos(1.3 * u) * np.cos(0.9 * v) + 2 * np.exp(-(u ** 2 + v ** 2) * 8)]
    lm = [int(np.argmin(np.abs(u) + np.abs(v)))]     # farthest-point spread landmarks
    d = np.linalg.norm(X - X[lm[0]], axis=1)
    while len(lm) < 68:
        lm.append(int(np.argmax(d)) if len(lm) % 2 else int(np.argsort(d)[len(d) // 2]))
        d = np.minimum(d, np.linalg.norm(X - X[lm[-1]], axis=1))
    assert len(set(lm)) == 68
    deltas = np.stack([bumps(X, rng, 3, 2.5, 0.6) for _ in range(n_shapes)])
    tris = Delaunay(np.c_[u, v]).simplices.astype(np.int32)
    return Rig(X, deltas, [f"shape{i}" for i in range(n_shapes)], np.array(lm),
               face_indices=tris.ravel(), face_offsets=np.arange(len(tris) + 1, dtype=np.int32) * 3)


def performer(rig, seed=1, mean_cm=0.4):
    """The rig with a smooth identity offset (rigid part removed, mean ``mean_cm`` at landmarks)."""
    rng = np.random.default_rng(seed)
    X = rig.neutral.astype(np.float64)
    off = bumps(X, rng, 6, 4.0, 1.0)
    lm = rig.landmark_vertices
    _, R, t = umeyama(X[lm], X[lm] + off[lm], with_scale=False)
    off = (X + off - t) @ R - X
    off *= mean_cm / np.linalg.norm(off[lm], axis=1).mean()
    return Rig(X + off, rig.deltas, rig.names, lm, face_indices=rig.face_indices,
               face_offsets=rig.face_offsets), off


def take(rig, n=90, seed=2, sigma=0.5, neutral_every=0, turn=1.0):
    """(points (n, 68, 2), times, true weights): sparse expressions and a head rotating by
    ``turn`` × (±20° yaw, ±11° pitch)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    W = np.clip(rng.normal(0, 0.25, (n, rig.n_shapes)), 0, 1)
    W = np.array([np.convolve(w, np.ones(5) / 5, mode="same") for w in W.T]).T
    if neutral_every:
        W[::neutral_every] = 0.0
    pts = np.empty((n, 68, 2))
    for k in range(n):
        yaw = turn * 0.35 * math.sin(2 * math.pi * t[k] / 3.0)
        pitch = turn * 0.2 * math.sin(2 * math.pi * t[k] / 2.3)
        R = FLIP @ cv2.Rodrigues(np.array([pitch, yaw, 0.0]))[0]
        X = rig.shape(W[k])[rig.landmark_vertices]
        C = X @ R.T + [0.0, 0.0, 50.0]
        pts[k] = C[:, :2] / C[:, 2:] * 800.0 + [319.5, 239.5]
    return pts + rng.normal(0, sigma, pts.shape), t, W


def offset_error(report, true_off, rig):
    """Mean landmark-offset error (cm) after removing the similarity part (not identifiable:
    the pose absorbs rotation and translation, the distance absorbs scale)."""
    lm = rig.landmark_vertices
    X = rig.neutral[lm].astype(np.float64)
    est = X + report.landmark_offsets
    s, R, t = umeyama(est, X + true_off[lm])
    return float(np.linalg.norm(s * est @ R.T + t - X - true_off[lm], axis=1).mean())


PRIOR = RidgePrior(2.0)


def test_recovers_a_known_identity_offset_with_head_rotation():
    rig = face_rig()
    perf, off = performer(rig, mean_cm=0.4)
    pts, t, _ = take(perf)
    actor, report = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t)
    err = offset_error(report, off, rig)
    assert err < 0.08, f"landmark offsets recovered to {10 * err:.2f} mm of 4 mm"
    # the actor rig carries the offset at every landmark vertex and keeps the expressions
    lm = rig.landmark_vertices
    np.testing.assert_allclose(actor.neutral[lm] - rig.neutral[lm], report.landmark_offsets, atol=1e-4)
    np.testing.assert_array_equal(actor.deltas, rig.deltas)
    assert report.iterations[-1]["tracker_px"] < report.iterations[0]["tracker_px"]
    assert len(report.frames_used) <= 200 and report.observability.shape == (3,)


def test_depth_is_observed_through_head_rotation():
    rig = face_rig()
    perf, _ = performer(rig, mean_cm=0.4)
    obs = []
    for turn in (1.0, 0.0):
        pts, t, _ = take(perf, turn=turn)
        obs.append(fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t, rounds=1)[1].observability)
    # x, y are seen in any frame; depth mainly when the head turns (a frontal head gives only
    # perspective cues, so the prior keeps more of its say)
    assert obs[1][2] > 2.5 * obs[0][2] and obs[1][:2].max() < 0.5 * obs[1][2]


def test_calibration_on_the_rigs_own_face_changes_little():
    rig = face_rig()
    pts, t, _ = take(rig)
    _, report = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t)
    # (the weight sparsity of the joint fit moves a little of the take's expression into it)
    assert report.offset_mean < 0.05, f"own face moved by {10 * report.offset_mean:.2f} mm"


def test_neutral_frames_are_optional_and_held_at_zero():
    rig = face_rig()
    perf, off = performer(rig, seed=3, mean_cm=0.5)
    pts, t, W = take(perf, neutral_every=10)
    neutral = np.flatnonzero(W.sum(1) == 0)
    _, without = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t)
    _, given = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, neutral_frames=neutral, times=t)
    assert set(neutral) <= set(given.frames_used) and np.array_equal(given.neutral_frames, neutral)
    # without them a smooth part of the take's mean expression goes into the identity (the prior
    # pulls the weights to 0); with them it cannot
    e_given, e_without = offset_error(given, off, rig), offset_error(without, off, rig)
    assert e_given < 0.05 and e_without < 0.12 and e_given < e_without


def test_too_few_tracked_frames_is_a_clear_error():
    rig = face_rig()
    pts, t, _ = take(rig, n=80)
    pts[MIN_FRAMES - 1:] = np.nan
    with pytest.raises(FacecapError, match=f"at least {MIN_FRAMES} frames"):
        fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t)


def test_bad_neutral_frames_are_clear_errors():
    rig = face_rig()
    pts, t, _ = take(rig, n=60)
    with pytest.raises(FacecapError, match="outside the take"):
        fit_actor_from_landmarks(rig, pts, CAM, PRIOR, neutral_frames=[70], times=t)
    pts[5] = np.nan
    with pytest.raises(FacecapError, match="no landmarks"):
        fit_actor_from_landmarks(rig, pts, CAM, PRIOR, neutral_frames=[5], times=t)


def test_identity_field_interpolates_landmarks_and_moves_other_parts_rigidly():
    rig = face_rig()
    X = rig.neutral
    # add a detached "eyeball" (a triangle) behind the surface and a far-away "back of the head"
    # point joined to the skin by a triangle
    V = len(X)
    extra = np.array([[2.0, 3.0, 1.0], [2.5, 3.0, 1.0], [2.2, 3.5, 1.0], [0.0, 0.0, -40.0]])
    faces = np.concatenate([rig.face_indices, [V, V + 1, V + 2], [0, 1, V + 3]]).astype(np.int32)
    offsets = np.concatenate([rig.face_offsets, rig.face_offsets[-1] + [3, 6]]).astype(np.int32)
    big = Rig(np.vstack([X, extra]), np.zeros((1, V + 4, 3)), ["s"], rig.landmark_vertices,
              face_indices=faces, face_offsets=offsets)
    basis = IdentityBasis.from_rig(big, length_scale=3.0)
    z = np.random.default_rng(0).normal(size=(3, basis.n_modes))
    field = basis.field(z)
    np.testing.assert_allclose(field[big.landmark_vertices], basis.landmark_offsets(z), atol=1e-9)
    eye = field[V:V + 3]
    np.testing.assert_allclose(eye, np.broadcast_to(eye[0], eye.shape))       # rigid
    assert np.linalg.norm(eye[0]) > 0
    assert np.linalg.norm(field[-1]) < 1e-6 * np.linalg.norm(field[:V], axis=1).max()  # not dragged
    assert basis.skin[:V].all() and not basis.skin[V:V + 3].any() and basis.skin[-1]
    z2 = basis.project(basis.landmark_offsets(z))
    np.testing.assert_allclose(basis.landmark_offsets(z2), basis.landmark_offsets(z), atol=1e-6)


def test_joint_gradient_matches_finite_differences():
    rig = face_rig(n_shapes=4)
    basis = IdentityBasis.from_rig(rig, 3.0)
    rng = np.random.default_rng(0)
    F = 3
    R = np.stack([cv2.Rodrigues(rng.normal(0, 0.2, 3))[0] @ FLIP for _ in range(F)])
    t = np.tile([0.0, 0.0, 55.0], (F, 1))
    alpha = rng.uniform(0.1, 0.9, (F, 4))
    z = rng.normal(size=(3, basis.n_modes))
    fs = FrameSet(rng.uniform(200, 400, (F, 68, 2)), np.tile(rig.landmark_vertices, (F, 1)), R, t,
                  alpha, np.zeros(F, bool))
    prob = JointProblem(rig, basis, CAM.K, np.ones(68), RidgePrior(3.0), identity_weight=0.7)
    prob.set_frames(fs)
    kappa = 1e9  # quadratic loss: the Gauss–Newton gradient is exact
    _, _, g, _, gz = prob.normal_equations(z, R, t, alpha, kappa)
    E0, eps = prob.energy(z, R, t, alpha, kappa), 1e-6
    num = np.array([(prob.energy(z + eps * np.eye(z.size)[i].reshape(z.shape), R, t, alpha, kappa) - E0) / eps
                    for i in range(z.size)])
    np.testing.assert_allclose(num, gz, rtol=1e-4, atol=1e-4 * np.abs(gz).max())
    num_f = []
    for i in range(10):
        Rn, tn, an = R.copy(), t.copy(), alpha.copy()
        if i < 3:
            Rn[1] = cv2.Rodrigues(eps * np.eye(3)[i])[0] @ R[1]
        elif i < 6:
            tn[1, i - 3] += eps
        else:
            an[1, i - 6] += eps
        num_f.append((prob.energy(z, Rn, tn, an, kappa) - E0) / eps)
    np.testing.assert_allclose(num_f, g[1], rtol=1e-4, atol=1e-4 * np.abs(g[1]).max())


def test_select_frames_spreads_and_keeps_required_rows():
    rig = face_rig()
    pts, t, _ = take(rig, n=120)
    track = track_take(rig, CAM, pts, t, PRIOR)
    sel = select_frames(track, 40, required=np.array([7, 90]))
    assert len(sel) == 40 and {7, 90} <= set(sel) and len(set(sel)) == 40


def test_online_calibration_switches_to_the_actor_rig():
    rig = face_rig()
    perf, _ = performer(rig, mean_cm=0.4)
    pts, t, _ = take(perf, n=120)
    cal = OnlineActorCalibration(rig, CAM, PRIOR, calibration_seconds=2.0)
    results = [cal.step(p, tt) for p, tt in zip(pts, t)]
    assert cal.calibrated_ and cal.rig_ is cal.actor_rig_ and cal.n_buffered_ == 61
    assert len(results) == 120 and not any(r.lost for r in results)
    late = np.mean([r.reprojection_error_px for r in results[90:]])
    before = np.mean([r.reprojection_error_px for r in cal.resolve_buffer()])
    generic = track_take(rig, CAM, pts, t, PRIOR).error_px[90:].mean()
    assert late < generic and np.isfinite(before)


def test_online_calibration_on_a_short_take_says_why_not():
    rig = face_rig()
    pts, t, _ = take(rig, n=20)
    cal = OnlineActorCalibration(rig, CAM, PRIOR, calibration_seconds=2.0)
    for p, tt in zip(pts, t):
        cal.step(p, tt)
    assert not cal.finish() and not cal.calibrated_ and "need at least" in cal.error_
    assert cal.rig_ is rig


def test_online_calibration_with_bad_neutral_frames_goes_on_with_the_rig():
    rig = face_rig()
    pts, t, _ = take(rig, n=60)
    cal = OnlineActorCalibration(rig, CAM, PRIOR, calibration_seconds=1.5, neutral_frames=[500])
    results = [cal.step(p, tt) for p, tt in zip(pts, t)]
    assert not cal.calibrated_ and "outside the take" in cal.error_ and cal.rig_ is rig
    assert len(results) == 60 and cal.n_buffered_ == 46


def test_actor_rig_keeps_the_stored_vertex_regions():
    from solver.actor.calibration import make_actor_rig

    rig = face_rig(n_shapes=2)
    rig.vertex_regions = {"face": np.arange(0, rig.n_vertices, 3)}
    actor = make_actor_rig(rig, np.full(rig.neutral.shape, 0.1))
    np.testing.assert_allclose(actor.neutral, rig.neutral + 0.1, atol=1e-6)
    np.testing.assert_array_equal(actor.vertex_regions["face"], rig.vertex_regions["face"])


def test_progress_callback_reports_steps_and_changes_nothing():
    rig = face_rig()
    perf, _ = performer(rig, mean_cm=0.4)
    pts, t, _ = take(perf, n=60)
    seen = []
    actor, report = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t, rounds=2,
                                             progress=lambda f, m: seen.append((f, m)))
    plain, plain_report = fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t, rounds=2)
    np.testing.assert_array_equal(actor.neutral, plain.neutral)
    np.testing.assert_array_equal(report.landmark_offsets, plain_report.landmark_offsets)
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    messages = " ".join(m for _, m in seen)
    assert "round 1/2: tracking frame 1 of 60" in messages and "round 2/2: joint fit" in messages


def test_progress_callback_can_stop_the_fit():
    class Stop(Exception):
        pass

    def stop_in_round_2(fraction, message):
        if message.startswith("round 2/"):
            raise Stop(message)

    rig = face_rig()
    pts, t, _ = take(rig, n=40)
    with pytest.raises(Stop, match="round 2/2: tracking frame 1 of 40"):
        fit_actor_from_landmarks(rig, pts, CAM, PRIOR, times=t, rounds=2, progress=stop_in_round_2)
