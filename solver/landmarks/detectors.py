"""68-point iBUG landmark sources behind one small interface, and the video landmark iterator.

A *landmark source* is a small stateful object::

    source = make_source("dlib")              # or "mediapipe", or make_source("file", path="L.csv")
    points = source.process(image_bgr, index)  # (68, 2) float64 pixels (0-based), or None = lost
    source.reset()                             # forget the tracked face (e.g. at a scene cut)

Sources:

* ``dlib`` (the paper's choice; :mod:`solver.landmarks.dlib_source`): dlib's HOG face detector and its
  68-point ensemble-of-regression-trees predictor (``face_recognition_models``). **The predictor is trained on iBUG 300-W,
  whose licence allows non-commercial use only.** Tracking: the face is detected on the first frame and
  whenever tracking is lost; otherwise the predictor starts from a box derived from the previous frame's
  landmarks (no detector run). Loss is detected by (1) sanity of the predicted shape (size, jump), at
  once; (2) a *check* of the face, run every ``check_every`` frames and whenever a cheap appearance-change
  test on the face patch fires (scene cut, occlusion). A check passes when HOG, run leniently on a
  generous crop around the face, scores a box on it (right after an appearance jump: at HOG's own
  detection threshold), or when the face patch still matches the one seen when HOG last found the face
  confidently. A failed check after an appearance jump ends the track at once (a cut); otherwise the face is checked on every frame and the track ends only after
  ``max_failed_checks`` failures in a row: dlib's HOG detector is a frontal one and scores a valid
  3/4-view or expressive face near its threshold, so a single low score is no evidence of loss.
  When HOG finds nothing on a (re)detection, dlib's CNN face detector (``mmod_human_face_detector.dat``;
  ~0.5–2 s per frame here) is tried on a downscaled frame, rate-limited.
* ``mediapipe`` (Apache-2.0, code and models): MediaPipe's 478-point face mesh (offline; its own
  tracking) — the legacy Face Mesh of mediapipe 0.10.21 (models built in) or, on newer mediapipe and
  Python 3.13, the Tasks FaceLandmarker with Google's ``face_landmarker.task``
  (``solver.landmarks.mediapipe_source``) — 478 points reduced to the 68 iBUG points by the project's own table
  ``solver/data/mediapipe_to_ibug68.json`` (derived by ``benchmarks/derive_mediapipe_map.py``).
* ``file``: landmarks read from a file (``solver.landmarks.io``), looked up by frame index, so any
  external tracker can feed the solver.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .dlib_source import (CNN_FILE, DLIB_MODEL_ENV, PREDICTOR_FILE, DlibSource, dlib_model_path,  # noqa: F401
                          user_dlib_model)
from ..errors import FacecapError, InputFileError
from .source import (BOX_FROM_SHAPE, DATA_DIR, DLIB_LICENCE_NOTE, MEDIAPIPE_MAP_PATH,  # noqa: F401
                              N_POINTS, LandmarkSource, _to_gray, box_from_points, box_iou, choose_face)

# --------------------------------------------------------------------------------------- mediapipe

def load_mediapipe_map(path: str | os.PathLike | None = None) -> np.ndarray:
    """The (68, 478) matrix that turns MediaPipe Face Mesh points into iBUG-68 points."""
    path = Path(path) if path else MEDIAPIPE_MAP_PATH
    try:
        obj = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the MediaPipe→iBUG-68 table ({exc})") from None
    n_src = int(obj.get("n_mediapipe", 478))
    W = np.zeros((N_POINTS, n_src))
    entries = obj.get("ibug68")
    if not isinstance(entries, list) or len(entries) != N_POINTS:
        raise InputFileError(f"{path}: 'ibug68' must list {N_POINTS} entries")
    for k, e in enumerate(entries):
        idx, wts = e["mediapipe"], e["weights"]
        if len(idx) != len(wts) or not idx:
            raise InputFileError(f"{path}: entry {k}: 'mediapipe' and 'weights' differ in length")
        W[k, idx] = wts
    return W


class MediaPipeSource(LandmarkSource):
    """MediaPipe Face Mesh (478 points, tracking in video mode) reduced to iBUG-68.

    Args:
        static: treat every frame as a separate photo (no tracking between frames).
        max_faces: faces MediaPipe looks for; with several, the one closest to the tracked face is kept.
        min_detection_confidence, min_tracking_confidence: MediaPipe's thresholds.
        mapping: path of another 478→68 table (JSON as in ``solver/data``).
        model_path: ``face_landmarker.task`` for the Tasks API (default: see ``solver.landmarks.mediapipe_source``).
        api: 'auto' (legacy Face Mesh when installed, else Tasks), 'face_mesh' or 'face_landmarker'.
        fallback: when MediaPipe finds no face on the frame, find a face box with dlib's detectors
            (HOG, then the CNN) and run MediaPipe on a crop around it before losing the frame
            (:mod:`solver.landmarks.fallback`); a face found so is followed by crops on later frames.
    """

    name = "mediapipe"

    def __init__(self, static: bool = False, max_faces: int = 2, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, mapping: str | os.PathLike | None = None,
                 model_path: str | os.PathLike | None = None, api: str = "auto", fallback: bool = True) -> None:
        self.static = static
        self.fallback = fallback
        self._fallback = None
        self._crop_hint: np.ndarray | None = None  # the box of a face the fallback found last frame
        self.max_faces = max_faces
        self.min_detection_confidence = min_detection_confidence
        self.min_tracking_confidence = min_tracking_confidence
        self.mapping = mapping
        self.model_path = model_path
        self.api = api
        self._W: np.ndarray | None = None  # loaded on first use (raw_points does not need it)
        self._mesh = None
        self.last_box_: np.ndarray | None = None
        self.last_raw_: np.ndarray | None = None   # the last frame's 478 points (its iris centres)
        self.counts = {"lost": 0}
        self._mesh_scores = None                 # the Tasks landmarker's scores of the face it found
        self._fallback_crop = None               # the crop the fallback found this frame's face on

    @property
    def W_(self) -> np.ndarray:
        """(68, 478) reduction matrix."""
        if self._W is None:
            self._W = load_mediapipe_map(self.mapping)
        return self._W

    def _make_mesh(self):
        from .mediapipe_source import open_face_mesh

        mesh = open_face_mesh(self.static, self.max_faces, self.min_detection_confidence,
                              self.min_tracking_confidence, model_path=self.model_path, api=self.api)
        self.api_ = mesh.api  # which MediaPipe API ran: 'face_mesh' or 'face_landmarker'
        return mesh

    def raw_points(self, image: np.ndarray) -> np.ndarray | None:
        """The tracked face's 478 Face Mesh points in pixels (0-based), or None."""
        if self._mesh is None:
            self._mesh = self._make_mesh()
        h, w = image.shape[:2]
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB if image.ndim == 3 else cv2.COLOR_GRAY2RGB)
        faces = [f * (w, h) - 0.5 for f in self._mesh.detect(rgb)]
        self._mesh_scores = None
        if not faces:
            return None
        boxes = np.array([[f[:, 0].min(), f[:, 1].min(), f[:, 0].max(), f[:, 1].max()] for f in faces])
        chosen = choose_face(boxes, self.last_box_)
        found = self._mesh.last_scores_
        self._mesh_scores = found[chosen] if len(found) == len(faces) else None
        pts = faces[chosen]
        self.last_box_ = np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])
        return pts

    def process(self, image: np.ndarray | None, index: int = 0) -> np.ndarray | None:
        if image is None:
            raise FacecapError("the mediapipe landmark source needs the frame image")
        pts = self.raw_points(image)
        self._fallback_crop = None
        if pts is None and self.fallback:
            pts = self._fallback_points(image, index)
            self._fallback_crop = None if pts is None else self._fallback.last_crop_
        else:
            self._crop_hint = None
        self.last_raw_ = pts
        if pts is None:
            self.counts["lost"] += 1
            return None
        return self.W_[:, : pts.shape[0]] @ pts

    def _fallback_points(self, image: np.ndarray, index: int) -> np.ndarray | None:
        """478 points from a crop around a dlib face box (or last frame's face), or None."""
        from .fallback import FaceBoxFallback

        if self._fallback is None:
            self._fallback = FaceBoxFallback()
        pts = self._fallback.find(image, index, static=self.static, hint=self._crop_hint)
        self._crop_hint = None if pts is None else np.array(
            [pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])
        if pts is not None:
            self.counts["fallback"] = self.counts.get("fallback", 0) + 1
        return pts

    def eyes(self, image: np.ndarray | None, points: np.ndarray) -> np.ndarray:
        """The iris centres of MediaPipe's refined mesh (points 468 and 473), closed eyes dropped."""
        from .eyes import eyes_from_mediapipe, no_eyes

        return no_eyes() if self.last_raw_ is None else eyes_from_mediapipe(self.last_raw_, points)

    def scores(self, image: np.ndarray | None) -> tuple[list[str], np.ndarray] | None:
        """MediaPipe FaceLandmarker's 51 ARKit scores for ``image`` (:mod:`solver.landmarks.scores`).

        On the Tasks API (mediapipe ≥ 0.10.30) they come with the landmarks of the frame just
        processed. On the legacy Face Mesh (0.10.21) a :class:`~solver.landmarks.scores.FrameScorer`
        runs for them (a second pass). A face the fallback found (:mod:`solver.landmarks.fallback`)
        is scored on the crop it was found on, where it is large enough to be found again. Without
        the model file there are none, and ``scores_error_`` says why."""
        if image is None:
            return None
        if self._mesh_scores is not None:
            return self._mesh_scores
        crop = self._fallback_crop
        if crop is not None:          # found on a crop: the face may be too small in the whole frame
            found = self._fallback.last_crop_scores_
            return found if found is not None else self._scores_from_frame(crop, crop=True)
        return self._scores_from_frame(image)

    def reset(self) -> None:
        self.close()
        self.last_box_ = None
        self._crop_hint = None

    def close(self) -> None:
        if self._mesh is not None:
            self._mesh.close()
            self._mesh = None
        self._close_scorer()
        if self._fallback is not None:
            self._fallback.close()
            self._fallback = None

    def stats(self) -> dict[str, int]:
        return dict(self.counts)


# -------------------------------------------------------------------------------------------- file

class FileSource(LandmarkSource):
    """Landmarks from a file (any format ``solver.landmarks.io`` reads), looked up by frame index."""

    name = "file"

    def __init__(self, path: str | os.PathLike) -> None:
        from .io import read_landmarks

        self.path = Path(path)
        self.track_ = read_landmarks(self.path)
        self._row = {int(f): i for i, f in enumerate(self.track_.frames)}
        self._last: int | None = None

    def process(self, image: np.ndarray | None = None, index: int = 0) -> np.ndarray | None:
        i = self._row.get(int(index))
        self._last = i
        return None if i is None else self.track_.get(i)

    def eyes(self, image: np.ndarray | None, points: np.ndarray) -> np.ndarray:
        """The file's iris columns for the frame just read; without them, located in the image."""
        if self.track_.eyes is not None and self._last is not None:
            return self.track_.eyes[self._last].copy()
        return super().eyes(image, points)


# -------------------------------------------------------------------------------------- factory

SOURCES = {"dlib": DlibSource, "mediapipe": MediaPipeSource, "file": FileSource}


def make_source(name: str | LandmarkSource = "dlib", **options) -> LandmarkSource:
    """A landmark source by name ('dlib', 'mediapipe', 'file' with ``path=``), or pass one through.

    Parameters
    ----------
    name : str or LandmarkSource
        ``"mediapipe"`` (the default of the capture settings), ``"dlib"`` (non-commercial model),
        ``"file"``, or a source object, returned as it is.
    **options
        Keyword arguments of the source (e.g. ``path=`` for ``"file"``).

    Returns
    -------
    LandmarkSource
    """
    if isinstance(name, LandmarkSource):
        return name
    cls = SOURCES.get(str(name).lower())
    if cls is None:
        raise FacecapError(f"unknown landmark detector {name!r}; choose one of {', '.join(SOURCES)}")
    if cls is FileSource and "path" not in options:
        raise FacecapError("the 'file' landmark source needs a landmark file (path=…)")
    return cls(**options)


def _load_aam(aam):
    if aam is None or hasattr(aam, "refine"):
        return aam
    # a path: import H4's module only now, so this module never depends on it at import time
    from .aam import AAM

    return AAM.load(aam)


def iter_video_landmarks(video_path: str | os.PathLike, detector: str | LandmarkSource = "dlib",
                         aam=None, *, fps: float | None = None, limit: int | None = None,
                         threads: int | None = None, detector_options: dict | None = None,
                         landmarks_path: str | os.PathLike | None = None,
                         start: int | None = None,
                         eyes_out: dict | None = None,
                         scores_out=None,
                         ) -> Iterator[tuple[int, float, np.ndarray | None]]:
    """Yield ``(frame_index, time_s, points (68, 2) | None)`` for every frame (raw, unsmoothed).

    Args:
        video_path: video file, image folder or image (see ``solver.landmarks.video.open_video``).
        detector: 'dlib', 'mediapipe', 'file' (needs ``landmarks_path``) or a LandmarkSource.
        aam: None, an object with ``.refine(image, points) -> points`` or a path to an AAM ``.npz``;
            applied to every frame that has landmarks.
        fps: frame rate for image folders.
        limit: stop after this many frames.
        threads: FFmpeg decoding threads.
        detector_options: keyword arguments for the source (e.g. ``{"cnn_fallback": False}``).
        start: frames before this index are decoded but not detected nor yielded (a frame range).
        eyes_out: a dict to fill with ``frame_index → eyes (2, 3)`` (iris centres, see
            :meth:`LandmarkSource.eyes`) for every frame with landmarks, each before its frame is
            yielded; None: eyes are not looked for (no cost).
        scores_out: a :class:`~solver.landmarks.scores.TakeScores` to fill with the detector's own
            blendshape scores (:meth:`LandmarkSource.scores`) of every frame with landmarks, each
            before its frame is yielded (its ``error`` says why there are none); None: not asked for.
    """
    from .video import open_video

    options = dict(detector_options or {})
    if landmarks_path is not None:
        options["path"] = landmarks_path
    source = make_source(detector, **options)
    refiner = _load_aam(aam)
    reader = open_video(video_path, fps=fps, threads=threads)
    try:
        for frame in reader.frames(limit=limit):
            if start is not None and frame.index < start:
                continue
            points = source.process(frame.image, frame.index)
            if points is not None and refiner is not None:
                points = np.asarray(refiner.refine(frame.image, points), dtype=np.float64)
            if eyes_out is not None and points is not None:
                eyes_out[frame.index] = source.eyes(frame.image, points)
            if scores_out is not None and points is not None:
                found = source.scores(frame.image)
                if found is not None:
                    scores_out.add(frame.index, *found)
                scores_out.error = source.scores_error_
            yield frame.index, frame.time, points
    finally:
        source.close()


def landmarks_from_image(image: np.ndarray, detector: str | LandmarkSource = "dlib",
                         aam=None) -> np.ndarray | None:
    """Landmarks (68, 2) of the largest face in one photo, or None."""
    if isinstance(detector, str) and detector.lower() == "mediapipe":
        source: LandmarkSource = MediaPipeSource(static=True)
    else:
        source = make_source(detector)
    try:
        points = source.process(image, 0)
    finally:
        source.close()
    refiner = _load_aam(aam)
    if points is not None and refiner is not None:
        points = np.asarray(refiner.refine(image, points), dtype=np.float64)
    return points
