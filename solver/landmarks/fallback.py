"""Detection that does not give up: when MediaPipe finds no face on a frame, find a face *box* with
dlib (HOG first, it is cheap; then the CNN detector, rate-limited) and run MediaPipe again on a crop
around it, upscaled when small and contrast-equalised when flat; the points are mapped back to the frame.

MediaPipe's own face detector is a short-range one tuned for faces that fill a good part of the frame:
on a 1280×960 frame with a 90-pixel face (the astronaut photo pasted on a grey canvas) it finds
nothing, while dlib's HOG detector at full resolution does and MediaPipe's landmarker then fits the
crop. Only dlib's face *detectors* are used — the HOG detector built into dlib (Boost licence) and
``mmod_human_face_detector.dat`` (``face_recognition_models``) — never its non-commercial 68-point
predictor. MediaPipe itself rejects false boxes (it finds no face on them). Without dlib the fallback
is skipped.

>>> fb = FaceBoxFallback(use_cnn=False)
>>> fb.crop_box(np.array([100.0, 100.0, 150.0, 150.0]), (480, 640))
(65, 65, 185, 185)
"""

from __future__ import annotations

import cv2
import numpy as np

from .dlib_source import MIN_DETECT_SIDE

#: The crop is this many times the face box's side, centred on the box (MediaPipe wants context).
CROP_SCALE = 2.4
#: Crops are upscaled to at least this side (px) before MediaPipe sees them.
MIN_CROP_SIDE = 320
#: HOG runs on the frame downscaled to this long side (faces down to ~80 px at that scale).
HOG_MAX_SIDE = 1280
#: The CNN detector runs on the frame downscaled to this long side (it finds faces down to ~40 px
#: at that scale; larger costs seconds a frame).
CNN_MAX_SIDE = 640


class FaceBoxFallback:
    """Face boxes from dlib and MediaPipe on their crops (see module docstring).

    Parameters
    ----------
    use_cnn : also try dlib's CNN face detector when HOG finds nothing (slow: ~0.3–2 s a frame).
    hog_interval : in a video, while the face is lost, the detectors run on the first lost frame and
        then on every this-many-th frame (a shot without a face must not crawl); a face once found is
        followed by crops around it on every frame.
    cnn_interval : in a video, at most one CNN attempt per this many frames while the face is lost.
    """

    def __init__(self, use_cnn: bool = True, hog_interval: int = 10, cnn_interval: int = 150) -> None:
        self.use_cnn, self.hog_interval, self.cnn_interval = use_cnn, int(hog_interval), int(cnn_interval)
        self._last_hog = -10 ** 9
        self._hog = self._cnn = None
        self._mesh = None
        self._last_cnn = -10 ** 9
        self.counts = {"fallback_hog": 0, "fallback_cnn": 0, "fallback_found": 0}

    # ------------------------------------------------------------------ boxes
    def _dlib(self):
        try:
            import dlib
        except ImportError:
            return None
        return dlib

    def boxes(self, gray: np.ndarray, index: int = 0, static: bool = False) -> np.ndarray:
        """Candidate face boxes (K, 4) x0, y0, x1, y1 in frame pixels, largest first."""
        dlib = self._dlib()
        if dlib is None:
            return np.zeros((0, 4))
        if self._hog is None:
            self._hog = dlib.get_frontal_face_detector()
        self.counts["fallback_hog"] += 1
        found = _run(lambda img: self._hog(img, 0), gray, HOG_MAX_SIDE)
        if not len(found) and self.use_cnn and (static or index - self._last_cnn >= self.cnn_interval):
            self._last_cnn = index
            cnn = self._cnn_model(dlib)
            if cnn is not None:
                self.counts["fallback_cnn"] += 1
                found = _run(lambda img: [d.rect for d in cnn(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), 0)],
                             gray, CNN_MAX_SIDE)
        if not len(found):
            return np.zeros((0, 4))
        return found[np.argsort(-(found[:, 2] - found[:, 0]))]

    def _cnn_model(self, dlib):
        if self._cnn is None:
            from ..errors import FacecapError
            from .dlib_source import CNN_FILE, dlib_model_path

            try:
                self._cnn = dlib.cnn_face_detection_model_v1(str(dlib_model_path(CNN_FILE)))
            except (FacecapError, RuntimeError):
                self.use_cnn = False
                return None
        return self._cnn

    # ------------------------------------------------------------------ crops
    @staticmethod
    def crop_box(box: np.ndarray, shape: tuple[int, int]) -> tuple[int, int, int, int]:
        """The square crop (x0, y0, x1, y1) around a face box, clipped to the frame."""
        side = max(box[2] - box[0], box[3] - box[1]) * CROP_SCALE
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        h, w = shape[:2]
        x0, y0 = int(max(0, round(cx - side / 2))), int(max(0, round(cy - side / 2)))
        x1, y1 = int(min(w, round(cx + side / 2))), int(min(h, round(cy + side / 2)))
        return x0, y0, x1, y1

    def points_in_box(self, image: np.ndarray, box: np.ndarray) -> np.ndarray | None:
        """MediaPipe's 478 points (frame pixels) on the crop around ``box``, or None."""
        x0, y0, x1, y1 = self.crop_box(box, image.shape)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        crop = image[y0:y1, x0:x1]
        s = max(1.0, MIN_CROP_SIDE / max(crop.shape[:2]))
        if s > 1.0:
            crop = cv2.resize(crop, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
        for attempt in (crop, _equalised(crop)):     # as it is, then with local contrast stretched
            pts = self._mesh_points(attempt)
            if pts is not None:
                self.last_crop_ = attempt
                found = self._mesh.last_scores_
                self.last_crop_scores_ = found[0] if found else None
                # cv2.resize maps pixel centres: crop pixel u ↔ frame x0 + (u + 0.5)/s − 0.5
                return (pts + 0.5) / s - 0.5 + np.array([x0, y0])
        return None

    def _mesh_points(self, bgr: np.ndarray) -> np.ndarray | None:
        if self._mesh is None:
            from .mediapipe_source import open_face_mesh

            self._mesh = open_face_mesh(static=True, max_faces=1)
        h, w = bgr.shape[:2]
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB if bgr.ndim == 3 else cv2.COLOR_GRAY2RGB)
        faces = self._mesh.detect(np.ascontiguousarray(rgb))
        return faces[0] * (w, h) - 0.5 if faces else None

    def find(self, image: np.ndarray, index: int = 0, static: bool = False,
             hint: np.ndarray | None = None) -> np.ndarray | None:
        """478 points of a face MediaPipe missed on the whole frame, or None. ``hint``: the box of the
        face on the previous frame (tried first, before any detector runs).

        When found, ``last_crop_`` is the crop (BGR) the face was found on and ``last_crop_scores_``
        the Tasks landmarker's blendshape scores of it (None on the legacy Face Mesh): the frame's
        scores come from the crop, where the face is large enough to be found."""
        self.last_crop_: np.ndarray | None = None
        self.last_crop_scores_ = None
        if hint is not None:
            pts = self.points_in_box(image, hint)
            if pts is not None:
                return pts
        if not static and index - self._last_hog < self.hog_interval and index >= self._last_hog:
            return None                                   # rate-limited while the face stays lost
        self._last_hog = index
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        for box in self.boxes(gray, index, static)[:3]:
            pts = self.points_in_box(image, box)
            if pts is not None:
                self.counts["fallback_found"] += 1
                self._last_hog = -10 ** 9                 # found: the next loss is searched at once
                return pts
        return None

    def close(self) -> None:
        if self._mesh is not None:
            self._mesh.close()
            self._mesh = None


def _run(detect, gray: np.ndarray, max_side: int) -> np.ndarray:
    """Boxes (K, 4) in frame pixels from a dlib detector run on ``gray`` downscaled to ``max_side``."""
    s = min(1.0, max_side / max(gray.shape[:2]))
    if min(gray.shape[:2]) * s < MIN_DETECT_SIDE:
        return np.zeros((0, 4))
    img = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    rects = detect(np.ascontiguousarray(img))
    if not len(rects):
        return np.zeros((0, 4))
    return np.array([[r.left(), r.top(), r.right() + 1, r.bottom() + 1] for r in rects], np.float64) / s


def _equalised(bgr: np.ndarray) -> np.ndarray:
    """The crop with its lightness contrast-limited-equalised (CLAHE): a dim or flat face shows edges."""
    lab = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)
    lab[..., 0] = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(4, 4)).apply(lab[..., 0])
    return cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)
