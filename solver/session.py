"""The one capture session: a take (video or landmark track) in, per-frame weights, pose and quality out.

Every entry point runs a take through here — ``python -m solver solve``, the Blender operators,
the headless batch and the closed-loop bench — and only maps its own interface onto
:class:`~solver.settings.CaptureSettings` (through :mod:`solver.options`)::

    take = TakeSource.from_track(read_landmarks("take.csv"))        # or TakeSource.from_video(...)
    camera = resolve_camera("cam.json", take.image_size)             # or None: guessed
    prior = build_prior(rig, "prior.npz", settings)
    result = CaptureSession(rig, camera, prior, settings).run(take, on_progress=print)
    result.write_weights_csv("weights.csv")

The take's inputs are in :mod:`solver.take` (:class:`~solver.take.TakeSource`,
:func:`~solver.take.resolve_camera`, :func:`~solver.take.build_prior`), the result in
:mod:`solver.result` (:class:`~solver.result.TakeResult`).

Long work is a *step generator* (:mod:`solver.progress`): :meth:`CaptureSession.steps` yields
:class:`~solver.progress.Progress` every ``chunk`` frames and returns the ``TakeResult``, so Blender
can run it in one go (``execute``, background mode) or a few steps per timer tick (a modal operator
with a progress bar and Esc). Nothing is written anywhere until the generator has finished, so
closing it half-way (cancel) leaves no trace. :func:`~solver.progress.run_steps` drives one to the end.
"""

from __future__ import annotations

import dataclasses
import time as _time
from typing import Callable, Generator, Iterator

import numpy as np

from .errors import FacecapError, InputFileError
from .geometry.camera import Camera
from .progress import Cancelled, Progress, run_steps, threaded_steps
from .result import TakeResult, _Collector, take_warnings
from .rig import Rig
from .settings import CaptureSettings
from .take import TakeSource

#: Neutral calibration without marked frames tries each candidate rest on at most this many frames
#: of the take (evenly spread; ~0.2 s of solving each).
REST_TRIAL_FRAMES = 100
#: :meth:`CaptureSession._choose_rest` scores a candidate rest by its trial's mean prior energy per
#: landmark plus this × its mean squared reprojection error (px²). The energy tells the true rest
#: of a take that smiles most of the time (``single_face.mp4``: the true rest has the lower energy,
#: the smile taken as rest the lower residual — seen in a one-off probe of the candidates, and
#: checked by the hand labels of ``benchmarks/check_labels.py``); the residual tells a face
#: that needs no calibration (a performer with the rig's face, expressing throughout: its own
#: neutral fits to < 1 px, any found rest leaves 3 px that no weight can explain). 0.25 keeps both.
REST_DATA_WEIGHT = 0.25


class CaptureSession:
    """Runs takes on one rig with one camera, prior and settings.

    Parameters
    ----------
    rig : Rig
        The face rig, with its 68 landmark vertices.
    camera : Camera
        Intrinsics of the take's images (see :func:`resolve_camera`).
    prior : prior term or None
        See :func:`build_prior` (any object with ``value_grad_hess``; see :mod:`solver.fitting.fit`).
    settings : CaptureSettings, optional
        Every knob; the frame rate is taken from each take when it knows one.

    Examples
    --------
    >>> from solver.rig import Rig
    >>> rng = np.random.default_rng(0)
    >>> rig = Rig(rng.normal(0, 5, (80, 3)), rng.normal(0, 0.5, (1, 80, 3)), ["jawOpen"],
    ...           landmark_vertices=np.arange(68))
    >>> take = TakeSource.from_arrays(np.full((3, 68, 2), np.nan), np.arange(3) / 30)
    >>> result = CaptureSession(rig, Camera.guess(640, 480)).run(take)
    >>> result.n_frames, result.n_lost
    (3, 3)
    """

    def __init__(self, rig: Rig, camera: Camera, prior=None, settings: CaptureSettings | None = None) -> None:
        from .validate import check_rig_for_solving

        if settings is not None and not isinstance(settings, CaptureSettings):
            raise TypeError(f"CaptureSession takes CaptureSettings, not {type(settings).__name__} "
                            "(CaptureSettings(**dataclasses.asdict(tracker_settings)) converts one)")
        check_rig_for_solving(rig)
        self.rig, self.camera, self.prior = rig, camera, prior
        self.settings = settings if settings is not None else CaptureSettings()

    def settings_for(self, take: TakeSource) -> CaptureSettings:
        """The settings with the take's frame rate (when it has one)."""
        if take.fps and take.fps > 0:
            return dataclasses.replace(self.settings, fps=float(take.fps))
        return self.settings

    def steps(self, take: TakeSource, chunk: int = 1) -> Generator[Progress, None, TakeResult]:
        """Track and fit every frame of ``take``; yields :class:`Progress` every ``chunk`` frames.

        With ``settings.actor_calibration`` "take" the landmarks of every frame are gathered first
        (detected, for a video), the actor is fitted on them and the take is solved with it; with
        "online" the actor is learnt during the first ``actor_seconds`` and those frames are
        solved again with it. The actor rig ends up in ``TakeResult.actor_rig``. With
        ``settings.frame_start``/``frame_end`` only those video frames are read and solved (at
        their true times), by every entry point alike.
        """
        settings = self.settings_for(take)
        check_rest_take(take, settings)
        take = take.restricted(settings.frame_start, settings.frame_end)
        neutral = settings.calibrates_rest
        whole = settings.smoothing == "fixed-interval" and (settings.smooth_landmarks or settings.smooth_pose)
        if whole or settings.actor_calibration == "take" or neutral:
            # a whole take: gathered, with fixed-interval smoothing its landmarks smoothed both ways
            # (zero lag); the tracker then runs without its causal filters and the pose is smoothed
            # both ways afterwards (_solve)
            frames = yield from self._gather(take, settings, chunk, "landmarks")
            screened = iter(frames)
        else:
            screened = self._screened(take)     # online: frame by frame as they come
        if settings.actor_calibration == "take":
            # the fit runs in a worker thread so that progress (and cancel) go on meanwhile
            actor, report, warning = yield from threaded_steps(
                lambda progress: self._fit_actor(frames, tracker_settings(settings), progress,
                                                 take.neutral_frames), "calibrating the actor")
            result = yield from self._solve_take(frames, actor, settings, take, chunk, neutral)
            result.actor_rig, result.actor_report = (actor, report) if report is not None else (None, None)
            result.warnings += [warning] if warning else []
            return self._gaze(result, take, settings)
        if neutral:
            result = yield from self._solve_take(frames, self.rig, settings, take, chunk, neutral)
            return self._gaze(result, take, settings)
        if settings.actor_calibration == "online":
            from .actor.calibration import OnlineActorCalibration

            tracker = OnlineActorCalibration(self.rig, self.camera, self.prior, tracker_settings(settings),
                                             calibration_seconds=settings.actor_seconds)
        else:
            tracker = self._tracker(self.rig, settings)
        result = yield from self._solve(screened, take.total, tracker, settings, take.label, chunk)
        return self._gaze(result, take, settings)

    def _solve_take(self, frames: list, rig: Rig, settings: CaptureSettings, take: TakeSource, chunk: int,
                    neutral: bool) -> Generator[Progress, None, TakeResult]:
        """Solve gathered ``frames`` with ``rig``; with ``neutral``, calibrate to the performer's rest
        first (:mod:`solver.fitting.neutral`): a first solve gives each frame's pose, the rest is
        the marked neutral frames, the best of :func:`~solver.fitting.neutral.rest_candidates`
        (:meth:`_choose_rest`) or the rest of ``take.rest_take`` (:meth:`_rest_from_take`), and the
        take is solved again with the tracker's landmark offsets, the lids' term and the detector's
        own scores of the shapes 68 points barely see (:mod:`solver.tracking.network`; measured
        from the take's level, so only here)."""
        first = yield from self._solve(iter(frames), len(frames), self._tracker(rig, settings), settings,
                                       take.label, chunk, "neutral calibration: frame" if neutral else "frame")
        if not neutral:
            return first
        from .prior.terms import prior_at_rest
        from .tracking.lids import closed_levels
        from .tracking.network import network_targets

        t0 = _time.perf_counter()
        prior = prior_at_rest(self.prior)    # weights are now measured from the performer's rest
        measured = network_targets(take.scores, rig.names) if settings.uses_network_scores else None
        open_level = rest_take_frames = None
        if take.rest_take is not None:
            rest_seconds = _time.perf_counter()
            offsets, chosen, head, open_level, rest_take_frames = yield from self._rest_from_take(
                take.rest_take, rig, settings, chunk, prior)
            t0 += _time.perf_counter() - rest_seconds    # the rest take's solve is not this take's
            rest = np.zeros(first.n_frames, bool)
            closed = closed_levels(first.landmarks, first.lost, first.times, open_level=open_level)
        else:
            closed = closed_levels(first.landmarks, first.lost, first.times)   # how far this detector shuts these eyes
            found = self._rest_in(frames, rig, settings, take.label, take.neutral_frames, first, prior, closed)
            if found is None:
                return first           # too little tracked to calibrate on
            offsets, chosen, rest, head = found
            if rest.any():   # a blink is a drop from the rest's eyes, not the take's median (eyes shut for most of it)
                closed = closed_levels(first.landmarks, first.lost, first.times, rest)
        seconds = _time.perf_counter() - t0 + first.solve_seconds
        final = yield from self._solve(iter(frames), len(frames),
                                       self._tracker(rig, settings, offsets, prior, closed),
                                       settings, take.label, chunk, measured=measured)
        final.solve_seconds += seconds
        final.neutral_offsets, final.neutral_source, final.head_rotation = offsets, chosen, head
        final.rest_frames, final.rest_open_level = first.frames[rest], open_level
        final.rest_take_frames = rest_take_frames
        return final

    def _rest_in(self, frames: list, rig: Rig, settings: CaptureSettings, label: str, neutral_frames,
                 first: TakeResult, prior, closed) -> tuple | None:
        """The rest of gathered ``frames`` from their ``first`` solve: ``(offsets (68, 3), where it
        came from, (T,) mask of its frames, head rotation (3, 3))`` from the ``neutral_frames``
        marked, else found (:meth:`_choose_rest`); None with under three tracked frames."""
        from .fitting.neutral import neutral_offsets, rest_head_rotation

        tracked = ~first.lost
        if neutral_frames is not None:
            rest = tracked & np.isin(first.frames, list(neutral_frames))
            if not rest.any():
                shown = ", ".join(map(str, list(neutral_frames)[:5]))
                raise FacecapError(f"{label}: none of the frames marked neutral ({shown}) has a tracked "
                                   "face; mark frames of the take where the face is found and at rest")
            offsets, chosen = neutral_offsets(rig, self.camera, first.landmarks[rest], first.rvecs[rest],
                                              first.tvecs[rest], settings.jaw_mode), "marked frames"
        elif tracked.sum() >= 3:
            offsets, chosen, rest = self._choose_rest(frames, rig, settings, first, prior, closed)
        else:
            return None
        head = rest_head_rotation(rig, self.camera, first.landmarks[rest], first.rvecs[rest], first.tvecs[rest])
        return offsets, chosen, rest, head

    def _rest_from_take(self, rest_take: TakeSource, rig: Rig, settings: CaptureSettings, chunk: int,
                        prior) -> Generator[Progress, None, tuple]:
        """The rest of ``rest_take`` (another take of the performer, :attr:`TakeSource.rest_take`),
        found as in a take of its own (:meth:`_rest_in`, in its camera and at its frame rate):
        ``(offsets, where it came from, head rotation, (2,) each eye's open aspect ratio there, its
        frame numbers at rest)``.
        The offsets are in the rig's frame and units, so the camera's distance and the head's turn
        may differ between the takes; the detector and the performer must not."""
        from .tracking.gaze import eye_openness, open_levels
        from .tracking.lids import closed_levels

        sub = CaptureSession(rig, self._camera_for(rest_take), self.prior, settings)
        rest_settings = sub.settings_for(rest_take)
        frames = yield from sub._gather(rest_take, rest_settings, chunk, "rest take: landmarks")
        first = yield from sub._solve(iter(frames), len(frames), sub._tracker(rig, rest_settings), rest_settings,
                                      rest_take.label, chunk, "rest take: frame")
        closed = closed_levels(first.landmarks, first.lost, first.times)
        found = sub._rest_in(frames, rig, rest_settings, rest_take.label, rest_take.neutral_frames, first,
                             prior, closed)
        if found is None:
            raise FacecapError(f"{rest_take.label}: the rest take has a face in {int((~first.lost).sum())} of "
                               f"its {first.n_frames} frames, too few to find a rest in; record a few seconds "
                               "of the performer's face at rest")
        offsets, chosen, rest, head = found
        ear = eye_openness(first.landmarks, first.lost)
        open_level = None if ear is None else open_levels(ear, rest)   # all of it when no frame was at rest
        return offsets, f"the rest take {rest_take.label} ({chosen})", head, open_level, first.frames[rest]

    def _camera_for(self, take: TakeSource) -> Camera:
        """The session's camera for another take's images (rescaled to their resolution)."""
        from .validate import check_camera_for_image

        size = take.image_size
        try:
            return check_camera_for_image(self.camera, size, "camera")
        except InputFileError:
            raise FacecapError(f"{take.label}: its images are {size[0]}x{size[1]}, the take's "
                               f"{self.camera.width}x{self.camera.height} (another aspect ratio); record the "
                               "rest take with the take's camera") from None

    def _gather(self, take: TakeSource, settings: CaptureSettings, chunk: int,
                what: str) -> Generator[Progress, None, list]:
        """Every screened frame of ``take`` in a list, its landmarks smoothed both ways with
        fixed-interval smoothing (as :meth:`steps` does for a whole take)."""
        gathered = []
        for i, row in enumerate(self._screened(take)):
            gathered.append(row)
            if (i + 1) % chunk == 0:
                yield Progress(i + 1, max(take.total, i + 1), f"{what}: frame {row[0]}")
        if settings.smoothing == "fixed-interval" and settings.smooth_landmarks:
            gathered = list(smooth_take_landmarks(gathered, settings))
        return gathered

    def _choose_rest(self, frames: list, rig: Rig, settings: CaptureSettings, first: TakeResult,
                     prior, lid_closed=None) -> tuple[np.ndarray, str, np.ndarray]:
        """The take's rest when none is marked: of :func:`~solver.fitting.neutral.rest_candidates`,
        the one under which a subsample of the take (≤ :data:`REST_TRIAL_FRAMES` frames) solves best:
        least prior energy + :data:`REST_DATA_WEIGHT` × squared reprojection error (without a prior,
        the residual alone), each trial with the lids' term; the state of the face that is the rest
        is chosen with every state counting once, then the candidate within it by the mean over
        frames (:func:`~solver.fitting.neutral.pick_rest`). Not with the detector's
        scores (:mod:`solver.tracking.network`): their energy in the score flipped
        ``single_face.mp4``'s rest to its smile (dlib, ridge prior: smile 0.98 → 0.06, pucker and
        frown 1.0). Returns the offsets, the candidate's name and a (T,) mask of the frames at that
        rest (:func:`rest_frames`; none for the rig's own neutral)."""
        from .fitting.neutral import (
            NO_OFFSETS,
            eye_opening,
            face_states,
            lifted_residuals,
            nearest_state,
            pick_rest,
            rest_candidates,
            rest_frames,
        )

        rows = np.flatnonzero(~first.lost)
        samples, used = lifted_residuals(rig, self.camera, first.landmarks[rows], first.rvecs[rows],
                                         first.tvecs[rows], settings.jaw_mode)
        if not len(samples):
            return np.zeros((68, 3)), "none (no frame could be measured)", np.zeros(first.n_frames, bool)
        found = face_states(samples)
        opening = eye_opening(first.landmarks, first.lost)
        candidates = rest_candidates(samples, first.times[rows[used]], found,
                                     None if opening is None else opening[rows[used]])
        states = np.zeros(len(samples), int) if found is None else found
        state_of = np.full(len(frames), -1)
        state_of[rows[used]] = states
        trial = np.arange(0, len(frames), max(1, len(frames) // REST_TRIAL_FRAMES))
        costs, trial_states = {}, {}
        for name, offsets in candidates.items():
            tracker = self._tracker(rig, settings, offsets, prior, lid_closed)
            kept, solved = [], []
            for k in trial:
                _, t, pts, reject = frames[k]
                r = tracker.step(pts if reject is None else None, t)
                if not r.lost:
                    kept.append(k)
                    solved.append(r)
            if not solved:
                continue
            energy = np.array([r.prior_energy / 68 if prior is not None else 0.0 for r in solved])
            squared_px = np.array([r.reprojection_error_px ** 2 for r in solved])
            costs[name] = np.nan_to_num(energy) + REST_DATA_WEIGHT * squared_px
            trial_states[name] = state_of[kept]
        if not costs:
            best = "every frame"
        else:
            best = pick_rest(costs, trial_states,
                             {n: nearest_state(samples, states, candidates[n]) for n in costs})
        at_rest = np.zeros(first.n_frames, bool)
        if best != NO_OFFSETS:
            at_rest[rows[used[rest_frames(samples, candidates[best])]]] = True
        return candidates[best], best, at_rest

    def _gaze(self, result: TakeResult, take: TakeSource, settings: CaptureSettings) -> TakeResult:
        """With ``settings.gaze``: the take's gaze and eyeLook shapes from its iris centres
        (:func:`solver.tracking.gaze.apply_gaze`), and then each eye's blink what its lids close
        beyond the look (:func:`solver.tracking.lids.lids_beyond_the_look`); their time counts as
        solve time."""
        if not settings.gaze:
            return result
        from .tracking.gaze import BLINK_MAX_SECONDS, apply_gaze
        from .tracking.lids import lids_beyond_the_look

        t0 = _time.perf_counter()
        rig = result.actor_rig or self.rig
        warning = apply_gaze(result, take.eyes, rig, take.lens_frames)
        if warning is None:        # the gaze was solved and written
            lids_beyond_the_look(result.weights, result.held_weights(), rig, result.neutral_offsets,
                                 round(BLINK_MAX_SECONDS * settings.fps) + 1, result.head_rotation)
        result.solve_seconds += _time.perf_counter() - t0
        if warning and take.eyes is not None:   # a take with no eye data at all says nothing
            result.warnings.append(warning)
        return result

    def _screened(self, take: TakeSource) -> Iterator[tuple[int, float, "np.ndarray | None", str | None]]:
        """The take's frames with the reason each is rejected (None: kept; :mod:`solver.landmarks.screening`)."""
        from .landmarks.screening import LandmarkScreen

        size = take.image_size or ((self.camera.width, self.camera.height)
                                   if self.camera.width > 0 and self.camera.height > 0 else None)
        screen = LandmarkScreen(size)
        for frame, t, pts in take.frames:
            yield frame, t, pts, None if pts is None else screen.check(frame, pts)

    def _tracker(self, rig: Rig, settings: CaptureSettings, landmark_offsets=None, prior=False, lid_closed=None):
        """A tracker on ``rig`` (``prior``: the session's when not given)."""
        from .tracking.tracker import FaceTracker

        return FaceTracker(rig, self.camera, prior=self.prior if prior is False else prior,
                           settings=tracker_settings(settings), landmark_offsets=landmark_offsets,
                           lid_closed=lid_closed)

    def _fit_actor(self, frames: list, settings: CaptureSettings, progress=None, neutral_frames=None):
        """The actor rig from gathered frames, or the rig and a warning when it cannot be fitted;
        ``neutral_frames`` (video frame numbers the user marked) are held at weight 0 by the fit."""
        from .actor.calibration import fit_actor_from_landmarks

        points = np.array([np.full((68, 2), np.nan) if pts is None or reject else pts
                           for _, _, pts, reject in frames]).reshape(-1, 68, 2)
        times = np.array([t for _, t, _, _ in frames], np.float64)
        rows = None
        if neutral_frames is not None:
            rows = np.flatnonzero(np.isin([f for f, _, _, _ in frames], list(neutral_frames))).tolist() or None
        try:
            actor, report = fit_actor_from_landmarks(self.rig, points, self.camera, self.prior, rows,
                                                     settings, times=times, progress=progress)
        except Cancelled:
            raise
        except FacecapError as exc:
            return self.rig, None, f"actor calibration skipped, solved with the rig's own face: {exc}"
        return actor, report, None

    def _solve(self, frames: Iterator, total: int, tracker, settings: CaptureSettings, label: str,
               chunk: int, what: str = "frame", measured: dict | None = None
               ) -> Generator[Progress, None, TakeResult]:
        """The tracker over screened frames, collected into a :class:`TakeResult`; ``measured``:
        frame → the shapes measured on it (:meth:`FaceTracker.step`)."""
        inputs, results, seconds = [], [], 0.0
        from .actor.calibration import OnlineActorCalibration

        online = isinstance(tracker, OnlineActorCalibration)   # learns the actor on the way
        resolved = False
        for i, (frame, t, pts, reject) in enumerate(frames):
            t0 = _time.perf_counter()
            extra = {} if measured is None else {"measured": measured.get(frame)}
            results.append(tracker.step(pts if reject is None else None, t, **extra))
            if online and tracker.calibrated_ and not resolved:
                # the frames solved before the actor was known, again with it
                results[:tracker.n_buffered_] = tracker.resolve_buffer()
                resolved = True
            seconds += _time.perf_counter() - t0
            inputs.append((frame, t, pts, reject))
            if (i + 1) % chunk == 0:
                yield Progress(i + 1, max(total, i + 1), f"{what} {frame}")
        if not inputs:
            if settings.frame_start is not None or settings.frame_end is not None:
                from .take import describe_range

                raise FacecapError(f"{label}: no frame of the take is in the frame range "
                                   f"{describe_range(settings.frame_start, settings.frame_end)}; choose frames "
                                   "the take has (counted from 0, as in the landmark file's frame column)")
            raise InputFileError(f"{label}: the take has no frames to solve (empty video or landmark file)")
        if online and not resolved and tracker.finish():
            results[:tracker.n_buffered_] = tracker.resolve_buffer()
        if settings.smoothing == "fixed-interval" and settings.smooth_pose:
            t0 = _time.perf_counter()
            smooth_take_poses(results, [t for _, t, _, _ in inputs], settings)
            seconds += _time.perf_counter() - t0
        rows = _Collector(self.rig.n_shapes)
        for (frame, t, pts, reject), r in zip(inputs, results):
            rows.add(frame, t, pts, r, reject)
        result = rows.result(self.rig.names, self.camera, seconds, label, settings)
        result.warnings = take_warnings(result)
        if online:
            result.actor_rig, result.actor_report = tracker.actor_rig_, tracker.report_
            result.warnings += [f"{label}: {tracker.error_}; solved with the rig's own face"] if tracker.error_ else []
        return result

    def run(self, take: TakeSource, on_progress: Callable[[Progress], None] | None = None,
            cancel: Callable[[], bool] | None = None, chunk: int = 1) -> TakeResult:
        """Solve the whole take (see :meth:`steps`; ``cancel()`` true stops it: :class:`Cancelled`)."""
        return run_steps(self.steps(take, chunk), on_progress, cancel)


# ------------------------------------------------------------------ whole-take smoothing
def tracker_settings(settings: CaptureSettings) -> CaptureSettings:
    """The settings the per-frame tracker runs with: with fixed-interval smoothing its causal
    landmark and pose filters are off (the session smooths the whole take both ways instead) and so
    is the prior's causal temporal term (it ties each frame to the one before: a lag)."""
    if settings.smoothing != "fixed-interval":
        return settings
    return dataclasses.replace(settings, smooth_landmarks=False, smooth_pose=False, temporal_term=False)


def _segments(observed: np.ndarray, max_gap: int) -> list[slice]:
    """Runs of rows to smooth together: split where more than ``max_gap`` rows in a row are lost
    (the tracker forgets the face there, and it may come back elsewhere)."""
    idx = np.flatnonzero(observed)
    if idx.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.r_[idx[0], idx[cuts + 1]]
    ends = np.r_[idx[cuts], idx[-1]] + 1
    return [slice(int(a), int(b)) for a, b in zip(starts, ends)]


def check_rest_take(take: TakeSource, settings: CaptureSettings) -> None:
    """An error when ``take.rest_take`` cannot be used as asked: neutral calibration is off (or
    online actor calibration learns the face as it goes), or the take also marks neutral frames."""
    if take.rest_take is None:
        return
    if not settings.calibrates_rest:
        why = ("online actor calibration learns the face as it goes" if settings.actor_calibration == "online"
               else "neutral calibration is off")
        raise FacecapError(f"{take.label}: a rest take sets neutral calibration's rest, but {why}; "
                           "drop the rest take, or use neutral calibration auto with actor calibration off or take")
    if take.neutral_frames is not None:
        raise FacecapError(f"{take.label}: neutral frames mark the take's own rest and a rest take gives "
                           "another's; use one of them")


def smooth_take_landmarks(rows: list, settings: CaptureSettings) -> list:
    """The take's kept landmarks smoothed by the fixed-interval (RTS) landmark smoother; lost and
    rejected frames stay lost. ``rows`` are ``(frame, time, points or None, reject)``."""
    from .tracking.kalman import rts_smooth

    if not rows:
        return rows
    ok = np.array([pts is not None and reject is None for _, _, pts, reject in rows])
    Z = np.full((len(rows), 136), np.nan)
    for k in np.flatnonzero(ok):
        Z[k] = np.asarray(rows[k][2], np.float64).reshape(-1)
    ok &= np.isfinite(Z).all(1)
    times = np.array([t for _, t, _, _ in rows], np.float64)
    out = list(rows)
    for seg in _segments(ok, settings.max_lost_frames):
        S = rts_smooth(Z[seg], times[seg], ok[seg], 2, settings.smoother_process_noise,
                       settings.landmark_measurement_noise, 1.0 / settings.fps)
        for k in np.flatnonzero(ok[seg]) + seg.start:
            frame, t, _pts, reject = rows[k]
            out[k] = (frame, t, S[k - seg.start].reshape(68, 2), reject)
    return out


def smooth_take_poses(results: list, times: list, settings: CaptureSettings) -> None:
    """Smooth the solved head poses of a whole take in place (RTS over the pose filter's models)."""
    from .geometry.rotations import quat_to_rvec
    from .tracking.kalman import PoseKalman, rts_smooth_pose

    if not results:
        return
    ok = np.array([not r.lost and np.isfinite(r.quaternion).all() and np.isfinite(r.tvec).all()
                   for r in results])
    Q = np.array([r.quaternion if o else np.full(4, np.nan) for r, o in zip(results, ok)], np.float64)
    Tr = np.array([np.ravel(r.tvec) if o else np.full(3, np.nan) for r, o in zip(results, ok)], np.float64)
    t = np.array([np.nan if x is None else x for x in times], np.float64)
    t = None if not np.isfinite(t).all() else t
    filt = PoseKalman(settings.translation_process_noise, settings.translation_measurement_noise,
                      settings.rotation_process_noise, settings.rotation_measurement_noise, 1.0 / settings.fps)
    for seg in _segments(ok, settings.max_lost_frames):
        qs, ts = rts_smooth_pose(Q[seg], Tr[seg], None if t is None else t[seg], ok[seg], filt)
        for k in np.flatnonzero(ok[seg]):
            r = results[seg.start + k]
            r.quaternion, r.tvec = qs[k], ts[k]
            r.rvec = np.asarray(quat_to_rvec(qs[k]), np.float64)
