"""Head pose by Perspective-n-Point (paper, "Camera Calibration for Facial Projection").

RANSAC (``cv2.solvePnPRansac``) rejects gross landmark errors, then Levenberg–Marquardt
(``cv2.solvePnPRefineLM``) refines on the inliers. When a previous pose is available the tracker
can warm-start instead (``SOLVEPNP_ITERATIVE`` with the extrinsic guess), which is faster and stays
on the same local minimum frame to frame.

Model space of the rig is whatever the rig uses (ICT: cm, +y up, +z out of the face); camera
space is OpenCV's (+x right, +y down, +z forward), so a frontal face has R ≈ diag(1, −1, −1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..geometry.camera import Camera


@dataclass
class PoseEstimate:
    """``rvec`` (3,) axis-angle and ``tvec`` (3,) mapping model → camera; inlier indices; success."""

    rvec: np.ndarray
    tvec: np.ndarray
    ok: bool = True
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def project(points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection (no distortion) of model points (n, 3) → pixels (n, 2)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    cam = points @ R.T + np.asarray(tvec, dtype=np.float64).ravel()
    uv = cam[:, :2] / cam[:, 2:3]
    return uv * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def solve_pnp(object_points: np.ndarray, image_points: np.ndarray, camera: Camera,
              rvec0: np.ndarray | None = None, tvec0: np.ndarray | None = None,
              ransac: bool = True, threshold_px: float = 6.0, iterations: int = 100,
              confidence: float = 0.99, refine: bool = True, dist: np.ndarray | None = None) -> PoseEstimate:
    """Pose of ``object_points`` (n, 3) seen at ``image_points`` (n, 2).

    With ``ransac``: RANSAC (threshold ``threshold_px``) then LM refinement on the inliers. Without:
    one ``SOLVEPNP_ITERATIVE`` solve, warm-started from ``rvec0``/``tvec0`` if given. ``dist``
    defaults to the camera's distortion; pass zeros when the points are already undistorted.

    Parameters
    ----------
    object_points : ndarray, shape (n, 3)
        Model points (the rig's landmark vertices), rig units.
    image_points : ndarray, shape (n, 2)
        Their pixels.
    camera : Camera
        Intrinsics.
    rvec0, tvec0 : ndarray, shape (3,), optional
        A starting pose (the previous frame's).
    ransac : bool, default True
        Reject gross outliers first (``cv2.solvePnPRansac``).
    threshold_px, iterations, confidence : float, int, float
        RANSAC's inlier threshold, iteration cap and confidence.
    refine : bool, default True
        Levenberg–Marquardt refinement on the inliers (``cv2.solvePnPRefineLM``).
    dist : ndarray, optional
        Distortion coefficients (default the camera's).

    Returns
    -------
    PoseEstimate
        ``rvec``, ``tvec``, ``ok`` (False: no pose from these points) and the inlier indices.
    """
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 3)
    img = np.ascontiguousarray(image_points, dtype=np.float64).reshape(-1, 2)
    failed = PoseEstimate(np.zeros(3), np.zeros(3), False)
    guess = rvec0 is not None and tvec0 is not None
    if not (np.isfinite(obj).all() and np.isfinite(img).all() and len(obj) >= 4) or (
            guess and not (np.isfinite(rvec0).all() and np.isfinite(tvec0).all())):
        return failed  # OpenCV asserts (cv2.error) on non-finite input: no pose, the frame is lost
    try:
        return _solve_pnp(obj, img, camera, rvec0, tvec0, ransac, threshold_px, iterations, confidence,
                          refine, dist)
    except cv2.error:  # degenerate geometry (collinear points, a singular scale)
        return failed


def _solve_pnp(obj, img, camera, rvec0, tvec0, ransac, threshold_px, iterations, confidence, refine,
               dist) -> PoseEstimate:
    K = camera.K
    d = camera.dist if dist is None else np.asarray(dist, dtype=np.float64)
    d = d if d.size else None
    guess = rvec0 is not None and tvec0 is not None
    r0 = np.array(rvec0, dtype=np.float64).reshape(3, 1) if guess else None
    t0 = np.array(tvec0, dtype=np.float64).reshape(3, 1) if guess else None
    all_idx = np.arange(len(obj))
    if ransac:
        ok, r, t, inl = cv2.solvePnPRansac(obj, img, K, d, r0, t0, useExtrinsicGuess=guess,
                                           iterationsCount=iterations, reprojectionError=threshold_px,
                                           confidence=confidence, flags=cv2.SOLVEPNP_ITERATIVE)
        inliers = all_idx if inl is None else inl.ravel()
        if not ok or len(inliers) < 6:
            return PoseEstimate(np.zeros(3), np.zeros(3), False, inliers)
    else:
        ok, r, t = cv2.solvePnP(obj, img, K, d, r0, t0, useExtrinsicGuess=guess, flags=cv2.SOLVEPNP_ITERATIVE)
        inliers = all_idx
        if not ok:
            return PoseEstimate(np.zeros(3), np.zeros(3), False, inliers)
    if refine:
        r, t = cv2.solvePnPRefineLM(obj[inliers], img[inliers], K, d, r, t)
    r, t = r.ravel(), t.ravel()
    if not (np.isfinite(r).all() and np.isfinite(t).all()) or t[2] <= 0:
        return PoseEstimate(np.zeros(3), np.zeros(3), False, inliers)
    return PoseEstimate(r, t, True, inliers)


