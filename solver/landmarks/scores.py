"""The detector's own blendshape scores: MediaPipe FaceLandmarker's 51 ARKit scores per frame
(its 52 categories less ``_neutral``; ARKit's tongueOut is not among them).

The Tasks FaceLandmarker (``output_face_blendshapes=True``) runs a small network on its face mesh
and returns a score per ARKit blendshape; its model file is the ``face_landmarker.task`` the
default detector uses on the Tasks API (:func:`solver.landmarks.mediapipe_source.find_task_model`).
:class:`TakeScores` collects them for a take as the landmarks are detected; the fit reads them as
a measurement of the shapes 68 points barely see (:mod:`solver.tracking.network`), never as the
answer. ``benchmarks/bench_real.py`` also scores them alone, as a peer.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from ..errors import FacecapError
from ..fileio import reraise_interrupt
from .mediapipe_source import TasksFaceLandmarker, _package_dirs, find_task_model


#: MediaPipe FaceLandmarker's score names, in its order (``_neutral`` dropped): the landmark CSV's
#: ``score_*`` columns (:mod:`solver.landmarks.io`) are written in this order.
MEDIAPIPE_SCORE_NAMES = (
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff",
    "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft",
    "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight",
    "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight",
    "mouthFrownLeft", "mouthFrownRight", "mouthFunnel", "mouthLeft", "mouthLowerDownLeft",
    "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight", "mouthPucker", "mouthRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft",
    "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight")


#: The start of every "no scores" message (the model file or mediapipe missing).
UNAVAILABLE = "MediaPipe's blendshape scores are not available"


def scores_unavailable(model_path: str | os.PathLike | None = None) -> str | None:
    """Why no landmark source can give blendshape scores here (no mediapipe, or no
    ``face_landmarker.task``), or None. Checked before a landmark file's columns are written, so a
    file never declares score columns it cannot fill."""
    if not _package_dirs("mediapipe"):
        return f"{UNAVAILABLE}: mediapipe is not installed"
    try:
        find_task_model(model_path)
    except FacecapError as exc:
        return f"{UNAVAILABLE}: {exc}"
    return None


class TakeScores:
    """A take's network scores: ``names`` (ARKit, the network's order; None until the first
    frame), ``by_frame`` (frame index → scores (n,)), and ``error`` (why there are none, or None).

    >>> s = TakeScores()
    >>> s.add(3, ["jawOpen", "cheekPuff"], np.array([0.5, 0.1]))
    >>> s.names, s.by_frame[3].tolist(), len(s)
    (['jawOpen', 'cheekPuff'], [0.5, 0.1], 1)
    """

    def __init__(self) -> None:
        self.names: list[str] | None = None
        self.by_frame: dict[int, np.ndarray] = {}
        self.error: str | None = None

    def add(self, frame: int, names: list[str], values: np.ndarray) -> None:
        """Record one frame's scores (``names`` must be the take's)."""
        if self.names is None:
            self.names = list(names)
        elif list(names) != self.names:
            raise ValueError("network scores: a frame's score names differ from the take's")
        self.by_frame[int(frame)] = np.asarray(values, np.float64).reshape(len(self.names))

    def __len__(self) -> int:
        return len(self.by_frame)

    def get(self, frame: int, names) -> np.ndarray | None:
        """Frame ``frame``'s scores in the order of ``names`` (NaN for a name the take lacks), or None."""
        row = self.by_frame.get(int(frame))
        if row is None:
            return None
        at = {n: i for i, n in enumerate(self.names or [])}
        return np.array([row[at[n]] if n in at else np.nan for n in names], np.float64)


class FrameScorer:
    """MediaPipe's blendshape network run on whole frames (a Tasks landmarker in VIDEO mode, one
    face), loaded on first use: a landmark source's scores when its landmarks do not come with
    them (dlib; MediaPipe's legacy Face Mesh). About as costly as MediaPipe's landmarks (17 ms a
    frame on one core, 640×480, in a one-off timing). Without the model file it gives None, and
    ``error_`` says why. ``static``: every image on its own (crops, stills; no tracking between calls)."""

    def __init__(self, model_path: str | os.PathLike | None = None, static: bool = False) -> None:
        self.model_path = model_path
        self.static = static
        self.error_: str | None = None
        self._landmarker: TasksFaceLandmarker | None = None

    def __call__(self, image_bgr: np.ndarray | None) -> tuple[list[str], np.ndarray] | None:
        """``(ARKit names, scores)`` of the frame's face, or None (no face, no model)."""
        if image_bgr is None:
            return None
        if self._landmarker is None and self.error_ is None:
            try:
                self._landmarker = TasksFaceLandmarker(self.static, 1, 0.5, 0.5, model_path=self.model_path)
            except Exception as exc:  # noqa: BLE001 - optional evidence: the landmarks go on without it
                reraise_interrupt(exc)   # Ctrl-C / SIGTERM landed in its start-up (an import wraps it)
                self.error_ = f"{UNAVAILABLE}: {exc}"
        if self._landmarker is None:
            return None
        self._landmarker.detect(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB))
        found = self._landmarker.last_scores_
        return found[0] if found else None

    def close(self) -> None:
        if self._landmarker is not None:
            self._landmarker.close()
            self._landmarker = None
