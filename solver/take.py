"""The inputs of a take, as the capture session consumes them: its landmark frames
(:class:`TakeSource`, from a landmark track, arrays or a video), its frame rate, and the camera and
prior it is solved with (:func:`resolve_camera`, :func:`build_prior`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .errors import FacecapError, InputFileError
from .geometry.camera import Camera, load_camera
from .progress import Progress
from .rig import Rig
from .settings import CaptureSettings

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

    ``frames`` yields ``(frame index, time s, points (68, 2) or None)`` — raw landmarks (the tracker
    smooths them); ``total`` is the frame count (an estimate for some videos; 0 = unknown);
    ``image_size`` (width, height) and ``fps`` when known; ``label`` names the take in messages;
    ``eyes`` maps frame indices to their iris centres (2, 3) (:mod:`solver.landmarks.eyes`), or is
    None when the take has none. For a video it is filled as ``frames`` is iterated (a frame's
    entry exists once that frame has been yielded), so the frame tuples stay ``(frame, time, points)``.
    ``lens_frames``: frame indices where the performer looks into the lens (the gaze's zero;
    None: the take's median, :func:`solver.tracking.gaze.calibration_offset`).
    """

    frames: Iterable[LandmarkFrame]
    total: int = 0
    image_size: tuple[int, int] | None = None
    fps: float | None = None
    label: str = "take"
    eyes: dict[int, np.ndarray] | None = None
    lens_frames: list[int] | None = None

    @classmethod
    def from_track(cls, track, label: str | None = None, fps: float | None = None) -> "TakeSource":
        """A take from a :class:`~solver.landmarks.io.LandmarkTrack` (e.g. a landmark file; checked by
        :func:`solver.landmarks.io.check_track`)."""
        from .landmarks.io import check_track

        label = label or track.source or "landmarks"
        check_track(track, label)
        if len(track) and track.lost.all():
            raise InputFileError(f"{label}: no frame has landmarks (all rows empty)")
        return cls(list(track), len(track), track.image_size, fps or estimate_fps(track.times), label,
                   track.eyes_by_frame())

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
        return cls(gen(), len(points), image_size, fps or estimate_fps(times), label)

    @classmethod
    def from_video(cls, path, detector: str = "dlib", aam=None, eyes: bool = True) -> "TakeSource":
        """A take whose landmarks are detected frame by frame from a video or image folder; with
        ``eyes`` the iris centres too (MediaPipe's iris points, or located in the image for dlib)."""
        from .landmarks.detectors import _load_aam, iter_video_landmarks  # imported only when a video is solved

        reader = open_video_checked(path)
        aam = _load_aam(aam)  # a bad AAM file is an error now, not at the first frame
        found: dict[int, np.ndarray] | None = {} if eyes else None
        return cls(iter_video_landmarks(path, detector=detector, aam=aam, eyes_out=found), int(reader.frame_count),
                   (int(reader.width), int(reader.height)), float(reader.fps), str(path), found)


def open_video_checked(path):
    """``solver.landmarks.video.open_video`` with a clear error for a file that has no decodable frames."""
    from .landmarks.video import open_video

    reader = open_video(path)
    if reader.width <= 0 or reader.height <= 0:
        raise InputFileError(f"{path}: no decodable video frames (unsupported codec or not a video)")
    return reader


def detect_steps(video_path, detector: str = "dlib", aam=None, chunk: int = 1, eyes: bool = True):
    """Detect landmarks (and, with ``eyes``, iris centres) on every frame, as steps →
    :class:`~solver.landmarks.io.LandmarkTrack`."""
    from .landmarks.io import LandmarkTrack, eyes_rows

    take = TakeSource.from_video(video_path, detector, aam, eyes=eyes)
    frames, times, pts = [], [], []
    for i, (f, t, p) in enumerate(take.frames):
        frames.append(int(f))
        times.append(float(t))
        pts.append(np.full((68, 2), np.nan) if p is None else np.asarray(p, float).reshape(68, 2))
        if (i + 1) % chunk == 0:
            yield Progress(i + 1, max(take.total, i + 1), f"detecting frame {f}")
    if not frames:
        raise InputFileError(f"{video_path}: no frames decoded")
    w, h = take.image_size
    eye_rows = None if take.eyes is None else eyes_rows(frames, take.eyes)
    return LandmarkTrack(np.array(frames), np.array(times), np.array(pts), w, h, source=str(video_path),
                         eyes=eye_rows)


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


def build_prior(rig: Rig, path=None, settings: CaptureSettings | None = None):
    """The prior term of the fit: from a trained prior file with the settings' method and λ, a
    ridge term without a file when the method is "ridge", else None (no prior)."""
    from .prior.terms import DEFAULTS, load_prior

    settings = settings or CaptureSettings()
    if path:
        if not Path(path).is_file():
            raise InputFileError(f"{path}: prior file not found")
        return load_prior(path, rig, settings.prior_method, settings.prior_lambda)
    if settings.prior_method == "ridge":
        from .prior.terms import RidgePrior

        lam = settings.prior_lambda
        return RidgePrior(DEFAULTS["ridge"] if lam is None else lam)
    return None
