"""Iris / pupil centres per frame, for gaze (:mod:`solver.tracking.gaze`).

A frame's *eyes* are a (2, 3) array ``[[x, y, confidence], [x, y, confidence]]`` in pixels (0-based,
like the landmarks): row :data:`RIGHT` is the performer's right eye (iBUG points 36–41, on the image's
left in an unmirrored video), row :data:`LEFT` the performer's left eye (42–47). A row of NaN is an
eye with no centre (closed, or no iris found); confidence is in 0..1.

Two ways to find them:

* **MediaPipe** (:func:`eyes_from_mediapipe`): the refined Face Mesh has 10 iris points; 468 is the
  centre of the performer's right iris (469–472 around it), 473 the left one (474–477). Checked on
  ``single_face.mp4``: 468 lies within 2 px of the centroid of iBUG 36–41. MediaPipe gives no
  per-point score, so the confidence is 1 for an open eye.
* **From the image** (:func:`locate_pupil`, any landmark source, used for dlib, which has no iris
  model): gradient-based eye-centre localisation (F. Timm and E. Barth, "Accurate eye centre
  localisation by means of gradients", VISAPP 2011). The centre ``c`` maximises the mean of
  ``max(0, d_i·g_i)²`` over the image gradients ``g_i`` (unit vectors) of the eye region, with ``d_i``
  the unit vector from ``c`` to the gradient's pixel, weighted by the darkness at ``c``: the point
  that most gradients point away from, i.e. the centre of the dark round iris. Hand-written (OpenCV
  has no implementation; it is ~30 lines of NumPy) and restricted to the lid contour, so the lid
  edges and brows do not vote; the confidence is that mean (1 for a perfect dark disc).

Either way an eye is dropped when it is closed: its eye aspect ratio (Soukupová and Čech 2016,
``(|p1−p5| + |p2−p4|) / (2 |p0−p3|)`` of the six lid points) below :data:`CLOSED_EAR`.
"""

from __future__ import annotations

import cv2
import numpy as np

RIGHT, LEFT = 0, 1
#: iBUG-68 indices of each eye's six lid points, in iBUG order (outer corner, 2 upper, inner corner,
#: 2 lower for the right eye; inner corner first for the left eye).
EYE_POINTS = (np.arange(36, 42), np.arange(42, 48))
#: MediaPipe Face Mesh iris centres (refine_landmarks / Tasks model: 478 points).
MEDIAPIPE_IRIS = (468, 473)
#: An eye whose aspect ratio is below this is closed: no centre. Open eyes measure 0.25–0.35 and
#: a full blink < 0.1; looking down narrows the lids to ~0.18, which must still count as open.
CLOSED_EAR = 0.15
#: Timm & Barth work on an eye region scaled to a fixed size; the eye's corner-to-corner width is
#: resampled to this many pixels (their 50 px for the whole eye box).
EYE_WIDTH_PX = 40.0


def no_eyes() -> np.ndarray:
    """A (2, 3) eyes array with neither eye."""
    return np.full((2, 3), np.nan)


def eye_aspect_ratio(lids: np.ndarray) -> float:
    """Eye aspect ratio of one eye's six iBUG lid points (6, 2)."""
    p = np.asarray(lids, dtype=np.float64)
    width = float(np.linalg.norm(p[0] - p[3]))
    if not width > 0:
        return 0.0
    return float((np.linalg.norm(p[1] - p[5]) + np.linalg.norm(p[2] - p[4])) / (2.0 * width))


def _open_eyes(points: np.ndarray, threshold: float) -> tuple[bool, bool]:
    return tuple(eye_aspect_ratio(points[idx]) >= threshold for idx in EYE_POINTS)  # type: ignore[return-value]


def eyes_from_mediapipe(raw: np.ndarray, points68: np.ndarray,
                        closed_ear: float = CLOSED_EAR) -> np.ndarray:
    """Eyes (2, 3) from MediaPipe's 478 points (pixels) and the 68 iBUG points reduced from them."""
    out = no_eyes()
    if raw is None or raw.shape[0] < 478:
        return out
    for e, is_open in enumerate(_open_eyes(points68, closed_ear)):
        if is_open:
            out[e] = (*raw[MEDIAPIPE_IRIS[e]], 1.0)
    return out


def _eye_patch(gray: np.ndarray, lids: np.ndarray):
    """The eye region scaled so the eye is :data:`EYE_WIDTH_PX` wide: (patch float32, lid points in
    patch pixels, scale, origin), or None when the region leaves the image."""
    width = float(np.linalg.norm(lids[0] - lids[3]))
    if not width > 2.0:
        return None
    margin = 0.25 * width
    x0, y0 = np.floor(lids.min(axis=0) - margin).astype(int)
    x1, y1 = np.ceil(lids.max(axis=0) + margin).astype(int)
    h, w = gray.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    s = EYE_WIDTH_PX / width
    crop = gray[y0:y1 + 1, x0:x1 + 1].astype(np.float32)
    patch = cv2.resize(crop, (max(int(round(crop.shape[1] * s)), 8), max(int(round(crop.shape[0] * s)), 8)),
                       interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    sx, sy = patch.shape[1] / crop.shape[1], patch.shape[0] / crop.shape[0]
    # pixel centres: patch pixel u covers crop pixels around (u + 0.5) / s − 0.5
    local = (lids - (x0, y0) + 0.5) * (sx, sy) - 0.5
    return patch, local, (sx, sy), (x0, y0)


def _timm_barth(patch: np.ndarray, mask_votes: np.ndarray, mask_centres: np.ndarray):
    """Best centre (x, y) in patch pixels (sub-pixel) and its objective (mean squared cosine)."""
    smooth = cv2.GaussianBlur(patch, (0, 0), 1.0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    inside = mag[mask_votes]
    if inside.size < 8:
        return None
    # Timm & Barth's dynamic threshold (0.3 σ above the mean) keeps the strong edges only
    keep = mask_votes & (mag > inside.mean() + 0.3 * inside.std()) & (mag > 1e-3)
    vy, vx = np.nonzero(keep)
    if vx.size < 8:
        return None
    g = np.stack([gx[keep], gy[keep]], axis=1) / mag[keep][:, None]
    cy, cx = np.nonzero(mask_centres)
    if cx.size == 0:
        return None
    dx = vx[None, :] - cx[:, None].astype(np.float32)
    dy = vy[None, :] - cy[:, None].astype(np.float32)
    norm = np.hypot(dx, dy)
    norm[norm == 0] = np.inf
    dot = np.maximum((dx * g[:, 0] + dy * g[:, 1]) / norm, 0.0)
    score = (dot * dot).mean(axis=1)
    darkness = 255.0 - cv2.GaussianBlur(patch, (0, 0), 2.0)[cy, cx]
    objective = score * np.maximum(darkness, 0.0)
    k = int(np.argmax(objective))
    best = np.array([cx[k], cy[k]], dtype=np.float64)
    # sub-pixel: a parabola through the objective's neighbours on each axis
    grid = np.full(patch.shape, -np.inf, dtype=np.float64)
    grid[cy, cx] = objective
    for axis, step in ((0, (0, 1)), (1, (1, 0))):
        r, c = int(cy[k]), int(cx[k])
        a = grid[r - step[0], c - step[1]] if r - step[0] >= 0 and c - step[1] >= 0 else -np.inf
        b = (grid[r + step[0], c + step[1]] if r + step[0] < grid.shape[0] and c + step[1] < grid.shape[1]
             else -np.inf)
        if np.isfinite(a) and np.isfinite(b):
            den = a - 2.0 * grid[r, c] + b
            if den < 0:
                best[axis] += float(np.clip(0.5 * (a - b) / den, -0.5, 0.5))
    return best, float(score[k])


def locate_pupil(gray: np.ndarray, lids: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre (x, y) in image pixels of the pupil inside one eye's six lid points, and a confidence
    (0..1), by Timm & Barth's gradient method (module docstring); None when nothing is found."""
    region = _eye_patch(gray, np.asarray(lids, dtype=np.float64))
    if region is None:
        return None
    patch, local, (sx, sy), (x0, y0) = region
    poly = np.round(local).astype(np.int32)
    inside = np.zeros(patch.shape, np.uint8)
    cv2.fillConvexPoly(inside, cv2.convexHull(poly), 1)
    # votes from the lid opening grown by 2 px (the iris edge touches the lids), centres inside it
    votes = cv2.erode(inside, np.ones((5, 5), np.uint8)).astype(bool)
    found = _timm_barth(patch, votes, inside.astype(bool))
    if found is None:
        return None
    (u, v), conf = found
    return np.array([(u + 0.5) / sx - 0.5 + x0, (v + 0.5) / sy - 0.5 + y0]), conf


def eyes_from_image(image: np.ndarray, points68: np.ndarray, closed_ear: float = CLOSED_EAR) -> np.ndarray:
    """Eyes (2, 3) located in the image inside the 68 landmarks' lid contours (closed eyes dropped)."""
    out = no_eyes()
    if image is None or points68 is None:
        return out
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    for e, is_open in enumerate(_open_eyes(points68, closed_ear)):
        if not is_open:
            continue
        found = locate_pupil(gray, points68[EYE_POINTS[e]])
        if found is not None:
            out[e] = (*found[0], found[1])
    return out
