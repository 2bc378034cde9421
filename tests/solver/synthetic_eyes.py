"""Synthetic eyes with a known gaze, drawn with OpenCV (known-answer tests of
:mod:`solver.landmarks.eyes` and :mod:`solver.tracking.gaze`).

A face's 68 landmarks in cm (only the eyes are shaped; the rest is a rounded cloud that only
the head pose uses): eye corners 3 cm apart, lids ±0.5 cm. Each eyeball is an independent ground truth — a
rotation centre 0.5 cm behind the corner midpoint, the iris centre 1 cm from it, iris radius
0.6 cm, pupil 0.25 cm — rendered by projecting the iris and pupil circles (in the plane normal to
the gaze) through a pinhole camera, clipped by the lid polygon, on skin and sclera greys with noise.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)
FRONTAL = np.diag([1.0, -1.0, -1.0])  # rig (+y up, +z out of the face) → camera (y down, z ahead)


def face_landmarks() -> np.ndarray:
    """(68, 3) landmarks in cm; iBUG eye order (36 outer right … 47)."""
    # the other points: a fixed, rounded 3D cloud (so PnP is well posed), not a face
    rng = np.random.default_rng(68)
    L = np.zeros((68, 3))
    L[:, 0] = rng.uniform(-6, 6, 68)
    L[:, 1] = rng.uniform(-8, 4, 68)
    L[:, 2] = 1.5 - 0.08 * L[:, 0] ** 2 - 0.03 * L[:, 1] ** 2
    right = [(-4.5, 0.0), (-3.6, 0.5), (-2.4, 0.5), (-1.5, 0.0), (-2.4, -0.45), (-3.6, -0.45)]
    left = [(1.5, 0.0), (2.4, 0.5), (3.6, 0.5), (4.5, 0.0), (3.6, -0.45), (2.4, -0.45)]
    for k, (x, y) in enumerate(right + left):
        L[36 + k] = (x, y, 0.3 if y != 0 else 0.0)
    return L


def eyeball_centres(L: np.ndarray) -> np.ndarray:
    return np.array([0.5 * (L[36] + L[39]), 0.5 * (L[42] + L[45])]) - np.array([0, 0, 0.5])


def head_pose(yaw_deg: float = 0.0, pitch_deg: float = 0.0, distance: float = 40.0):
    H = (cv2.Rodrigues(np.array([0.0, math.radians(yaw_deg), 0.0]))[0]
         @ cv2.Rodrigues(np.array([math.radians(pitch_deg), 0.0, 0.0]))[0])
    rvec = cv2.Rodrigues(FRONTAL @ H)[0].ravel()
    return rvec, np.array([0.0, 0.0, distance])


def _project(P: np.ndarray, rvec, tvec) -> np.ndarray:
    R = cv2.Rodrigues(np.asarray(rvec, float))[0]
    c = P @ R.T + tvec
    uv = c @ K.T
    return uv[:, :2] / uv[:, 2:3]


def _disc(centre, normal, radius, n=72) -> np.ndarray:
    a = np.cross(normal, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return centre + radius * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)


def gaze_direction(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    return np.array([math.cos(p) * math.sin(y), -math.sin(p), math.cos(p) * math.cos(y)])


def render(gaze_deg, head_deg=(0.0, 0.0), noise: float = 3.0, seed: int = 0, closed=(False, False)):
    """(image BGR, landmarks (68, 2), rvec, tvec, L3d) for per-eye gaze ``[(yaw, pitch), (yaw, pitch)]``
    (degrees, eye 0 the performer's right) under a head turned by ``head_deg`` (yaw, pitch)."""
    L = face_landmarks().copy()
    for e, shut in enumerate(closed):
        if shut:  # lids together: upper and lower points on the corner line
            for k in (1, 2, 4, 5):
                L[36 + 6 * e + k, 1] = 0.02 * (1 if k < 3 else -1)
    rvec, tvec = head_pose(*head_deg)
    pts = _project(L, rvec, tvec)
    img = np.full((SIZE[1], SIZE[0]), 170, np.uint8)
    for e in range(2):
        lids = np.round(pts[36 + 6 * e: 42 + 6 * e] * 16).astype(np.int32)
        mask = np.zeros_like(img)
        cv2.fillPoly(mask, [lids], 255, lineType=cv2.LINE_AA, shift=4)
        eye = np.full_like(img, 225)
        g = gaze_direction(*gaze_deg[e])
        centre = eyeball_centres(face_landmarks())[e] + 1.0 * g
        for radius, grey in ((0.6, 95), (0.25, 30)):
            ring = np.round(_project(_disc(centre, g, radius), rvec, tvec) * 16).astype(np.int32)
            cv2.fillPoly(eye, [ring], grey, lineType=cv2.LINE_AA, shift=4)
        m = mask.astype(np.float32) / 255.0
        img = (img * (1 - m) + eye * m).astype(np.uint8)
    rng = np.random.default_rng(seed)
    img = np.clip(cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.8) + rng.normal(0, noise, img.shape),
                  0, 255).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), pts, rvec, tvec, L
