"""Streaming video frames (OpenCV), a folder of images, or a single photo — never the whole video in memory.

``open_video(path)`` returns a :class:`VideoReader`; iterating it yields :class:`Frame` objects
``(index, time, image)`` with the image as a BGR ``uint8`` array. Each iteration opens its own
``cv2.VideoCapture`` and decodes one frame at a time, so memory does not grow with the video's length.

Timestamps: OpenCV's ``CAP_PROP_POS_MSEC`` after each read is the decoded frame's presentation time, which
handles variable-frame-rate files (phone videos switch rate; ``face_noface.mov`` goes from 30 to 24 fps).
When the container gives no usable time (NaN, or not increasing) the reader falls back to
``previous + 1/fps``. The first frame's time is clamped to ≥ 0 (some files start at a small negative pts).

Rotation: phones store portrait video as landscape plus a rotation tag. With ``auto_rotate=True`` (default)
OpenCV applies it (``CAP_PROP_ORIENTATION_AUTO``), and ``.rotation`` reports the tag in degrees; with
``auto_rotate=False`` frames come as stored and the caller can apply ``.rotation`` itself.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..errors import FacecapWarning, InputFileError
from ..fileio import IMAGE_EXTENSIONS  # noqa: F401  (also read from here)
DEFAULT_FPS = 30.0


@contextlib.contextmanager
def _opencv_errors_only():
    """Lower OpenCV's log level to errors for the ``with`` block, then restore it.

    OpenCV 4.x has ``cv2.getLogLevel``/``cv2.setLogLevel``; OpenCV 5 keeps only
    ``cv2.utils.logging.getLogLevel``/``setLogLevel`` (both use 2 = errors only).
    """
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    api = logging if logging is not None and hasattr(logging, "getLogLevel") else cv2
    if not hasattr(api, "getLogLevel"):
        yield
        return
    previous = api.getLogLevel()
    api.setLogLevel(2)
    try:
        yield
    finally:
        api.setLogLevel(previous)


@dataclass(slots=True)
class Frame:
    """One decoded frame: 0-based index, time in seconds, BGR uint8 image (H, W, 3)."""

    index: int
    time: float
    image: np.ndarray


def _natural_key(name: str):
    # "frame2.png" before "frame10.png": compare digit runs as numbers.
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _read_image(path: Path) -> np.ndarray:
    # cv2.imread returns None with no reason; imdecode from bytes also handles non-ASCII paths.
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read image ({exc.strerror or exc})") from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise InputFileError(f"{path}: not a readable image (empty, corrupt or unsupported format)")
    return img


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read one photo as BGR uint8, with a clear error when it is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: image not found")
    return _read_image(path)


class VideoReader:
    """A re-iterable source of :class:`Frame` objects (see module docstring).

    Attributes:
        path: the file or folder.
        fps: nominal frames per second (container average for video files; given or 30 for images).
        width, height: frame size in pixels after rotation.
        frame_count: frames the container announces (an estimate for some video files; exact for images).
        rotation: rotation tag in degrees (0, 90, 180, 270); 0 for images.
        rotation_applied: whether frames are delivered already rotated upright.
        is_video: True for a video file, False for a folder of images or a single photo.
    """

    def __init__(self, path: str | os.PathLike, fps: float | None = None, auto_rotate: bool = True,
                 threads: int | None = None) -> None:
        self.path = Path(path)
        self.auto_rotate = auto_rotate
        self.threads = threads
        self._images: list[Path] | None = None
        self._warned_short = False
        if not self.path.exists():
            raise InputFileError(f"{self.path}: not found (expected a video file, an image or a folder of images)")
        if self.path.is_dir():
            self._init_folder(fps)
        elif not self.path.is_file():  # a FIFO would block, a device never end
            raise InputFileError(f"{self.path}: not a regular file (a FIFO or device); give a video file")
        elif self.path.suffix.lower() in IMAGE_EXTENSIONS:
            self._images = [self.path]
            self._init_images(fps)
        else:
            self._init_video(fps)

    @property
    def image_files(self) -> list[Path] | None:
        """The images of a folder or a single photo, in order (None for a video file)."""
        return None if self._images is None else list(self._images)

    # --------------------------------------------------------------------------- set-up
    def _init_folder(self, fps: float | None) -> None:
        names = sorted((p.name for p in self.path.iterdir()
                        if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS), key=_natural_key)
        if not names:
            raise InputFileError(f"{self.path}: folder holds no images "
                                 f"({', '.join(IMAGE_EXTENSIONS)}); cannot use it as a video")
        self._images = [self.path / n for n in names]
        self._init_images(fps)

    def _init_images(self, fps: float | None) -> None:
        if fps is not None and not (fps > 0 and math.isfinite(fps)):
            raise InputFileError(f"{self.path}: fps must be a positive number, got {fps}")
        first = _read_image(self._images[0])
        self.height, self.width = first.shape[:2]
        self.fps = float(fps) if fps else DEFAULT_FPS
        self.frame_count = len(self._images)
        self.rotation = 0
        self.rotation_applied = False
        self.is_video = False

    def _open_capture(self) -> cv2.VideoCapture:
        params = [cv2.CAP_PROP_N_THREADS, int(self.threads)] if self.threads else []
        # OpenCV logs a WARN line to stderr when a file is not a video; our error below says more.
        with _opencv_errors_only():
            cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, params)
        if cap.isOpened():
            # Not accepted as an open() parameter by the FFmpeg backend; set() works before the first read.
            cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1 if self.auto_rotate else 0)
        else:
            cap.release()
            raise InputFileError(
                f"{self.path}: cannot open as a video (not a video file, damaged, or a codec this "
                f"OpenCV {cv2.__version__} FFmpeg build does not decode; convert it to H.264 MP4, "
                "e.g. 'ffmpeg -i in.mov -c:v libx264 out.mp4', or export an image sequence)")
        return cap

    def _init_video(self, fps: float | None) -> None:
        if self.path.stat().st_size == 0:
            raise InputFileError(f"{self.path}: file is empty (0 bytes)")
        cap = self._open_capture()
        try:
            ok, first = cap.read()
            if not ok or first is None:
                raise InputFileError(f"{self.path}: opened but no frame could be decoded "
                                     "(empty stream, audio-only file or unsupported codec)")
            self.height, self.width = first.shape[:2]
            container_fps = cap.get(cv2.CAP_PROP_FPS)
            self.fps = float(fps) if fps else (container_fps if container_fps and
                                               math.isfinite(container_fps) and container_fps > 0
                                               else DEFAULT_FPS)
            self.frame_count = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0), 1)
            rot = cap.get(cv2.CAP_PROP_ORIENTATION_META)
            self.rotation = int(round(rot)) % 360 if rot and math.isfinite(rot) else 0
            self.rotation_applied = bool(self.auto_rotate and self.rotation)
            self.is_video = True
        finally:
            cap.release()

    # --------------------------------------------------------------------------- iteration
    def __iter__(self) -> Iterator[Frame]:
        return self._iter_images() if self._images is not None else self._iter_video()

    def frames(self, limit: int | None = None, step: int = 1) -> Iterator[Frame]:
        """Frames, every ``step``-th, at most ``limit`` of them (indices stay those of the source)."""
        n = 0
        for frame in self:
            if frame.index % step:
                continue
            if limit is not None and n >= limit:
                return
            n += 1
            yield frame

    def _iter_images(self) -> Iterator[Frame]:
        for i, p in enumerate(self._images):
            image = _read_image(p)
            if image.shape[:2] != (self.height, self.width):  # landmarks would mix two pixel scales
                raise InputFileError(f"{p}: is {image.shape[1]}x{image.shape[0]} but the folder's first image is "
                                     f"{self.width}x{self.height}; every frame of an image sequence must have "
                                     "the same size (resize them, or split the folder)")
            yield Frame(i, i / self.fps, image)

    def _iter_video(self) -> Iterator[Frame]:
        cap = self._open_capture()
        dt = 1.0 / self.fps
        prev = -math.inf
        try:
            index = 0
            while True:
                ok, image = cap.read()
                if not ok or image is None:
                    self._check_complete(index)
                    break
                t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                if not math.isfinite(t) or t <= prev:
                    t = index * dt if prev == -math.inf else prev + dt
                if index == 0:
                    t = max(t, 0.0)
                prev = t
                yield Frame(index, t, image)
                index += 1
        finally:
            cap.release()

    def _check_complete(self, n_read: int) -> None:
        """A warning (once per reader) when decoding stopped well before the frame count the file
        announces: a damaged or cut-short file otherwise ends the take there without a word."""
        from ..validate import FRAME_COUNT_SLACK

        if n_read < self.frame_count * (1 - FRAME_COUNT_SLACK) - 2 and not self._warned_short:
            self._warned_short = True
            warnings.warn(FacecapWarning(
                f"{self.path}: decoding stopped after {n_read} of the {self.frame_count} frames the file "
                f"announces (damaged or cut short); only frames 0–{n_read - 1} are used — repair or "
                "re-export the video (e.g. 'ffmpeg -i in.mp4 -c:v libx264 out.mp4') for the rest"))

    def __len__(self) -> int:
        return self.frame_count

    def __repr__(self) -> str:
        kind = "video" if self.is_video else "images"
        return (f"VideoReader({str(self.path)!r}, {kind}, {self.width}x{self.height}, "
                f"{self.fps:.3f} fps, ~{self.frame_count} frames, rotation={self.rotation})")


def open_video(path: str | os.PathLike, fps: float | None = None, auto_rotate: bool = True,
               threads: int | None = None) -> VideoReader:
    """Open a video file, a folder of images (natural sort order) or a single image as a frame source.

    Args:
        path: video file (anything OpenCV's FFmpeg backend decodes), image folder, or image file.
        fps: frame rate for images (default 30); for a video, overrides the container's nominal rate
            (only used where the file has no timestamps).
        auto_rotate: deliver frames upright according to the rotation tag.
        threads: FFmpeg decoding threads (None: OpenCV's default). Benchmarks use 1.
    """
    return VideoReader(path, fps=fps, auto_rotate=auto_rotate, threads=threads)
