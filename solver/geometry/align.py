"""Small geometric fits shared by several modules."""

from __future__ import annotations

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None,
            with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Weighted least-squares similarity ``dst ≈ s·R·src + t`` in any dimension (Umeyama 1991;
    Kabsch when ``with_scale=False``); ``R`` is a proper rotation (no reflection).

    Hand-written because OpenCV's 2D/3D estimators are RANSAC-based and unweighted, and SciPy's
    ``Rotation.align_vectors`` has no scale or translation.

    >>> s, R, t = umeyama(np.array([[0., 0], [1, 0], [0, 1]]), np.array([[1., 1], [1, 3], [-1, 1]]))
    >>> round(s, 6), np.round(t, 6).tolist()
    (2.0, [1.0, 1.0])
    >>> np.allclose(R, [[0, -1], [1, 0]])    # (compared, not printed: numpy 2 may print -0.0)
    True
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd((xd * w[:, None]).T @ xs)
    D = np.ones(src.shape[1])
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[-1] = -1.0
    R = U @ np.diag(D) @ Vt
    s = float((S * D).sum() / max(w @ (xs * xs).sum(1), 1e-12)) if with_scale else 1.0
    return s, R, mu_d - s * R @ mu_s
