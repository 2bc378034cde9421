"""What every 68-point landmark source shares: the :class:`LandmarkSource` interface and the
face-box helpers the trackers use (see :mod:`solver.landmarks.detectors` for the sources themselves)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

N_POINTS = 68
DATA_DIR = Path(__file__).resolve().parent.parent / "data"
MEDIAPIPE_MAP_PATH = DATA_DIR / "mediapipe_to_ibug68.json"

# Box of dlib's HOG detector relative to the 68 landmarks it leads to, measured on 132 frames of the
# shared videos (benchmarks/derive_mediapipe_map.py prints it too): centre = centroid + (0, -0.125)·r,
# side = 2.79·r, with r the RMS distance of the points from their centroid. Tracking builds the next
# frame's box this way so the predictor sees boxes like those it was trained with.
BOX_FROM_SHAPE = (0.0, -0.125, 2.79)

DLIB_LICENCE_NOTE = ("dlib's 68-point model is trained on the iBUG 300-W data set and may be used for "
                     "non-commercial purposes only")


def _to_gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def box_from_points(points: np.ndarray, relation=BOX_FROM_SHAPE) -> np.ndarray:
    """Detector-like square box ``(x0, y0, x1, y1)`` around 68 landmarks."""
    c = points.mean(axis=0)
    r = math.sqrt(float(((points - c) ** 2).sum(axis=1).mean()))
    dx, dy, side = relation
    cx, cy, half = c[0] + dx * r, c[1] + dy * r, 0.5 * side * r
    return np.array([cx - half, cy - half, cx + half, cy + half])


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two ``(x0, y0, x1, y1)`` boxes."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return float(inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter))


def choose_face(boxes: np.ndarray, previous: np.ndarray | None) -> int:
    """Index of the face to follow: best overlap with / closest to the previous box, else the largest."""
    if previous is not None:
        ious = [box_iou(b, previous) for b in boxes]
        if max(ious) > 0.0:
            return int(np.argmax(ious))
        pc = 0.5 * (previous[:2] + previous[2:])
        d = [np.hypot(*(0.5 * (b[:2] + b[2:]) - pc)) for b in boxes]
        return int(np.argmin(d))
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return int(np.argmax(areas))


class LandmarkSource:
    """Interface: ``process(image, index) -> (68, 2) | None``, ``reset()``, ``close()``."""

    name = "base"

    def process(self, image: np.ndarray | None, index: int = 0) -> np.ndarray | None:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any tracked face; the next frame is detected afresh."""

    def close(self) -> None:
        """Release resources (models stay cached for the process)."""

    def stats(self) -> dict[str, int]:
        """Counters for summaries (detector runs etc.)."""
        return {}

    #: Why :meth:`scores` gives none (e.g. MediaPipe's model is missing), or None.
    scores_error_: str | None = None
    _scorers: dict | None = None      # still image? → its FrameScorer, made on first use

    def scores(self, image: np.ndarray | None) -> tuple[list[str], np.ndarray] | None:
        """MediaPipe's blendshape scores ``(ARKit names, values)`` for the frame just processed
        (:mod:`solver.landmarks.scores`); None: this source gives none (the default)."""
        return None

    def _scores_from_frame(self, image: np.ndarray | None, crop: bool = False
                           ) -> tuple[list[str], np.ndarray] | None:
        """:meth:`scores` by a :class:`~solver.landmarks.scores.FrameScorer` pass over the frame
        (loaded on first use, closed by :meth:`_close_scorer`), for sources whose landmarks do not
        come with scores. ``crop``: the image is a crop around the face, scored as a still image by a
        scorer of its own (the frames' scorer tracks the face from frame to frame)."""
        from .scores import FrameScorer

        if self._scorers is None:
            self._scorers = {}
        scorer = self._scorers.get(crop)
        if scorer is None:
            scorer = self._scorers[crop] = FrameScorer(getattr(self, "model_path", None), static=crop)
        found = scorer(image)
        self.scores_error_ = scorer.error_
        return found

    def _close_scorer(self) -> None:
        for scorer in (self._scorers or {}).values():
            scorer.close()
        self._scorers = None

    def eyes(self, image: np.ndarray | None, points: np.ndarray) -> np.ndarray:
        """Iris / pupil centres (2, 3) ``x, y, confidence`` of the frame just processed
        (:mod:`solver.landmarks.eyes`); by default located in the image inside the lid landmarks
        (Timm & Barth's gradient method), NaN rows without an image or for a closed eye."""
        from .eyes import eyes_from_image, no_eyes

        return no_eyes() if image is None else eyes_from_image(image, points)
