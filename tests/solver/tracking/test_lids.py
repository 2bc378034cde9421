"""The lids' own blink measurement (solver.tracking.lids): the closure read from the eye aspect
ratio against the calibrated rest, and the fit term that lets it count against look-alike shapes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from solver.geometry.camera import Camera
from solver.prior.terms import RidgePrior
from solver.rig import Rig
from solver.session import CaptureSession
from solver.settings import CaptureSettings
from solver.take import TakeSource
from solver.tracking.lids import MeasuredTerm, blink_columns, closed_levels, lid_targets, wide_columns
from solver.tracking.pose import project
from tests.solver.synthetic_eyes import FRONTAL, face_landmarks

CAMERA = Camera.guess(640, 480)
T_FRONT = np.array([0.0, 0.0, 40.0])
RVEC = cv2.Rodrigues(FRONTAL)[0].ravel()
NAMES = ["eyeBlinkRight", "eyeBlinkLeft", "browDownRight", "browDownLeft", "jawOpen"]


def lid_rig() -> Rig:
    """68 landmarks with shaped eyes; eyeBlink closes each upper lid onto the lower one; browDown
    lowers the brows and, as ICT's does, the upper lid by 40 % of a blink (a look-alike)."""
    L = face_landmarks()
    D = np.zeros((len(NAMES), 68, 3))
    for e, (upper, lower, brows) in enumerate([((37, 38), (41, 40), range(17, 22)),
                                               ((43, 44), (47, 46), range(22, 27))]):
        for u, lo in zip(upper, lower):
            D[e, u, 1] = L[lo, 1] - L[u, 1]
            D[2 + e, u, 1] = 0.4 * (L[lo, 1] - L[u, 1])
        D[2 + e, list(brows), 1] = -0.5
    D[4, 48:68, 1] = -np.linspace(0.2, 1.0, 20)
    return Rig(L, D, NAMES, landmark_vertices=np.arange(68))


def test_blink_columns_and_closure_targets():
    rig = lid_rig()
    assert blink_columns(rig.names) == (0, 1) and blink_columns(["jawOpen"]) is None
    assert blink_columns(["eyeBlink_R", "eyeBlink_L"]) == (0, 1)          # ICT's spelling
    N, D = rig.neutral.astype(float), rig.deltas.astype(float)
    for w, brow in [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (0.0, 1.0)]:
        pts = project(N + w * (D[0] + D[1]) + brow * (D[2] + D[3]), RVEC, T_FRONT, CAMERA.K)
        got = dict(lid_targets(N, D, (0, 1), pts, RVEC, T_FRONT, CAMERA.K))
        want = w if brow == 0 else 0.4       # a brow that lowers the lid reads as what it shows
        assert got[0] == pytest.approx(want, abs=0.03) and got[1] == pytest.approx(want, abs=0.03)


def test_measured_term_gradient_and_base():
    term = MeasuredTerm([(0, 0.7), (2, 0.1)], 5.0, RidgePrior(2.0))
    a = np.array([0.2, 0.4, 0.3])
    E, g, H = term.value_grad_hess(a)
    eps = 1e-6
    num = [(term.value_grad_hess(a + eps * np.eye(3)[i])[0] - E) / eps for i in range(3)]
    np.testing.assert_allclose(g, num, atol=1e-4)
    assert E == pytest.approx(5 * (0.5 ** 2 + 0.2 ** 2) + 2.0 * a @ a)
    assert H[0, 0] == pytest.approx(10.0 + 4.0) and H[1, 1] == pytest.approx(4.0)


def test_the_lids_measurement_wins_the_blink_back_from_a_look_alike():
    """A take whose eyes blink (no brow motion) on a rig where browDown also lowers the lids: with the
    lids' term the solved blink comes closer to the truth than without it."""
    rig = lid_rig()
    T = 60
    W = np.zeros((T, len(NAMES)))
    W[20:26, :2] = 0.9
    W[40:50, 4] = 0.6
    rng = np.random.default_rng(0)
    pts = np.array([project(rig.neutral + np.tensordot(W[k], rig.deltas, axes=1), RVEC, T_FRONT, CAMERA.K)
                    + rng.normal(0, 0.2, (68, 2)) for k in range(T)])

    def solve(lid_weight):
        s = CaptureSettings(jaw_mode="fixed", gaze=False, lid_weight=lid_weight)
        take = TakeSource.from_arrays(pts, np.arange(T) / 30.0)
        take.neutral_frames = list(range(10))
        return CaptureSession(rig, CAMERA, RidgePrior(200.0), s).run(take)   # a prior that shrinks

    without, with_term = solve(0.0), solve(1000.0)
    short = [0.9 - r.weights[20:26, :2].max(axis=0).mean() for r in (without, with_term)]
    assert short[1] < 0.5 * short[0]                                # the peak comes back
    assert with_term.weights[20:26, 2:4].max() < 0.1                # not explained by the brows
    assert np.abs(with_term.weights[:10, :2]).max() < 0.05           # the rest stays open


def test_the_takes_own_blinks_set_how_shut_a_shut_eye_looks():
    """A detector that closes the lids only 70 % of the way: the take's blinks give that level, the
    lids' term then reads it as a full blink, and a take without blinks keeps the rig's closure."""
    rig = lid_rig()
    N, D = rig.neutral.astype(float), rig.deltas.astype(float)
    T = 90
    closure = np.zeros(T)
    closure[20:24], closure[60:63] = [0.4, 0.7, 0.7, 0.4], [0.5, 0.7, 0.5]   # two blinks, 70 % shut
    pts = np.array([project(N + c * (D[0] + D[1]), RVEC, T_FRONT, CAMERA.K) for c in closure])
    lost = np.zeros(T, bool)
    levels = closed_levels(pts, lost)
    from solver.landmarks.eyes import EYE_POINTS, eye_aspect_ratio
    want = [eye_aspect_ratio(pts[21][list(idx)]) for idx in EYE_POINTS]
    np.testing.assert_allclose(levels, want, atol=1e-9)                # each blink's fullest frame
    half = dict(lid_targets(N, D, (0, 1), pts[21], RVEC, T_FRONT, CAMERA.K))
    full = dict(lid_targets(N, D, (0, 1), pts[21], RVEC, T_FRONT, CAMERA.K, levels))
    assert half[0] == pytest.approx(0.7, abs=0.03) and full[0] == pytest.approx(1.0, abs=1e-6)
    partway = dict(lid_targets(N, D, (0, 1), pts[20], RVEC, T_FRONT, CAMERA.K, levels))
    assert partway[0] == pytest.approx(0.4 / 0.7, abs=0.05)
    # no blink in the take: NaN, the rig's own shut lid stays the reference
    open_only = np.array([project(N + 0.2 * (D[0] + D[1]), RVEC, T_FRONT, CAMERA.K)] * 30)
    assert np.isnan(closed_levels(open_only, np.zeros(30, bool))).all()
    same = dict(lid_targets(N, D, (0, 1), pts[21], RVEC, T_FRONT, CAMERA.K, np.full(2, np.nan)))
    assert same == half
    assert closed_levels(None, lost) is None


def test_the_same_opening_reads_eye_wide_and_a_closing_lid_holds_it_at_zero():
    rig = lid_rig()
    L = rig.neutral.astype(float)
    N = L.copy()
    D = np.concatenate([rig.deltas.astype(float), np.zeros((2, 68, 3))])
    for e, upper in enumerate([(37, 38), (43, 44)]):
        D[5 + e, list(upper), 1] = 0.3 * abs(L[40, 1] - L[38, 1])         # eyeWide lifts the upper lid
    names = NAMES + ["eyeWideRight", "eyeWideLeft"]
    wide = wide_columns(names)
    assert wide == (5, 6) and wide_columns(["eyeWide_R", "eyeWide_L"]) == (0, 1)
    assert wide_columns(NAMES) is None
    lifted = project(N + 0.5 * (D[5] + D[6]), RVEC, T_FRONT, CAMERA.K)
    got = dict(lid_targets(N, D, (0, 1), lifted, RVEC, T_FRONT, CAMERA.K, wide=wide))
    assert got[5] == pytest.approx(0.5, abs=0.03) and got[6] == pytest.approx(0.5, abs=0.03)
    assert got[0] == 0.0 and got[1] == 0.0
    closing = project(N + 0.6 * (D[0] + D[1]), RVEC, T_FRONT, CAMERA.K)
    got = dict(lid_targets(N, D, (0, 1), closing, RVEC, T_FRONT, CAMERA.K, wide=wide))
    assert got[5] == 0.0 and got[6] == 0.0 and got[0] == pytest.approx(0.6, abs=0.03)


def look_rig() -> Rig:
    """:func:`lid_rig`'s blinks plus eyeLookDown, which, as ICT's does, lowers the upper lid by 60 %
    of a blink and the lower lid a little."""
    base = lid_rig()
    L = base.neutral
    names = list(base.names) + ["eyeLookDownRight", "eyeLookDownLeft"]
    D = np.concatenate([base.deltas, np.zeros((2, 68, 3))])
    for e, (upper, lower) in enumerate([((37, 38), (41, 40)), ((43, 44), (47, 46))]):
        for u, lo in zip(upper, lower):
            D[len(base.names) + e, u, 1] = 0.6 * (L[lo, 1] - L[u, 1])
            D[len(base.names) + e, lo, 1] = 0.1 * (L[lo, 1] - L[u, 1])
    return Rig(L, D, names, landmark_vertices=np.arange(68))


def test_a_look_down_leaves_the_blink_only_what_the_lids_close_beyond_it():
    """The fit read a held look down's narrowed lids as a blink; once the gaze wrote eyeLookDown, the
    blink is what the lids close beyond the look: none for the look alone, a shut eye stays shut,
    and a brief look (a blink's sinking iris) takes nothing (:func:`lids_beyond_the_look`)."""
    from solver.landmarks.eyes import EYE_POINTS, eye_aspect_ratio
    from solver.tracking.lids import lid_coefficients, lids_beyond_the_look

    rig = look_rig()
    down = [5, 6]
    k, rest = lid_coefficients(rig, [0, 1] + down)
    look_closure = k[0, 2] / k[0, 0]                       # the look's closure in blink units
    L = rig.neutral
    narrowed = L + rig.deltas[down[0]]
    r = eye_aspect_ratio(L[EYE_POINTS[0], :2])
    assert rest[0] == pytest.approx(r)
    assert k[0, 2] == pytest.approx(eye_aspect_ratio(narrowed[EYE_POINTS[0], :2]) - r)
    assert 0.4 < look_closure < 0.7 and k[0, 3] == pytest.approx(0.0)   # the other eye's look: none
    T = 60
    W = np.zeros((T, rig.n_shapes))
    W[10:40, down] = 1.0                                   # a look down held a second
    W[10:40, :2] = look_closure                            # which the fit read as a blink
    W[45:48, :2] = 1.0                                     # a blink ...
    W[45:48, down] = 0.5                                   # ... whose iris sank for 3 frames
    W[50:55, :2] = 0.3                                     # a third of a blink at rest
    W[56:59, :2], W[56:59, down] = 0.6, 0.5                # a partial blink, its iris sinking
    got = W.copy()
    lids_beyond_the_look(got, got.copy(), rig, brief=16)
    np.testing.assert_allclose(got[10:40, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(got[45:48, :2], 1.0)
    np.testing.assert_allclose(got[50:55, :2], 0.3)
    np.testing.assert_allclose(got[56:59, :2], 0.6)
    np.testing.assert_array_equal(got[:, 2:], W[:, 2:])   # only the blinks change
    partial = W.copy()
    partial[20, :2] = 0.5 * (1 + look_closure)             # half-way shut beyond the look
    lids_beyond_the_look(partial, partial.copy(), rig, brief=16)
    np.testing.assert_allclose(partial[20, :2], 0.5)
    brief_look = W.copy()
    lids_beyond_the_look(brief_look, brief_look.copy(), rig, brief=1)   # no limit: the sinking iris takes a share
    assert brief_look[45, 0] == pytest.approx(1.0) and brief_look[10, 0] == pytest.approx(0.0)
    assert brief_look[57, 0] < 0.5


def test_the_lids_are_read_from_in_front_of_the_face_whichever_way_the_rig_faces():
    """A rig whose rest faces another way (its calibrated head rotation says how) gives the same
    aspect-ratio changes as the upright one."""
    import cv2

    from solver.tracking.lids import lid_coefficients

    rig = look_rig()
    R = cv2.Rodrigues(np.array([0.5, -0.3, 0.2]))[0]          # rig frame → the face's frame
    turned = Rig(rig.neutral @ R, rig.deltas @ R, list(rig.names), landmark_vertices=np.arange(68))
    k0, r0 = lid_coefficients(rig, [0, 1, 5, 6])
    k1, r1 = lid_coefficients(turned, [0, 1, 5, 6], head_rotation=R)    # the face's axes: Rᵀ·e
    np.testing.assert_allclose(k1, k0, rtol=0, atol=1e-6)          # the rig stores float32
    np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-6)
    k2, _ = lid_coefficients(turned, [0, 1, 5, 6])                # read along the wrong axis
    assert not np.allclose(k2, k0, atol=1e-3)



def test_lost_frames_stay_lost_and_the_look_is_held_through_them():
    """Lost frames carry NaN weights; the looks are read from the held weights (the session passes
    :meth:`~solver.result.TakeResult.held_weights`), so the blinks around a gap are those of a take
    without it and the lost frames stay NaN."""
    from solver.tracking.lids import lids_beyond_the_look

    rig = look_rig()
    T = 40
    W = np.zeros((T, rig.n_shapes))
    W[:, [5, 6]], W[:, :2] = 0.5, 0.6
    whole = W.copy()
    lids_beyond_the_look(whole, whole.copy(), rig, brief=16)
    held = W.copy()
    W[18:21] = np.nan                                          # lost
    lids_beyond_the_look(W, held, rig, brief=16)
    assert np.isnan(W[18:21]).all()
    np.testing.assert_allclose(np.delete(W, range(18, 21), axis=0), np.delete(whole, range(18, 21), axis=0))
    assert (whole[:, :2] < 0.6).all()                          # the look did take its share
