"""Rotations in the conventions the pipeline uses: OpenCV axis-angle vectors (``rvec``), unit
quaternions (w, x, y, z) for filtering (:class:`solver.tracking.kalman.PoseKalman`), rotation
matrices, and the head yaw/pitch/roll that Live Link Face and the quality report show.

>>> import numpy as np
>>> q = rvec_to_quat([0.0, 0.3, 0.0])
>>> np.allclose(quat_to_rvec(q), [0.0, 0.3, 0.0]), np.allclose(quat_to_matrix(q), rotation_matrix(np.array([0.0, 0.3, 0.0])))
(True, True)
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def rotation_matrix(w) -> np.ndarray:
    """Rotation matrix exp([w]×) of an axis-angle vector (OpenCV's Rodrigues)."""
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def rvec_to_quat(rvec: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) → unit quaternion (w, x, y, z)."""
    rvec = np.asarray(rvec, dtype=np.float64).ravel()
    angle = float(np.linalg.norm(rvec))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * rvec)]) / np.sqrt(1 + 0.25 * angle ** 2)
    axis = rvec / angle
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def quat_to_rvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) → axis-angle (3,) with angle in [0, π]."""
    q = np.asarray(q, dtype=np.float64).ravel()
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * math.atan2(s, q[0])
    return q[1:] / s * angle


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) → 3×3 rotation matrix."""
    w, x, y, z = np.asarray(q, dtype=np.float64).ravel() / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rvec_to_ypr(rvec: np.ndarray) -> np.ndarray:
    """Head yaw, pitch, roll (radians) from a model→camera rotation, for an ICT-like rig
    (+y up, +z out of the face) seen by an OpenCV camera.

    The head's rotation relative to a frontal view is ``H = F·R`` with ``F = diag(1, −1, −1)``
    (camera axes flipped into model axes); it is decomposed as ``H = Ry(yaw) · Rx(pitch) · Rz(roll)``
    (yaw about +y, pitch about +x, roll about +z of the head).
    """
    return matrix_to_ypr(rotation_matrix(rvec))


def matrix_to_ypr(R: np.ndarray) -> np.ndarray:
    """:func:`rvec_to_ypr` of a model→camera rotation matrix (3, 3)."""
    H = np.diag([1.0, -1.0, -1.0]) @ R
    pitch = np.arcsin(np.clip(-H[1, 2], -1.0, 1.0))
    yaw = np.arctan2(H[0, 2], H[2, 2])
    roll = np.arctan2(H[1, 0], H[1, 1])
    return np.array([yaw, pitch, roll])
