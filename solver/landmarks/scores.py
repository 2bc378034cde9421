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
from .mediapipe_source import FRAME_MS, TasksFaceLandmarker, _import, find_task_model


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


def _image_module(bare):
    """The module with ``Image`` and ``ImageFormat``: Tasks' own (≥ 0.10.30) or the framework
    bindings (0.10.21, where ``mediapipe.Image`` lives)."""
    try:
        return _import("mediapipe.tasks.python.vision.core.image", bare)
    except ImportError:
        bindings = _import("mediapipe.python._framework_bindings", bare + ("mediapipe.python",))
        image, frame = bindings.image, bindings.image_frame

        class _Module:
            Image = image.Image
            ImageFormat = frame.ImageFormat
        return _Module


class BlendshapeScorer:
    """MediaPipe Tasks FaceLandmarker in VIDEO mode returning ARKit blendshape scores per frame."""

    def __init__(self, model_path: str | os.PathLike | None = None) -> None:
        bare = TasksFaceLandmarker._BARE
        model = find_task_model(model_path)
        try:
            lib = _import("mediapipe.tasks.python.vision.face_landmarker", bare)
            base = _import("mediapipe.tasks.python.core.base_options", bare)
            mode = _import("mediapipe.tasks.python.vision.core.vision_task_running_mode", bare)
            self._image = _image_module(bare)
        except ImportError as exc:
            raise FacecapError(f"MediaPipe's Tasks FaceLandmarker cannot be loaded: {exc}") from None
        options = lib.FaceLandmarkerOptions(
            base_options=base.BaseOptions(model_asset_path=str(model)),
            running_mode=mode.VisionTaskRunningMode.VIDEO, num_faces=1,
            output_face_blendshapes=True)
        self._landmarker = lib.FaceLandmarker.create_from_options(options)
        self._ms = 0
        self.names: list[str] | None = None

    def scores(self, image_bgr: np.ndarray) -> np.ndarray | None:
        """The ARKit scores of the frame's face (``self.names`` order; ``_neutral`` dropped), or None."""
        rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
        image = self._image.Image(image_format=self._image.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
        self._ms += FRAME_MS
        res = self._landmarker.detect_for_video(image, self._ms)
        if not res.face_blendshapes:
            return None
        cats = [c for c in res.face_blendshapes[0] if c.category_name != "_neutral"]
        if self.names is None:
            self.names = [c.category_name for c in cats]
        return np.array([c.score for c in cats], np.float64)

    def close(self) -> None:
        self._landmarker.close()


class FrameScorer:
    """MediaPipe's blendshape network run on whole frames, loaded on first use: a landmark
    source's scores when its landmarks do not come with them (dlib; MediaPipe's legacy Face Mesh).
    About as costly as MediaPipe's landmarks (17 ms a frame on one core here, 640×480). Without
    the model file it gives None, and ``error_`` says why."""

    def __init__(self, model_path: str | os.PathLike | None = None) -> None:
        self.model_path = model_path
        self.error_: str | None = None
        self._scorer: BlendshapeScorer | None = None

    def __call__(self, image: np.ndarray | None) -> tuple[list[str], np.ndarray] | None:
        if image is None:
            return None
        if self._scorer is None and self.error_ is None:
            try:
                self._scorer = BlendshapeScorer(self.model_path)
            except Exception as exc:  # noqa: BLE001 - optional evidence: the landmarks go on without it
                self.error_ = f"MediaPipe's blendshape scores are not available: {exc}"
        if self._scorer is None:
            return None
        values = self._scorer.scores(image)
        return None if values is None else (self._scorer.names, values)

    def close(self) -> None:
        if self._scorer is not None:
            self._scorer.close()
            self._scorer = None
