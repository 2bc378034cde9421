"""The ``dlib`` landmark source: dlib's HOG face detector and 68-point ERT predictor with tracking
(behaviour described in :mod:`solver.landmarks.detectors`), and where its model files are found.

The 68-point model is trained on iBUG 300-W (non-commercial use only): the user's own file
(``$FACECAP_DLIB_MODEL``, the add-on preference) comes first, then the ``face-recognition-models``
package.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import FacecapError
from .source import N_POINTS, LandmarkSource, _to_gray, box_from_points, box_iou, choose_face

#: Neither dlib detector runs on an image (after its downscale) with a side below this: no face
#: they can find fits (HOG's window is 80 px, the CNN's smallest face ~40 px), and dlib's CNN
#: fails on such images — a Python error on a 2×2 frame, a native heap corruption that ended the
#: process on a 16×2000 one (a hostile-input sweep).
MIN_DETECT_SIDE = 40


_DLIB_CACHE: dict[str, Any] = {}

PREDICTOR_FILE = "shape_predictor_68_face_landmarks.dat"
CNN_FILE = "mmod_human_face_detector.dat"
_MODELS_PACKAGE = "face_recognition_models"
_DLIB_IN_BLENDER = ("in Blender choose the MediaPipe detector: the extension bundles dlib only when "
                    "built with --with-dlib-model")


#: A ``shape_predictor_68_face_landmarks.dat`` the user has (the add-on's preference sets it); used
#: before the ``face-recognition-models`` package.
DLIB_MODEL_ENV = "FACECAP_DLIB_MODEL"


def user_dlib_model() -> Path | None:
    """The 68-point model file named by ``$FACECAP_DLIB_MODEL``, or None; a clear error when it is
    named but missing."""
    value = os.environ.get(DLIB_MODEL_ENV, "").strip()
    if not value:
        return None
    path = Path(value).expanduser()
    if not path.is_file():
        raise FacecapError(f"{path}: dlib's 68-point model file not found (set in the FaceCap preferences / "
                           f"${DLIB_MODEL_ENV}): choose the shape_predictor_68_face_landmarks.dat you have")
    return path


def dlib_model_path(filename: str) -> Path:
    """Path of a dlib model: the user's own 68-point model (:func:`user_dlib_model`), else a file
    shipped in the ``face_recognition_models`` package, found without importing it.

    That package's ``__init__`` imports ``pkg_resources`` (setuptools), which Blender's bundled Python
    may lack (and Python 3.13 with current setuptools has not), only to build these paths. So the
    package folder is found with ``importlib.util.find_spec`` (which does not run ``__init__``) and
    the file looked up in its ``models/`` folder; failing that, the installed distribution's file
    list is asked (``importlib.metadata``, which does not import the package either).
    """
    import importlib.util

    if filename == PREDICTOR_FILE and user_dlib_model() is not None:
        return user_dlib_model()
    try:
        spec = importlib.util.find_spec(_MODELS_PACKAGE)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        raise FacecapError(f"the dlib landmark source needs the 'face-recognition-models' package "
                           f"(pip install 'facecap[landmarks]'; {_DLIB_IN_BLENDER}): no module named "
                           f"{_MODELS_PACKAGE!r}")
    for folder in spec.submodule_search_locations or []:
        path = Path(folder) / "models" / filename
        if path.is_file():
            return path
    try:  # fallback: the distribution's own record of where its files went
        import importlib.metadata

        ref = importlib.metadata.distribution("face_recognition_models").locate_file(
            f"{_MODELS_PACKAGE}/models/{filename}")
        if Path(str(ref)).is_file():
            return Path(str(ref))
    except (importlib.metadata.PackageNotFoundError, OSError, TypeError) as exc:
        raise FacecapError(f"cannot locate dlib's model {filename} in the 'face-recognition-models' "
                           f"package: {exc}") from None
    raise FacecapError(f"dlib's model {filename} is missing from the 'face-recognition-models' package "
                       f"(reinstall it: pip install --force-reinstall face-recognition-models)")


def _dlib_models(need_cnn: bool = False) -> dict[str, Any]:
    """Load dlib's detector/predictor once per process (the predictor file is ~100 MB)."""
    try:
        import dlib
    except ImportError as exc:
        raise FacecapError(f"the dlib landmark source needs the 'dlib-bin' and 'face-recognition-models' "
                           f"packages (pip install 'facecap[landmarks]'; {_DLIB_IN_BLENDER}): "
                           f"{exc}") from None
    if "predictor" not in _DLIB_CACHE:
        predictor = dlib.shape_predictor(str(dlib_model_path(PREDICTOR_FILE)))
        _DLIB_CACHE["dlib"] = dlib
        _DLIB_CACHE["hog"] = dlib.get_frontal_face_detector()
        _DLIB_CACHE["predictor"] = predictor
    if need_cnn and "cnn" not in _DLIB_CACHE:
        _DLIB_CACHE["cnn"] = dlib.cnn_face_detection_model_v1(str(dlib_model_path(CNN_FILE)))
    return _DLIB_CACHE


class DlibSource(LandmarkSource):
    """dlib HOG detector + 68-point predictor with tracking (see module docstring).

    Args:
        detect_max_side: frames are downscaled to at most this long side for full-frame HOG detection
            (HOG finds faces ≥ ~80 px in the scaled frame).
        upsample: dlib's detector upsampling count (finds smaller faces, ~4× slower each).
        cnn_fallback: try the CNN detector when HOG finds no face.
        cnn_max_side: long side of the frame given to the CNN detector.
        cnn_interval: at most one CNN attempt per this many frames while the face is lost.
        check_every: check the tracked face every N frames (0: only on appearance changes).
        appearance_threshold: correlation of the 24×24 face patch with the previous frame's below which
            the check runs at once (scene cut, occlusion); below -1: never.
        verify_threshold: HOG score (``detector.run``'s adjust_threshold; dlib detects at 0) that passes a
            check. On the 3/4-view synthetic video of benchmarks/bench_aam.py (300 frames) the tracked
            face scores -0.58 at worst on the check's crop; on the cartoon of face_noface.mov HOG finds
            nothing near the box even at -2; random background boxes in the shared videos and photo
            reach -0.5 now and then, hence the second test below and ``max_failed_checks``.
        cut_threshold: the HOG score a check must reach right after an appearance jump (else only the
            reference match passes it): at a cut HOG scored a car-seat texture in breakingbad.jpg -0.34
            on the check's crop, so there the detector's own threshold (0) is used.
        reference_threshold: correlation of the face patch with the reference patch (taken when HOG
            last scored the face >= 0) that also passes a check (3/4-view video: >= 0.70; cartoon after
            the cut: < 0.1).
        max_failed_checks: consecutive failed checks (one per frame once one failed) that end the track
            when the appearance did not jump; the frames in between still get landmarks.
        fit_size: if > 0, the predictor runs on a crop upscaled so that the face box is about this many
            pixels (dlib's Python API returns integer points; upscaling gives sub-pixel output). Off by
            default: on a synthetic video with exact landmarks (240 px face) it did not lower the error
            (NME 0.057 either way) and costs ~1.3 ms per frame.
    """

    name = "dlib"

    def __init__(self, detect_max_side: int = 640, upsample: int = 0, cnn_fallback: bool = True,
                 cnn_max_side: int = 480, cnn_interval: int = 30, check_every: int = 10,
                 appearance_threshold: float = 0.5, fit_size: int = 0, verify_threshold: float = -0.8,
                 cut_threshold: float = 0.0, reference_threshold: float = 0.6,
                 max_failed_checks: int = 3) -> None:
        self.detect_max_side = detect_max_side
        self.upsample = upsample
        self.cnn_fallback = cnn_fallback
        self.cnn_max_side = cnn_max_side
        self.cnn_interval = cnn_interval
        self.check_every = check_every
        self.appearance_threshold = appearance_threshold
        self.fit_size = fit_size
        self.verify_threshold = verify_threshold
        self.cut_threshold = cut_threshold
        self.reference_threshold = reference_threshold
        self.max_failed_checks = max_failed_checks
        self._m = _dlib_models(need_cnn=False)
        self.reset()
        self.counts = {"hog_detections": 0, "cnn_detections": 0, "checks": 0, "failed_checks": 0,
                       "losses": 0, "tracked": 0}

    def reset(self) -> None:
        self.box_: np.ndarray | None = None        # box of the tracked face, None when lost
        self.last_box_: np.ndarray | None = None   # last known box (kept while lost, to re-find that face)
        self.points_: np.ndarray | None = None
        self._patch: np.ndarray | None = None      # previous frame's face patch (appearance-change test)
        self._reference: np.ndarray | None = None  # face patch when HOG last found the face confidently
        self._since_check = 0
        self._failed = 0                           # consecutive failed checks
        self.last_check_score_ = float("nan")
        self._last_cnn = -10 ** 9

    def stats(self) -> dict[str, int]:
        return dict(self.counts)

    def scores(self, image: np.ndarray | None) -> tuple[list[str], np.ndarray] | None:
        """MediaPipe's blendshape scores of the frame (dlib has none of its own): a
        :class:`~solver.landmarks.scores.FrameScorer` pass, loaded on first use; None without
        MediaPipe's model (``scores_error_`` says why)."""
        return self._scores_from_frame(image)

    def close(self) -> None:
        self._close_scorer()

    # ---------------------------------------------------------------- detection
    def detect_faces(self, gray: np.ndarray, index: int = 0, allow_cnn: bool = True) -> np.ndarray:
        """Face boxes ``(K, 4)`` in full-frame pixels: HOG first, then (rate-limited) the CNN."""
        self.counts["hog_detections"] += 1
        boxes = self.detect_hog(gray)
        if len(boxes) or not (self.cnn_fallback and allow_cnn):
            return boxes
        if index - self._last_cnn < self.cnn_interval:
            return boxes
        self._last_cnn = index
        self.counts["cnn_detections"] += 1
        return self.detect_cnn(gray)

    def detect_hog(self, gray: np.ndarray) -> np.ndarray:
        """HOG face boxes (K, 4) on the frame downscaled to ``detect_max_side``."""
        return self._hog(gray, self.detect_max_side, self.upsample)

    def _hog(self, gray: np.ndarray, max_side: int, upsample: int, threshold: float = 0.0) -> np.ndarray:
        s = min(1.0, max_side / max(gray.shape[:2]))
        if min(gray.shape[:2]) * s < MIN_DETECT_SIDE:
            return np.zeros((0, 4))
        img = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        rects, scores, _ = self._m["hog"].run(img, upsample, threshold)
        return self._rects_to_boxes(rects, s)

    def detect_cnn(self, gray: np.ndarray) -> np.ndarray:
        """CNN (MMOD) face boxes (K, 4) on the frame downscaled to ``cnn_max_side`` (slow: ~0.5–2 s);
        none when the CNN model is not installed (a user's own 68-point model comes without it)."""
        try:
            cnn = _dlib_models(need_cnn=True)["cnn"]
        except FacecapError:
            self.cnn_fallback = False
            return np.zeros((0, 4))
        s = min(1.0, self.cnn_max_side / max(gray.shape[:2]))
        if min(gray.shape[:2]) * s < MIN_DETECT_SIDE:     # no face fits; dlib's CNN fails on it
            return np.zeros((0, 4))
        img = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        dets = cnn(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), 0)
        return self._rects_to_boxes([d.rect for d in dets], s)

    @staticmethod
    def _rects_to_boxes(rects, s: float) -> np.ndarray:
        if not len(rects):
            return np.zeros((0, 4))
        b = np.array([[r.left(), r.top(), r.right() + 1, r.bottom() + 1] for r in rects], dtype=np.float64)
        return b / s

    # ---------------------------------------------------------------- landmark fit
    def fit(self, gray: np.ndarray, box: np.ndarray) -> np.ndarray:
        """Run the 68-point predictor in ``box`` (x0, y0, x1, y1); returns (68, 2) float pixels."""
        dlib = self._m["dlib"]
        side = max(box[2] - box[0], box[3] - box[1])
        s = min(4.0, max(1.0, self.fit_size / max(side, 1.0))) if self.fit_size > 0 else 1.0
        if s == 1.0:  # straight on the frame: the fast path
            rect = dlib.rectangle(int(round(box[0])), int(round(box[1])), int(round(box[2])) - 1,
                                  int(round(box[3])) - 1)
            shape = self._m["predictor"](gray, rect)
            return np.array([(q.x, q.y) for q in shape.parts()], dtype=np.float64)
        # crop with a margin (the jaw extends below the box), upscale, fit, map back to the frame
        m = 0.35 * side
        h, w = gray.shape[:2]
        x0, y0 = int(max(0, math.floor(box[0] - m))), int(max(0, math.floor(box[1] - m)))
        x1, y1 = int(min(w, math.ceil(box[2] + m))), int(min(h, math.ceil(box[3] + m)))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return np.full((N_POINTS, 2), np.nan)
        crop = gray[y0:y1, x0:x1]
        if s > 1.0:
            crop = cv2.resize(crop, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
        # cv2.resize maps pixel centres: crop pixel u ↔ frame x0 + (u + 0.5)/s − 0.5
        bx = (box - np.array([x0, y0, x0, y0]) + 0.5) * s - 0.5
        rect = dlib.rectangle(int(round(bx[0])), int(round(bx[1])), int(round(bx[2])) - 1,
                              int(round(bx[3])) - 1)
        shape = self._m["predictor"](np.ascontiguousarray(crop), rect)
        p = np.array([(q.x, q.y) for q in shape.parts()], dtype=np.float64)
        return (p + 0.5) / s - 0.5 + np.array([x0, y0])

    def fit_detection(self, gray: np.ndarray, box: np.ndarray) -> np.ndarray:
        """Landmarks from a detector's box: fit, then fit again in the box derived from those points.

        The CNN's boxes sit higher and tighter than the HOG boxes the predictor was trained with (NME on
        breakingbad.jpg 0.17 after one fit, 0.044 after the second), and tracked frames use derived boxes
        too, so the first and later frames agree.
        """
        points = self.fit(gray, box)
        if np.isfinite(points).all():
            points = self.fit(gray, box_from_points(points))
        return points

    # ---------------------------------------------------------------- tracking
    def _patch_of(self, gray: np.ndarray, box: np.ndarray) -> np.ndarray | None:
        h, w = gray.shape[:2]
        x0, y0 = int(max(0, box[0])), int(max(0, box[1]))
        x1, y1 = int(min(w, box[2])), int(min(h, box[3]))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        p = cv2.resize(gray[y0:y1, x0:x1], (24, 24), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
        p -= p.mean()
        n = float(np.linalg.norm(p))
        return p / n if n > 1e-3 else None

    def verify_score(self, gray: np.ndarray, box: np.ndarray) -> float:
        """Best HOG score of a face overlapping ``box`` (IoU > 0.3) on a crop around it; -inf if none.

        The crop has a margin of 0.6 box sides (the box follows the landmarks, which a 3/4 view shifts
        off HOG's box) and is scaled so that the face is ~110 px (above HOG's 80 px window; the crop is
        ~240 px: 6.7 ms per check in benchmarks/bench_landmarks.py on the shared machine, i.e. ~0.7 ms
        per frame at ``check_every=10``).
        """
        side = box[2] - box[0]
        h, w = gray.shape[:2]
        m = 0.6 * side
        x0, y0 = int(max(0, box[0] - m)), int(max(0, box[1] - m))
        x1, y1 = int(min(w, box[2] + m)), int(min(h, box[3] + m))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return -math.inf
        s = 110.0 / side
        crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=s, fy=s,
                          interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        rects, scores, _ = self._m["hog"].run(crop, 0, min(self.verify_threshold, self.cut_threshold, 0.0))
        boxes = self._rects_to_boxes(rects, s) + np.array([x0, y0, x0, y0])
        return max((float(sc) for b, sc in zip(boxes, scores) if box_iou(b, box) > 0.3), default=-math.inf)

    def _check(self, gray: np.ndarray, box: np.ndarray, patch: np.ndarray | None, cut: bool = False) -> bool:
        """Is the tracked face still a face? HOG (lenient unless ``cut``) or a reference-patch match."""
        self.counts["checks"] += 1
        score = self.verify_score(gray, box)
        self.last_check_score_ = score
        if score >= 0.0 and patch is not None:  # what HOG itself would detect: refresh the reference
            self._reference = patch
        if score >= (self.cut_threshold if cut else self.verify_threshold):
            return True
        return (patch is not None and self._reference is not None
                and float(patch @ self._reference) >= self.reference_threshold)

    def _plausible(self, points: np.ndarray, box: np.ndarray | None, shape: tuple[int, int]) -> bool:
        if not np.isfinite(points).all():
            return False
        nb = box_from_points(points)
        side = nb[2] - nb[0]
        h, w = shape[:2]
        if side < 20 or side > 3 * max(h, w):
            return False
        cx, cy = 0.5 * (nb[0] + nb[2]), 0.5 * (nb[1] + nb[3])
        if not (0 <= cx < w and 0 <= cy < h):  # centre left the frame
            return False
        return box is None or box_iou(nb, box) > 0.4

    def _acquire(self, gray: np.ndarray, index: int) -> np.ndarray | None:
        boxes = self.detect_faces(gray, index)
        if not len(boxes):
            return None
        box = boxes[choose_face(boxes, self.last_box_)]
        points = self.fit_detection(gray, box)
        if not self._plausible(points, None, gray.shape):
            return None
        return points

    def process(self, image: np.ndarray | None, index: int = 0) -> np.ndarray | None:
        if image is None:
            raise FacecapError("the dlib landmark source needs the frame image")
        gray = _to_gray(image)
        points = None
        if self.box_ is not None:
            box = self.box_
            points = self.fit(gray, box)
            self._since_check += 1
            ok = self._plausible(points, box, gray.shape)
            patch = None
            if ok:
                nbox = box_from_points(points)
                patch = self._patch_of(gray, nbox)
                changed = (patch is None or self._patch is None
                           or float(patch @ self._patch) < self.appearance_threshold)
                due = self._failed > 0 or (self.check_every and self._since_check >= self.check_every)
                if changed or due:
                    self._since_check = 0
                    if self._check(gray, nbox, patch, cut=changed):
                        self._failed = 0
                    else:
                        self._failed += 1
                        self.counts["failed_checks"] += 1
                        # an appearance jump with no face found is a cut: lost at once; otherwise only
                        # several failures in a row are (HOG scores valid non-frontal faces low)
                        ok = not changed and self._failed < self.max_failed_checks
            if ok:
                self.counts["tracked"] += 1
                self._patch = patch
            else:
                points = None
                self.box_ = None
        if points is None:
            # (re)detection: the whole frame, following the face tracked before if several are present
            points = self._acquire(gray, index)
            if points is None:
                if self.box_ is not None or self.points_ is not None:
                    self.counts["losses"] += 1
                self.box_ = None
                self.points_ = None
                self._patch = None
                self._reference = None
                return None
            self._patch = self._patch_of(gray, box_from_points(points))
            self._reference = self._patch
            self._since_check = 0
            self._failed = 0
        self.points_ = points
        self.box_ = box_from_points(points)
        self.last_box_ = self.box_
        return points
