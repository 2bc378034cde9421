"""Neutral calibration: the performer's resting face, as this detector sees it, is the rig's neutral.

Why: the solver explains every landmark by the rig's neutral plus weighted shape deltas, so any
constant difference between the detected resting face and the rig's landmark vertices is read as a
held expression. On real footage that difference is large, and it has causes no per-shape offset
fixes: the performer's face is not the rig's (wider eyes, a fuller mouth, a narrower jaw), the
detector's points are not the rig's vertices (MediaPipe's and dlib's lids, brows and mouth corners
sit millimetres from ICT's landmark vertices), and each detector has its own bias on each face.
Measured by ``benchmarks/bench_real.py`` before this stage: true-neutral frames solved with mean
|w| 0.19 over 53 shapes, brows, eyeWide, mouthPucker and cheekPuff at 0.3–0.8.

What (:func:`lifted_residuals`, :func:`neutral_offsets`): on frames at rest, solve the head pose
against the rig's *neutral* (PnP on the inner points 17–67, weights 0) and take every landmark's
residual: what the pose cannot explain is the face's and the detector's own shape. The jaw-line
points are measured against the silhouette vertex the tracker would pick at that pose
(:class:`~solver.tracking.tracker.JawContour`); left out, a jaw narrower than the rig's pulls the
tracker's pose (centimetres of distance and degrees of pitch on the james clip of
``benchmarks/bench_real.py``, in a one-off probe), which the shapes then make up for. Lifted into the head's frame (the pixel offset scaled by the vertex's depth and rotated back by
the pose, so it turns with the head) and averaged robustly (:func:`landmark_modes`), the residual
becomes the tracker's ``landmark_offsets``, added to the neutral position of whichever vertex each
landmark uses. The shape deltas stay the rig's: an expression is read as the change from the
performer's rest. The offsets are used for fitting only; the rig, and everything exported, keeps
its shape.

The head those offsets hold (:func:`rest_head_rotation`): the inner points pose the rest with the
rig's nose and mouth depth, and a performer's differ, so the calibrated model can sit pitched by
degrees against the performer's head (17.9° and 28.2° on the james and astronaut clips of
``benchmarks/bench_real.py`` with their true landmarks, a one-off probe). The shapes are measured in the model's
frame and do not mind; the eyes' gaze is an angle against the head, so it is measured in the head
whose pitch all 68 points pose, and the head angles written out (Live Link, weights CSV) are that
head's.

Which rest (:func:`rest_candidates`; the session decides, :meth:`~solver.session.CaptureSession.steps`):
the frames the user marks (``--neutral-frames``, the panel's Neutral Frames, a manifest's
``neutral_frames``) when there are any. Otherwise each landmark's residual has a *mode* over the
take (a face rests more often than it holds any one expression) — but a take that holds one
expression most of the time (``single_face.mp4`` smiles in 42 of its 72 frames) has its mode on
that expression, and a performer with the rig's own face needs no offsets at all. So candidates are
made — no offsets, the modes over every frame, over the take's first second (takes usually start
at rest) and over each of a few clusters of similar frames — and each is tried on a subsample of
the take; the one whose solve the trained prior finds most plausible, with a small weight on the
landmark residual, wins (``REST_DATA_WEIGHT`` in :mod:`solver.session` says why both), each state
of the face counting once however long it is held (:func:`pick_rest`: a performer who keeps her
eyes shut through most of a take does not rest with them shut). From the
true rest a smile is a common expression; from a smile taken for the rest, the resting frames need
an implausible pucker, wide eyes and frown, which 53 shapes can fit (so the residual alone would
prefer the wrong rest).

Examples
--------
>>> import cv2
>>> import numpy as np
>>> from solver.geometry.camera import Camera
>>> from solver.rig import Rig
>>> rng = np.random.default_rng(0)
>>> rig = Rig(rng.normal(0, 3, (68, 3)), np.zeros((1, 68, 3)), ["jawOpen"],
...           landmark_vertices=np.arange(68))
>>> cam = Camera.guess(640, 480)
>>> rvec, tvec = np.zeros(3), np.array([0.0, 0.0, 60.0])
>>> face = rig.neutral.astype(float)
>>> face[48:68, 0] *= 1.1                  # the performer's mouth is 10 % wider than the rig's
>>> pts = cv2.projectPoints(face, rvec, tvec, cam.K, None)[0].reshape(1, 68, 2)
>>> off = neutral_offsets(rig, cam, pts, rvec[None], tvec[None], jaw_mode="fixed")
>>> moved = rig.neutral + off                # the calibrated neutral explains the frame exactly
>>> ok, r, t = cv2.solvePnP(moved, pts[0], cam.K, None)
>>> float(np.abs(cv2.projectPoints(moved, r, t, cam.K, None)[0].reshape(68, 2) - pts[0]).max()) < 0.01
True
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import FacecapError
from ..geometry.camera import Camera
from ..geometry.rotations import rotation_matrix
from ..rig import Rig

#: iBUG landmarks that set the rest frames' pose: all but the jaw line 0–16 (silhouette points,
#: which slide with the pose).
INNER_LANDMARKS = np.arange(17, 68)
#: :func:`landmark_modes`' kernel bandwidth as a multiple of each landmark's robust spread:
#: ``benchmarks/bench_real.py``, 0.5 and 1 within a few % of each other on every score, 0.5 a
#: little better.
MODE_BANDWIDTH = 0.5
#: :func:`rest_candidates`: the take's first this-many seconds make one candidate.
FIRST_SECONDS = 1.0
#: :func:`rest_candidates`: up to this many k-means clusters of similar frames (:func:`face_states`).
CLUSTERS = 4
#: :func:`state_weights`: a state held in this fraction of the frames is held long enough to be a
#: rest, and counts as much as any longer one (the true rests of the shared clips hold 15 % of the
#: frames or more).
MIN_CLUSTER_FRACTION = 0.15
#: :func:`rest_candidates`: each cluster of at least this fraction of the frames (and 5 frames) is a
#: candidate rest. Not fewer frames: a rest is a state the face returns to, not a few frames in
#: passing (on ``face_noface.mov`` with dlib a 5-frame cluster of a smile starting, with a low
#: residual, once beat the true rest). Not 15 %: a take that opens with an expression held for 2 s
#: (a one-off probe: ``single_face.mp4``'s landmarks with its smile or its smiling blink held
#: before its first frame, as ``tests/solver/fitting/test_neutral.py`` does) has its first second
#: in that expression and its own rest in 12–14 % of the frames, which was then no candidate: the
#: rig's neutral (mean |w| 0.101 on the clip's first 16 frames, its held smile 0.66) or the clip's
#: smile (0.238, the held smile 0.01) was taken; with 8 % (and :data:`BRIEF_REST_MARGIN`),
#: 0.030–0.041 and 0.92–0.99 with MediaPipe and dlib, and every rest of the shared videos and of
#: ``benchmarks/bench_real.py`` as before.
MIN_CANDIDATE_FRACTION = 0.08
#: :func:`pick_rest`: a rest in a state held briefly (under :data:`MIN_CLUSTER_FRACTION` of the
#: trial frames) wins only when the take solves clearly better from it, at most this fraction of
#: the best rest's cost in a state held long. The held-expression probes above: 0.26–0.54 (the
#: clip's own rest, 12–14 % of the frames); ``benchmarks/bench_real.py``: a passing 13 % cluster at
#: 0.99 on james_3d (MediaPipe) and above 0.8 on breakingbad (dlib), taken for the rest there with
#: 8 % and no margin (the jaw then read 0.05 and 0.21).
BRIEF_REST_MARGIN = 0.8
#: :func:`rest_candidates`: a candidate whose frames hold the narrower eye below this fraction of the
#: take's open eyes (:func:`eye_opening`) also comes with its eyes open (the mode over the same
#: frames' open-eyed ones). Why: the states are clusters of the 51 inner points, and the eyes' 12
#: barely tell a look down from a rest; a take that opened with narrowed lids (a one-off probe:
#: ``single_face.mp4``'s resting frame with its lid points squeezed to 0.5 of their opening, held 2
#: or 4 s before the clip) had that look taken for the rest, and the clip's own open eyes read
#: eyeWide 0.98 on its resting frames (mean |w| 0.077–0.082, both detectors); with the open-eyed
#: candidates eyeWide 0.03 / 0.15 and 0.016–0.018. A blink's or a smile's frames are a few in a
#: candidate; a state held narrowed is most of its frames.
NARROWED_REST = 0.8
#: :func:`rest_candidates`' name of the candidate with no offsets.
NO_OFFSETS = "the rig's neutral"
#: :func:`rest_frames`: the fraction of the take's frames nearest the chosen rest taken as at rest
#: (for :func:`rest_head_rotation`): ``benchmarks/bench_real.py``'s MediaPipe figures are the same
#: to three decimals with 0.1, 0.25, 0.5 and 1 (a one-off sweep), so a quarter is not tuned.
REST_FRACTION = 0.25


def lifted_residuals(rig: Rig, camera: Camera, landmarks: np.ndarray, rvecs: np.ndarray,
                     tvecs: np.ndarray, jaw_mode: str = "contour") -> tuple[np.ndarray, np.ndarray]:
    """Each frame's residual of every landmark against the rig's neutral, lifted into the head's
    frame: (F', 68, 3) rig units, and the positions (F',) of the frames it was measured on.

    Parameters
    ----------
    rig : Rig
        The rig being solved (its neutral and landmark vertices).
    camera : Camera
        The take's intrinsics (points are undistorted with it).
    landmarks : ndarray, shape (F, 68, 2)
        Detected landmarks, pixels.
    rvecs, tvecs : ndarray, shape (F, 3)
        Their solved head poses, the start of each frame's neutral-only pose.
    jaw_mode : str
        The tracker's jaw mode: with "contour" the jaw-line points are measured against the
        silhouette vertex the tracker picks at that pose (:class:`~solver.tracking.tracker.JawContour`).
    """
    from ..tracking.tracker import JAW_LANDMARKS, JawContour

    contour = JawContour.from_rig(rig) if jaw_mode == "contour" else None
    vertices = np.asarray(rig.landmark_vertices).copy()
    lifted, used = [], []
    for k, seen, pose in _inner_poses(rig, camera, landmarks, rvecs, tvecs):
        if contour is not None:   # the jaw points' vertices at this pose, as the tracker picks them
            vertices[JAW_LANDMARKS] = contour.select(rig, np.zeros(rig.n_shapes), pose.rvec, pose.tvec, camera.K)
        model = rig.neutral[vertices].astype(np.float64)
        R = rotation_matrix(pose.rvec)
        cam = model @ R.T + np.asarray(pose.tvec, np.float64).reshape(1, 3)
        if not (cam[:, 2] > 0).all():
            continue
        uv = cam @ camera.K.T
        resid = seen - uv[:, :2] / uv[:, 2:]
        shift = np.c_[resid[:, 0] * cam[:, 2] / camera.K[0, 0], resid[:, 1] * cam[:, 2] / camera.K[1, 1],
                      np.zeros(68)]
        lifted.append(shift @ R)           # Rᵀ·shift per row: into the head's frame
        used.append(k)
    return (np.array(lifted).reshape(-1, 68, 3), np.array(used, np.int64))


def neutral_offsets(rig: Rig, camera: Camera, landmarks: np.ndarray, rvecs: np.ndarray,
                    tvecs: np.ndarray, jaw_mode: str = "contour") -> np.ndarray:
    """(68, 3) offsets of the landmarks' neutral positions (rig frame, rig units) that make the
    rig's neutral match the resting face shown in ``landmarks`` (frames at rest; arguments as in
    :func:`lifted_residuals`): the :func:`landmark_modes` of their lifted residuals. The tracker
    adds them to whichever vertex each landmark uses (``FaceTracker(landmark_offsets=…)``)."""
    samples, _ = lifted_residuals(rig, camera, landmarks, rvecs, tvecs, jaw_mode)
    if not len(samples):
        raise FacecapError("neutral calibration needs at least one frame at rest with a tracked face")
    return landmark_modes(samples)


def rest_head_rotation(rig: Rig, camera: Camera, landmarks: np.ndarray, rvecs: np.ndarray,
                       tvecs: np.ndarray) -> np.ndarray:
    """(3, 3) rotation ``M`` from the calibrated model's frame into the performer's head frame: a
    pitch (about the rig's x axis), from frames at rest (arguments as in :func:`lifted_residuals`).

    Why: the calibrated neutral is posed on the inner points (:func:`lifted_residuals`), whose pitch
    rests on the nose's few centimetres of depth; a performer whose nose or mouth sits a few
    millimetres from the rig's gets a rest pose pitched by degrees, and the offsets lock that pitch
    into every frame's pose. The face's shapes do not mind (the offsets are measured in that
    frame), but the eyes do: their gaze is an angle against the head, so a pitched head reads as
    eyes looking up or down (a one-off probe on ``benchmarks/bench_real.py``'s clips with their true
    landmarks: inner-point rests pitched 17.9° on james and 28.2° on the astronaut, all 68 points
    within 3° on both; the benchmark printed eyeLookUp 0.42 and 0.58 on their neutral frames). The
    jaw line and chin, far below the eyes, fix the pitch the inner points leave loose. Only the pitch is
    taken from them (the median over the frames of ``R_all68ᵀ · R_inner``'s rotation about x):
    yaw and roll are held well by the inner points' width, and the jaw line of a turned head is a
    silhouette the fixed vertices miss (with the whole rotation, ``benchmarks/bench_gaze_clips.py``'s
    breakingbad head, turned ~40°, lost 5° of yaw with dlib). The tracker's pose ``R`` then has the
    head at ``R · Mᵀ``; the gaze turns its directions by ``M`` (:func:`solver.tracking.gaze.raw_gaze`).
    The identity when no frame could be posed.

    Measured (``benchmarks/bench_real.py``, all faces, MediaPipe): neutral-frame mean |w| 0.046 →
    0.036, false-activation mean 0.072 → 0.062; ``benchmarks/bench_gaze_clips.py``: the eyes at the
    lens read −17.6° / −11.8° of pitch on the astronaut / james clips, now −2.3° / −2.9°; the
    gaze signs stay 12/12 per detector and ``benchmarks/bench_actor.py`` is unchanged (no gaze)."""
    from ..tracking.pose import solve_pnp

    model = rig.neutral[np.asarray(rig.landmark_vertices)].astype(np.float64)
    pitches = []
    for _, seen, inner in _inner_poses(rig, camera, landmarks, rvecs, tvecs):
        whole = solve_pnp(model, seen, camera, inner.rvec, inner.tvec, ransac=False, dist=np.zeros(5))
        if whole is None or not whole.ok or not np.isfinite(whole.rvec).all():
            continue
        M = rotation_matrix(whole.rvec).T @ rotation_matrix(inner.rvec)
        pitches.append(np.arctan2(M[2, 1], M[1, 1]))
    if not pitches:
        return np.eye(3)
    return rotation_matrix([float(np.median(pitches)), 0.0, 0.0])


def landmark_modes(samples: np.ndarray, bandwidth: float = MODE_BANDWIDTH, iterations: int = 20) -> np.ndarray:
    """(68, 3) the densest position of each landmark's (F, 68, 3) samples: mean shift with a
    Gaussian kernel, started at the median, bandwidth ``bandwidth`` × the samples' robust spread
    (1.4826 × the median distance to the median; at least 1e-6). Hand-written: SciPy has no mean
    shift, and scikit-learn's clusters one point cloud per call (68 here; this is 20 NumPy steps)."""
    m = np.median(samples, axis=0)                                   # (68, 3)
    spread = np.median(np.linalg.norm(samples - m, axis=2), axis=0)  # (68,)
    h = np.maximum(bandwidth * 1.4826 * spread, 1e-6)
    for _ in range(iterations):
        k = np.exp(-0.5 * ((samples - m) ** 2).sum(-1) / h ** 2)   # (F, 68)
        m = (k[..., None] * samples).sum(0) / np.maximum(k.sum(0), 1e-300)[:, None]
    return m


def farthest_points(X: np.ndarray, k: int) -> np.ndarray:
    """(k, D) rows of ``X`` spread by farthest-point sampling from the row nearest the median: a
    k-means start with no random numbers, so the clusters (and the rest chosen from them) do not
    change with a NumPy or SciPy release's random streams."""
    chosen = [int(np.argmin(((X - np.median(X, axis=0)) ** 2).sum(1)))]
    d = ((X - X[chosen[0]]) ** 2).sum(1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, ((X - X[chosen[-1]]) ** 2).sum(1))
    return X[chosen].copy()


def face_states(samples: np.ndarray) -> np.ndarray | None:
    """(F,) which of up to :data:`CLUSTERS` states of the face each of a take's
    :func:`lifted_residuals` ``samples`` (F, 68, 3) is in: k-means over the inner landmarks (SciPy's
    ``kmeans2``, started at :func:`farthest_points`); None when the take has too few frames for two
    states (fewer than 10)."""
    from scipy.cluster.vq import kmeans2

    k = min(CLUSTERS, len(samples) // 5)
    if k < 2:
        return None
    X = samples[:, INNER_LANDMARKS].reshape(len(samples), -1)
    with warnings.catch_warnings():   # an empty cluster is no candidate, not a user's concern
        warnings.filterwarnings("ignore", "One of the clusters is empty", UserWarning)
        _, label = kmeans2(X, farthest_points(X, k), minit="matrix")
    return np.asarray(label, int)


def state_weights(states: np.ndarray) -> np.ndarray:
    """(F,) each frame's weight (summing to 1) when every state of the face a take holds long
    enough to be its rest (:data:`MIN_CLUSTER_FRACTION` of the frames) counts as much as any other,
    however long it is held, and a shorter state by its frames.

    Of 20 frames, a state held in 14 and one held in 4 count alike (3 frames' worth: 15 % of
    20), a state of 2 frames by its 2:

    >>> w = state_weights(np.array([0] * 14 + [1] * 4 + [2] * 2))
    >>> [round(float(w[states].sum()), 3) for states in (slice(0, 14), slice(14, 18), slice(18, 20))]
    [0.375, 0.375, 0.25]
    """
    states = np.asarray(states)
    _, inverse, counts = np.unique(states, return_inverse=True, return_counts=True)
    n = counts[inverse].astype(np.float64)
    w = np.minimum(n, max(1.0, MIN_CLUSTER_FRACTION * len(states))) / n
    return w / w.sum()


def nearest_state(samples: np.ndarray, states: np.ndarray, offsets: np.ndarray) -> int:
    """The state of :func:`face_states` whose mean inner landmarks lie nearest a rest's ``offsets``."""
    X = samples[:, INNER_LANDMARKS].reshape(len(samples), -1)
    found = np.unique(states)
    centres = np.array([X[states == c].mean(axis=0) for c in found])
    return int(found[np.argmin(((centres - offsets[INNER_LANDMARKS].ravel()) ** 2).sum(axis=1))])


def pick_rest(costs: dict[str, np.ndarray], trial_states: dict[str, np.ndarray],
              rest_states: dict[str, int]) -> str:
    """The candidate rest whose trial solves best: name → per-frame ``costs`` of its trial, the
    face's state of each of those frames (``trial_states``) and the state the rest lies in
    (``rest_states``). Which state is the rest is decided with each state weighted by
    :func:`state_weights`; then, of the candidates in that state, the one with the least mean
    cost over the frames wins. A rest in a state held briefly must win clearly
    (:data:`BRIEF_REST_MARGIN`).

    Why both: a mean over frames lets a state held through most of the take win by its count — a
    one-off probe, ``single_face.mp4``'s real blink held shut for 4 s: the shut eyes became the
    rest, eyeBlink 0.00 on them and eyeWide 1.0 / mouthFrown 0.93 on the open face; its strongest
    smile (frame 67) held for 4 s: mouthSmile 0.00, mouthFrown 0.93 at rest. The tests in
    ``tests/solver/fitting/test_neutral.py`` hold the shut eyes and the widest mouth.
    Weighting the states alone decides that, but among candidates of one state (the modes over
    every frame and over the first second, both near a true rest) it picked the worse one on
    ``benchmarks/bench_real.py`` (true landmarks, james: neutral mean |w| 0.001 → 0.037).

    A take rests in 4 frames and holds an expression in 16. From the rest, the expression costs 2
    a frame; from the held expression taken for the rest, the resting face costs 5. By the frames
    the held expression would win (a mean cost of 1.0 against 1.6):

    >>> states = np.array([0] * 4 + [1] * 16)
    >>> costs = {"rest": np.r_[[0.0] * 4, [2.0] * 16], "held": np.r_[[5.0] * 4, [0.0] * 16]}
    >>> pick_rest(costs, {"rest": states, "held": states}, {"rest": 0, "held": 1})
    'rest'

    A state held in 2 frames of 20 is brief: its rest must win by :data:`BRIEF_REST_MARGIN`.
    Narrowly (2.58 against 2.66 from the long state's rest, states weighted) it does not;
    clearly (1.74) it does:

    >>> states = np.array([0] * 2 + [1] * 18)
    >>> costs = {"brief": np.r_[[0.0] * 2, [4.3] * 18], "long": np.r_[[2.9] * 2, [2.5] * 18]}
    >>> pick_rest(costs, {n: states for n in costs}, {"brief": 0, "long": 1})
    'long'
    >>> costs["brief"] = np.r_[[0.0] * 2, [2.9] * 18]
    >>> pick_rest(costs, {n: states for n in costs}, {"brief": 0, "long": 1})
    'brief'
    """
    def by_state(name: str) -> float:
        w = state_weights(trial_states[name])
        return float((w * costs[name]).sum())

    def brief(name: str) -> bool:     # its state is held in fewer trial frames than a rest is
        states = trial_states[name]
        return bool(np.mean(states == rest_states[name]) < MIN_CLUSTER_FRACTION) if len(states) else False

    winner = min(costs, key=by_state)
    held = [n for n in costs if not brief(n)]
    if brief(winner) and held:
        rival = min(held, key=by_state)
        if by_state(winner) > BRIEF_REST_MARGIN * by_state(rival):
            winner = rival
    same = [n for n in costs if rest_states[n] == rest_states[winner]]
    return min(same, key=lambda n: float(np.mean(costs[n])))


def eye_opening(landmarks: np.ndarray | None, lost: np.ndarray) -> np.ndarray | None:
    """(T,) how open the narrower eye of each frame is against the take's open eyes: its aspect
    ratio over the 75th percentile of the take's (NaN on lost frames; None without landmarks)."""
    from ..tracking.gaze import narrower_eye

    narrower = narrower_eye(landmarks, lost)
    return None if narrower is None else narrower / np.nanpercentile(narrower, 75)


def rest_candidates(samples: np.ndarray, times: np.ndarray, states: np.ndarray | None = None,
                    opening: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Candidate rests, name → (68, 3) offsets, from a take's :func:`lifted_residuals` ``samples``
    (F, 68, 3) at ``times`` (F,): no offsets (the rig's own neutral: a performer with the rig's face,
    or a take that never rests), the :func:`landmark_modes` over every frame, over the first
    :data:`FIRST_SECONDS` and over each of the take's :func:`face_states` (given as ``states``, or
    found) that holds enough frames. With each sample's ``opening`` (F,) (:func:`eye_opening`), a
    candidate whose frames hold the eyes narrowed also comes with its eyes open
    (:data:`NARROWED_REST`)."""
    out = {NO_OFFSETS: np.zeros((68, 3))}

    def add(name: str, frames: np.ndarray) -> None:
        out[name] = landmark_modes(samples[frames])
        if opening is None or not np.isfinite(opening[frames]).any():
            return
        if np.nanmedian(opening[frames]) < NARROWED_REST:
            open_eyed = frames & (opening >= NARROWED_REST)
            if open_eyed.sum() >= 5:
                out[f"{name}, eyes open"] = landmark_modes(samples[open_eyed])

    add("every frame", np.ones(len(samples), bool))
    t = np.asarray(times, np.float64)
    first = t <= t.min() + FIRST_SECONDS
    if first.sum() >= 3:
        add("first second", first)
    label = face_states(samples) if states is None else states
    if label is not None:
        for c in range(min(CLUSTERS, len(samples) // 5)):
            n = int((label == c).sum())
            if n >= max(5, MIN_CANDIDATE_FRACTION * len(samples)):
                add(f"cluster {c + 1} ({n} frames)", label == c)
    return out


def rest_frames(samples: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Positions into ``samples`` (F, 68, 3) of the frames nearest the rest ``offsets`` (68, 3) on
    the inner landmarks: the nearest :data:`REST_FRACTION` of them, at least 3 (all when fewer)."""
    d = np.linalg.norm((samples - offsets)[:, INNER_LANDMARKS], axis=2).mean(axis=1)
    n = min(len(d), max(3, round(REST_FRACTION * len(d))))
    return np.sort(np.argsort(d, kind="stable")[:n])


def _inner_poses(rig: Rig, camera: Camera, landmarks: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray):
    """``(frame position, undistorted landmarks (68, 2), pose)`` of each frame whose rig neutral
    could be posed from the inner points alone (the silhouette slides), started at its solved pose."""
    from ..tracking.pose import solve_pnp

    pts = np.asarray(landmarks, np.float64).reshape(-1, 68, 2)
    model = rig.neutral[np.asarray(rig.landmark_vertices)[INNER_LANDMARKS]].astype(np.float64)
    for k in range(len(pts)):
        seen = camera.undistort_points(pts[k])
        if not np.isfinite(seen).all() or not np.isfinite(rvecs[k]).all():
            continue
        pose = solve_pnp(model, seen[INNER_LANDMARKS], camera, np.asarray(rvecs[k], np.float64),
                         np.asarray(tvecs[k], np.float64), ransac=False, dist=np.zeros(5))
        if pose is not None and pose.ok and np.isfinite(pose.rvec).all():
            yield k, seen, pose
