"""Pinhole camera intrinsics: JSON load/save, a default guess from image size, checkerboard calibration.

The JSON layout is ``{"fx", "fy", "cx", "cy", "width", "height"}`` plus an optional ``"dist"``
list of OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]).

>>> cam = Camera.guess(640, 480)
>>> round(cam.fx), cam.cx, cam.cy
(768, 319.5, 239.5)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from ..errors import FacecapError, InputFileError, one_line
from ..fileio import read_input_json
from ..fileio import MAX_NPZ_BYTES, atomic_write_text, check_input_file

#: focal length guess in units of the longer image side. Phone and webcam main cameras have a
#: horizontal field of view of roughly 55–70°; 1.2 · max(w, h) corresponds to ≈ 45° across the
#: longer side, a middle value that keeps PnP depth within ~20 % for typical footage.
GUESS_FOCAL_FACTOR = 1.2

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Distortion vector lengths OpenCV accepts (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [τx τy]]]]).
DIST_LENGTHS = (0, 4, 5, 8, 12, 14)
#: Plausible intrinsics: image sides in pixels, focal lengths in units of the longer side (a
#: 170° fisheye is ~0.1, a 2° telephoto ~30), principal point within an image size of the image.
MAX_IMAGE_SIDE = 100_000
FOCAL_RANGE = (0.05, 100.0)
MAX_DIST_COEFF = 1e3


@dataclass
class Camera:
    """Pinhole intrinsics in pixels (0-based, origin at the top-left pixel's centre).

    Parameters
    ----------
    fx, fy : float
        Focal lengths, pixels.
    cx, cy : float
        Principal point, pixels.
    width, height : int
        The image size the intrinsics belong to (0 = unknown).
    dist : ndarray, optional
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3 …]); empty = none.

    Examples
    --------
    >>> cam = Camera.guess(640, 480)
    >>> cam.K.shape, (cam.cx, cam.cy)
    ((3, 3), (319.5, 239.5))
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        self.fx, self.fy, self.cx, self.cy = map(float, (self.fx, self.fy, self.cx, self.cy))
        self.width, self.height = int(self.width), int(self.height)
        self.dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if not (np.isfinite([self.fx, self.fy, self.cx, self.cy]).all() and self.fx > 0 and self.fy > 0):
            raise FacecapError(f"camera: focal lengths must be positive numbers (fx={self.fx}, fy={self.fy})")
        if not np.isfinite(self.dist).all():
            raise FacecapError("camera: distortion coefficients must be finite numbers")

    @property
    def K(self) -> np.ndarray:
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return bool(self.dist.size and np.any(self.dist != 0))

    @classmethod
    def guess(cls, width: int, height: int) -> "Camera":
        """A default camera for an uncalibrated image: focal ``1.2·max(w, h)``, centred principal point."""
        if width <= 0 or height <= 0:
            raise FacecapError(f"camera guess needs a positive image size, got {width}×{height}")
        f = GUESS_FOCAL_FACTOR * max(width, height)
        # principal point at the image centre in OpenCV's convention (pixel centres at integers)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    def scaled_to(self, width: int, height: int) -> "Camera":
        """These intrinsics for images of another size (calibrated at one resolution, used at
        another); the same camera when the size matches or is unknown.

        >>> Camera(800, 800, 319.5, 239.5, 640, 480).scaled_to(320, 240).fx
        400.0
        """
        if (self.width, self.height) == (width, height) or not self.width or not self.height:
            return self
        sx, sy = width / self.width, height / self.height
        return Camera(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
                      width, height, self.dist)

    def to_dict(self) -> dict:
        d = dict(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, width=self.width, height=self.height)
        if self.dist.size:
            d["dist"] = self.dist.tolist()
        return d

    def save(self, path: str | os.PathLike) -> None:
        """Write the JSON file atomically."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    def undistort_points(self, points: np.ndarray) -> np.ndarray:
        """Pixel points (n, 2) with the lens distortion removed (same K); a copy if none."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return pts.copy()
        import cv2

        out = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.K, self.dist, P=self.K)
        return out.reshape(-1, 2)


def load_camera(path: str | os.PathLike) -> Camera:
    """Read a camera JSON file (see module docstring); clear errors for missing keys or bad values
    (see :func:`check_camera`)."""
    path = Path(path)
    data = read_input_json(path, "camera file")
    if not isinstance(data, dict):
        raise InputFileError(f'{path}: expected a JSON object {{"fx","fy","cx","cy","width","height"}}')
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
    if missing:
        raise InputFileError(f"{path}: camera JSON lacks {missing} (needs fx, fy, cx, cy, width, height)")
    dist = data.get("dist", [])
    values = [data[k] for k in ("fx", "fy", "cx", "cy", "width", "height")]
    if not isinstance(dist, list) or not all(_is_number(v) for v in values + dist):
        raise InputFileError(f"{path}: camera values must be numbers (and 'dist' a list of numbers)")
    if any(not math.isfinite(float(v)) for v in values + dist):
        raise InputFileError(f"{path}: camera values must be finite numbers (found NaN or infinity), fx and fy positive")
    w, h = values[4], values[5]
    if not (float(w).is_integer() and float(h).is_integer() and 0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
        raise InputFileError(f"{path}: width and height must be whole pixel counts in 1..{MAX_IMAGE_SIDE}, "
                             f"got {w}x{h}")
    try:
        camera = Camera(*values, dist)
    except FacecapError as exc:
        raise InputFileError(f"{path}: {exc}") from None
    check_camera(camera, path)
    return camera


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_camera(camera: Camera, source) -> Camera:
    """Plausible intrinsics (:data:`FOCAL_RANGE`, principal point near the image, an OpenCV
    distortion vector that undistorts the image's points to finite ones); an
    :class:`InputFileError` naming ``source`` otherwise."""
    side = max(camera.width, camera.height)
    lo, hi = FOCAL_RANGE
    if not (lo * side <= camera.fx <= hi * side and lo * side <= camera.fy <= hi * side):
        raise InputFileError(f"{source}: focal lengths fx={camera.fx:g}, fy={camera.fy:g} px are implausible "
                             f"for a {camera.width}x{camera.height} image (expected {lo * side:g}–{hi * side:g} "
                             "px); recalibrate with 'python -m solver calibrate'")
    if not (-camera.width <= camera.cx <= 2 * camera.width and -camera.height <= camera.cy <= 2 * camera.height):
        raise InputFileError(f"{source}: principal point ({camera.cx:g}, {camera.cy:g}) lies far outside the "
                             f"{camera.width}x{camera.height} image; check cx, cy")
    if camera.dist.size not in DIST_LENGTHS:
        raise InputFileError(f"{source}: 'dist' has {camera.dist.size} coefficients; OpenCV takes "
                             f"{', '.join(map(str, DIST_LENGTHS[1:]))} (k1, k2, p1, p2[, k3, …]) or none")
    if camera.has_distortion:
        if np.abs(camera.dist).max() > MAX_DIST_COEFF:
            raise InputFileError(f"{source}: distortion coefficients beyond ±{MAX_DIST_COEFF:g} are implausible")
        grid = np.stack(np.meshgrid(np.linspace(0, camera.width - 1, 5),
                                    np.linspace(0, camera.height - 1, 5)), -1).reshape(-1, 2)
        if not np.isfinite(camera.undistort_points(grid)).all():
            raise InputFileError(f"{source}: the distortion coefficients do not undistort the image's "
                                 "points (non-finite result); recalibrate")
    return camera


# ------------------------------------------------------------------------------ calibration
@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate_checkerboard`: the camera, RMS reprojection error, views used."""

    camera: Camera
    rms_px: float
    n_views: int
    n_images: int = 0


def _iter_gray_images(source) -> Iterable[tuple[str, np.ndarray]]:
    """(label, grey image) from a folder, a list of images/paths, or a video file."""
    import cv2

    if isinstance(source, (list, tuple)):
        for k, item in enumerate(source):
            if isinstance(item, np.ndarray):
                img = item
            else:
                check_input_file(item, "calibration image", MAX_NPZ_BYTES)
                img = cv2.imread(str(item), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise InputFileError(f"{item}: cannot read image")
            yield str(k) if isinstance(item, np.ndarray) else str(item), _gray(img)
        return
    path = Path(source)
    if not path.exists():
        raise InputFileError(f"{path}: calibration source not found (give a folder of images or a video)")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not files:
            raise InputFileError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
        yield from _iter_gray_images(files)
        return
    check_input_file(path, "calibration video", MAX_NPZ_BYTES)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputFileError(f"{path}: cannot open as a video")
    try:
        k = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            yield f"{path.name}#{k}", _gray(img)
            k += 1
    finally:
        cap.release()


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    """Inner-corner coordinates (cols·rows, 3) of a checkerboard in its own plane (z = 0)."""
    cols, rows = pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return np.hstack([grid * float(square), np.zeros((cols * rows, 1))]).astype(np.float32)


#: :func:`calibrate_checkerboard` refuses images with a side below this (OpenCV's adaptive threshold
#: raises on a 2×2 one, and no board with 3×3 inner corners is seen in fewer pixels).
MIN_BOARD_IMAGE_SIDE = 16
#: :func:`calibrate_checkerboard`: views of the board whose tilts differ by less than this (degrees)
#: cannot measure the focal length (Zhang's method needs planes at different angles): 8 copies of
#: one board image calibrated with exit 0 to fx = 1707 where the truth is about 310.
MIN_VIEW_SPREAD_DEG = 5.0


def _view_spread_deg(rvecs) -> float:
    """The largest angle (degrees) between the board's normals in two of its views."""
    import cv2

    normals = np.array([cv2.Rodrigues(np.asarray(r, np.float64))[0][:, 2] for r in rvecs])
    cos = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


def calibrate_checkerboard(source, pattern: tuple[int, int] = (9, 6), square: float = 1.0,
                           max_views: int = 40, fix_aspect: bool = False) -> CalibrationResult:
    """Calibrate intrinsics from checkerboard views (OpenCV ``calibrateCamera``).

    ``source``: a folder of images, a list of images (arrays or paths), or a video file (frames are
    sub-sampled evenly to at most ``max_views`` detected boards). ``pattern`` = inner corners
    (columns, rows); ``square`` = square size (its unit is the unit of the extrinsics only).
    """
    import cv2

    obj = board_points(pattern, square)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE
    corners_all, size, n_images = [], None, 0
    for _label, gray in _iter_gray_images(source):
        n_images += 1
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise InputFileError(f"calibration images differ in size ({size} vs {gray.shape[::-1]})")
        if min(gray.shape[:2]) < MIN_BOARD_IMAGE_SIDE:   # OpenCV's thresholding fails on it
            raise InputFileError(f"calibration image {_label} is {gray.shape[1]}x{gray.shape[0]} px: too small "
                                 f"to show a checkerboard (at least {MIN_BOARD_IMAGE_SIDE} px a side)")
        try:
            found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
        except cv2.error as exc:
            raise InputFileError(f"calibration image {_label}: OpenCV could not search it for the "
                                 f"checkerboard ({one_line(str(exc).strip().splitlines()[-1])})") from None
        if found:
            corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
            corners_all.append(corners)
    if n_images == 0:
        raise InputFileError("calibration: no images to read")
    if len(corners_all) < 3:
        raise FacecapError(f"calibration: found the {pattern[0]}x{pattern[1]} checkerboard in only "
                           f"{len(corners_all)} of {n_images} images; need at least 3 (check --pattern: "
                           "inner corners, columns x rows)")
    if len(corners_all) > max_views:
        pick = np.linspace(0, len(corners_all) - 1, max_views).round().astype(int)
        corners_all = [corners_all[i] for i in pick]
    cal_flags = cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect else 0
    rms, K, dist, rvecs, _t = cv2.calibrateCamera([obj] * len(corners_all), corners_all, size, None, None,
                                                  flags=cal_flags)
    spread = _view_spread_deg(rvecs)
    if spread < MIN_VIEW_SPREAD_DEG:
        raise FacecapError(f"calibration: the {len(corners_all)} checkerboard views all show the board at one "
                           f"angle (its tilt varies by {spread:.1f}°), which leaves the focal length unmeasured "
                           f"(it came out as fx={K[0, 0]:.0f}); take the board at different tilts, ±20–45° "
                           "toward each side, in different parts of the image")
    cam = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], size[0], size[1], dist.ravel())
    return CalibrationResult(cam, float(rms), len(corners_all), n_images)
