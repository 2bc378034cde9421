"""The inputs of a take, as the capture session consumes them: its landmark frames
(:class:`TakeSource`, from a landmark track, arrays or a video), its frame rate, and the camera and
prior it is solved with (:func:`resolve_camera`, :func:`build_prior`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Iterator

import numpy as np

from .errors import FacecapError, InputFileError
from .geometry.camera import Camera, load_camera
from .progress import Progress
from .rig import Rig
from .settings import CaptureSettings

if TYPE_CHECKING:
    from .landmarks.scores import TakeScores

LandmarkFrame = tuple[int, float, "np.ndarray | None"]
#: Frame rates a take's time stamps are snapped to when they match within 0.1 % (NTSC included).
COMMON_RATES = (23.976023976, 24.0, 25.0, 29.97002997, 30.0, 48.0, 50.0, 59.94005994, 60.0, 120.0)


def estimate_fps(times: np.ndarray) -> float | None:
    """Frame rate from time stamps (median step), snapped to a common rate; None if unknown.

    >>> estimate_fps(np.arange(5) / 30.0), estimate_fps(np.arange(5) * 1.001 / 30)
    (30.0, 29.97002997)
    """
    steps = np.diff(np.asarray(times, dtype=np.float64))
    steps = steps[np.isfinite(steps) & (steps > 1e-6)]
    if steps.size == 0:
        return None
    fps = 1.0 / float(np.median(steps))
    near = min(COMMON_RATES, key=lambda r: abs(r - fps))
    return near if abs(near - fps) <= 1e-3 * near else fps


@dataclass
class TakeSource:
    """The landmark frames of one take, as the session consumes them.

    Build one with :meth:`from_track`, :meth:`from_arrays` or :meth:`from_video`.

    Parameters
    ----------
    frames : iterable of (int, float, ndarray or None)
        ``(frame index, time s, points (68, 2) or None)`` — raw landmarks (the tracker smooths them).
    total : int
        The frame count (an estimate for some videos; 0 = unknown).
    image_size : (int, int), optional
        ``(width, height)`` when known.
    fps : float, optional
        The take's frame rate when known.
    label : str
        Names the take in messages.
    eyes : dict of int to ndarray, optional
        Frame index → iris centres (2, 3) (:mod:`solver.landmarks.eyes`); None when the take has
        none. For a video it is filled as ``frames`` is iterated (a frame's entry exists once that
        frame has been yielded), so the frame tuples stay ``(frame, time, points)``.
    lens_frames : list of int, optional
        Frames where the performer looks into the lens (the gaze's zero; None: the take's median,
        :func:`solver.tracking.gaze.calibration_offset`).
    neutral_frames : list of int, optional
        Frames the user marks as the performer's resting face (neutral calibration,
        :mod:`solver.fitting.neutral`, and actor calibration hold them at weight 0; None: found).
    scores : TakeScores, optional
        The detector's own blendshape scores per frame (:mod:`solver.landmarks.scores`), filled
        as ``frames`` is iterated, like ``eyes``; None when the take has none.
    rest_take : TakeSource, optional
        Another take of the same performer, with the same detector and camera, whose resting face
        is this take's rest (neutral calibration; its own ``neutral_frames`` mark that rest, else
        it is found there). For a take that never rests (it opens sad, a performer who scowls
        throughout): found in the take itself, such a rest erases the expression it holds.
    """

    frames: Iterable[LandmarkFrame]
    total: int = 0
    image_size: tuple[int, int] | None = None
    fps: float | None = None
    label: str = "take"
    #: The first and last frame numbers when known (a video: 0 and its frame count − 1); a frame
    #: range is checked against it (:meth:`restricted`).
    span: tuple[int, int] | None = None
    eyes: dict[int, np.ndarray] | None = None
    lens_frames: list[int] | None = None
    neutral_frames: list[int] | None = None
    scores: "TakeScores | None" = None
    rest_take: "TakeSource | None" = None

    @classmethod
    def from_track(cls, track, label: str | None = None, fps: float | None = None) -> "TakeSource":
        """A take from a :class:`~solver.landmarks.io.LandmarkTrack` (e.g. a landmark file; checked by
        :func:`solver.landmarks.io.check_track`)."""
        from .landmarks.io import check_track

        label = label or track.source or "landmarks"
        check_track(track, label)
        if len(track) and track.lost.all():
            raise InputFileError(f"{label}: no frame has landmarks (all rows empty)")
        span = (int(track.frames.min()), int(track.frames.max())) if len(track) else None
        return cls(list(track), len(track), track.image_size, fps or estimate_fps(track.times), label, span,
                   track.eyes_by_frame(), scores=track.scores)

    @classmethod
    def from_arrays(cls, points: np.ndarray, times: np.ndarray, frames: np.ndarray | None = None,
                    image_size: tuple[int, int] | None = None, fps: float | None = None,
                    label: str = "take") -> "TakeSource":
        """A take from arrays: points (T, 68, 2) (rows with NaN = lost), times (T,), frames (T,)."""
        from .landmarks.io import LandmarkTrack
        from .landmarks.io import check_track

        points = np.asarray(points, dtype=np.float64)
        times = np.asarray(times, dtype=np.float64)
        frames = np.arange(len(points)) if frames is None else np.asarray(frames)
        check_track(LandmarkTrack(frames, times, np.zeros((len(points), 68, 2))), label)

        def gen() -> Iterator[LandmarkFrame]:
            for f, t, p in zip(frames, times, points):
                yield int(f), float(t), (None if np.isnan(p).any() else p)
        span = (int(frames.min()), int(frames.max())) if len(frames) else None
        return cls(gen(), len(points), image_size, fps or estimate_fps(times), label, span)

    @classmethod
    def from_video(cls, path, detector: str = "dlib", aam=None, eyes: bool = True,
                   scores: bool = False) -> "TakeSource":
        """A take whose landmarks are detected frame by frame from a video or image folder; with
        ``eyes`` the iris centres too (MediaPipe's iris points, or located in the image for dlib);
        with ``scores`` MediaPipe's blendshape scores (:meth:`LandmarkSource.scores`; with its
        landmarks, or a second pass for dlib and the legacy Face Mesh)."""
        from .landmarks.detectors import _load_aam, iter_video_landmarks  # imported only when a video is solved
        from .landmarks.scores import TakeScores

        reader = open_video_checked(path)
        aam = _load_aam(aam)  # a bad AAM file is an error now, not at the first frame
        count = int(reader.frame_count)
        found: dict[int, np.ndarray] | None = {} if eyes else None
        network = TakeScores() if scores else None
        return cls(_VideoFrames(path, detector, aam, iter_video_landmarks, found, network), count,
                   (int(reader.width), int(reader.height)), float(reader.fps), str(path),
                   (0, count - 1) if count > 0 else None, found, scores=network)

    def restricted(self, start: int | None = None, end: int | None = None) -> "TakeSource":
        """The take's frames ``start``–``end`` (video frame numbers, inclusive; None: open end).

        A range that starts past a known frame count is an error now; one that turns out to hold
        no frame is an error when the take has been read (:meth:`CaptureSession.steps`). Reading
        stops after ``end``, so the rest of a video is not decoded.

        >>> t = TakeSource.from_arrays(np.zeros((10, 68, 2)), np.arange(10) / 30).restricted(3, 5)
        >>> [f for f, _, _ in t.frames], t.total
        ([3, 4, 5], 3)
        """
        if start is None and end is None:
            return self
        if start is not None and end is not None and end < start:
            raise FacecapError(f"{self.label}: empty frame range {start}–{end} (the last frame comes "
                               "before the first)")
        first, last = self.span if self.span is not None else (None, None)
        if last is not None and ((start is not None and start > last) or (end is not None and end < first)):
            raise FacecapError(f"{self.label}: frame range {describe_range(start, end)} is outside the "
                               f"take (frames {first}–{last})")
        lo = 0 if start is None else start
        hi = end if last is None else (last if end is None else min(end, last))
        if first is not None:
            lo = max(lo, first)
        frames = self.frames
        if isinstance(frames, _VideoFrames):   # a video detects nothing outside the range
            frames.start, frames.end = lo, hi

        def gen() -> Iterator[LandmarkFrame]:
            for row in frames:
                if row[0] < lo:
                    continue
                if hi is not None and row[0] > hi:
                    break          # frames come in order: nothing after the range is read
                yield row
        total = (hi - lo + 1) if hi is not None else 0
        return TakeSource(gen(), total, self.image_size, self.fps, self.label,
                          (lo, hi) if hi is not None else None, self.eyes, self.lens_frames,
                          self.neutral_frames, self.scores, self.rest_take)


class _VideoFrames:
    """A video's landmark frames, detected when iterated; frames before ``start`` are decoded
    but not detected, nothing after ``end`` is decoded (:meth:`TakeSource.restricted` sets them)."""

    def __init__(self, path, detector, aam, iterate, eyes_out: dict | None = None, scores_out=None) -> None:
        self.path, self.detector, self.aam, self._iterate = path, detector, aam, iterate
        self.eyes_out, self.scores_out = eyes_out, scores_out
        self.start: int | None = None
        self.end: int | None = None

    def __iter__(self) -> Iterator[LandmarkFrame]:
        limit = None if self.end is None else self.end + 1
        return self._iterate(self.path, detector=self.detector, aam=self.aam, start=self.start, limit=limit,
                             eyes_out=self.eyes_out, scores_out=self.scores_out)


#: Rest takes (:func:`rest_take_from_path`) read as landmark files
#: (:func:`solver.landmarks.io.read_landmarks`); any other path is a video or an image folder.
LANDMARK_FILE_SUFFIXES = (".csv", ".pts", ".json", ".txt")


def rest_take_from_path(path, detector: str = "mediapipe", aam=None, rest_frames: str | None = None,
                        flag: str = "rest frames") -> TakeSource:
    """A rest take (:attr:`TakeSource.rest_take`) from a landmark file or a video / image folder
    (detected with ``detector`` and ``aam`` when iterated); ``rest_frames`` the text of its frames at
    rest (``"0-30"``; None: found), read under the name ``flag`` in errors."""
    from .landmarks.io import read_landmarks
    from .options import parse_frame_list

    path = Path(path)
    if path.suffix.lower() in LANDMARK_FILE_SUFFIXES and not path.is_dir():
        rest = TakeSource.from_track(read_landmarks(path), str(path))
    else:
        rest = TakeSource.from_video(path, detector=detector, aam=aam, eyes=False, scores=False)
    if rest_frames:
        rest.neutral_frames = parse_frame_list(rest_frames, flag)
    return rest


def describe_range(start: int | None, end: int | None) -> str:
    """``"10–20"``, ``"10–end"``, ``"start–20"``."""
    return f"{'start' if start is None else start}–{'end' if end is None else end}"


def open_video_checked(path):
    """``solver.landmarks.video.open_video`` with a clear error for a file that has no decodable frames."""
    from .landmarks.video import open_video

    reader = open_video(path)
    if reader.width <= 0 or reader.height <= 0:
        raise InputFileError(f"{path}: no decodable video frames (unsupported codec or not a video)")
    return reader


def detect_steps(video_path, detector: str = "dlib", aam=None, chunk: int = 1,
                 start: int | None = None, end: int | None = None, eyes: bool = True, scores: bool = False):
    """Detect landmarks (and, with ``eyes``, iris centres; with ``scores``, the detector's own
    blendshape scores when it gives them) on every frame (or frames ``start``–``end``, inclusive),
    as steps → :class:`~solver.landmarks.io.LandmarkTrack`."""
    from .landmarks.io import LandmarkTrack, eyes_rows

    take = TakeSource.from_video(video_path, detector, aam, eyes=eyes, scores=scores).restricted(start, end)
    frames, times, pts = [], [], []
    for i, (f, t, p) in enumerate(take.frames):
        frames.append(int(f))
        times.append(float(t))
        pts.append(np.full((68, 2), np.nan) if p is None else np.asarray(p, float).reshape(68, 2))
        if (i + 1) % chunk == 0:
            yield Progress(i + 1, max(take.total, i + 1), f"detecting frame {f}")
    if not frames:
        if start is not None or end is not None:
            raise FacecapError(f"{video_path}: no frame of the video is in the frame range "
                               f"{describe_range(start, end)}")
        raise InputFileError(f"{video_path}: no frames decoded")
    w, h = take.image_size
    eye_rows = None if take.eyes is None else eyes_rows(frames, take.eyes)
    return LandmarkTrack(np.array(frames), np.array(times), np.array(pts), w, h, source=str(video_path),
                         eyes=eye_rows, scores=take.scores)


def resolve_camera(camera, image_size: tuple[int, int] | None) -> Camera:
    """The intrinsics for a take: a :class:`Camera`, a camera JSON path, or None (guessed from the
    image size). A camera calibrated at another resolution of the same aspect ratio is rescaled to
    the take's; another aspect ratio is an error (:func:`solver.validate.check_camera_for_image`)."""
    from .validate import check_camera_for_image

    if camera is None or camera == "":
        if image_size is None:
            raise FacecapError("the image size is unknown (the landmark file has no '# width=… height=…' "
                               "line): pass a camera file (calibrate with 'python -m solver calibrate')")
        return Camera.guess(*image_size)
    source = str(camera) if isinstance(camera, (str, os.PathLike)) else "camera"
    if isinstance(camera, (str, os.PathLike)):
        camera = load_camera(camera)
    return check_camera_for_image(camera, image_size, source)


def build_prior(rig: Rig, path=None, settings: CaptureSettings | None = None, default: bool = True):
    """The prior term of the fit: from a trained prior file with the settings' method and λ; without
    a file, a ridge term when the method is "ridge", else facecap's bundled default prior
    (:mod:`solver.prior.default`, mapped onto the rig's shape names) unless ``default`` is False
    (then None: no prior). :func:`solver.prior.default.prior_label` names the choice in one line."""
    from .prior.terms import DEFAULTS, load_prior, make_prior

    settings = settings or CaptureSettings()
    if path:
        if not Path(path).is_file():
            raise InputFileError(f"{path}: prior file not found")
        return load_prior(path, rig, settings.prior_method, settings.prior_lambda)
    if settings.prior_method == "ridge":
        from .prior.terms import RidgePrior

        lam = settings.prior_lambda
        return RidgePrior(DEFAULTS["ridge"] if lam is None else lam)
    if default:
        from .prior.default import default_kde_for

        return make_prior(default_kde_for(list(rig.names), list(rig.regions)), settings.prior_method,
                          settings.prior_lambda)
    return None
