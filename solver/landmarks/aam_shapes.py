"""Shape and image helpers of the performer AAM (:mod:`solver.landmarks.aam`): Procrustes alignment of
68-point shapes, similarity transforms as complex numbers, training-frame selection, input checks."""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import FacecapError

N_POINTS = 68


# ----------------------------------------------------------------------------- shape utilities

def _check_shapes(landmarks, what: str = "landmarks") -> np.ndarray:
    arr = np.asarray(landmarks, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (N_POINTS, 2):
        raise FacecapError(f"{what} must have shape (T, 68, 2), got {np.shape(landmarks)}")
    return arr


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[complex, complex]:
    """Least-squares similarity ``dst ≈ w·src + t`` in complex form (``w`` = scale·e^{iθ}, no reflection).

    Complex arithmetic keeps this to a handful of vector operations: it runs several times per
    fitting iteration.
    """
    zs = src[:, 0] + 1j * src[:, 1]
    zd = dst[:, 0] + 1j * dst[:, 1]
    ms, md = zs.sum() / len(zs), zd.sum() / len(zd)
    a = zs - ms
    w = np.vdot(a, zd - md) / max(np.vdot(a, a).real, 1e-12)
    return complex(w), complex(md - w * ms)


def _apply_sim(w: complex, t: complex, pts: np.ndarray) -> np.ndarray:
    z = w * (pts[:, 0] + 1j * pts[:, 1]) + t
    out = np.empty((len(z), 2))
    out[:, 0] = z.real
    out[:, 1] = z.imag
    return out


def procrustes_align(shapes: np.ndarray, n_iter: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Generalised Procrustes analysis: ``(aligned (K, 68, 2), mean (68, 2))``, mean centred, norm 1."""
    X = _check_shapes(shapes)
    X = X - X.mean(1, keepdims=True)
    X = X / np.linalg.norm(X, axis=(1, 2), keepdims=True)
    mean = X[0].copy()
    for _ in range(n_iter):
        aligned = np.empty_like(X)
        for k in range(len(X)):
            w, t = _similarity(X[k], mean)
            aligned[k] = _apply_sim(w, t, X[k])
        new = aligned.mean(0)
        new -= new.mean(0)
        new /= np.linalg.norm(new)
        done = np.abs(new - mean).max() < 1e-10
        mean = new
        if done:
            break
    return aligned, mean


def select_training_frames(landmarks: np.ndarray, k: int = 15) -> np.ndarray:
    """Indices of ``k`` diverse frames for training an AAM, sorted.

    Frames are Procrustes-aligned (pose removed) and chosen by farthest-point sampling in shape space,
    starting from the frame nearest the mean shape: the first pick is a typical (near neutral) frame,
    the next ones the most different expressions, so the model covers the performer's extremes.
    Lost frames (NaN) are skipped.
    """
    X = _check_shapes(landmarks)
    valid = np.flatnonzero(np.isfinite(X).all(axis=(1, 2)))
    if len(valid) == 0:
        raise FacecapError("no frame has landmarks: cannot pick training frames")
    k = int(k)
    if k < 1:
        raise FacecapError(f"the number of training frames must be at least 1, got {k}")
    if len(valid) <= k:
        return valid
    aligned, mean = procrustes_align(X[valid])
    flat = aligned.reshape(len(valid), -1)
    first = int(np.argmin(np.linalg.norm(flat - mean.ravel(), axis=1)))
    chosen = [first]
    dist = np.linalg.norm(flat - flat[first], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(flat - flat[nxt], axis=1))
    return np.sort(valid[chosen])


def _mv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrix–vector product without BLAS threads.

    The products in a fitting iteration are a few tens of thousands of multiply-adds: OpenBLAS splits
    them over threads, and with the video decoder and other processes on the same cores the thread
    hand-offs cost more than the arithmetic (measured in benchmarks/bench_aam.py: 2–3× the CPU time
    per frame). NumPy's own einsum loop runs in the calling thread.
    """
    return np.einsum("ij,j->i", a, b) if a.ndim == 2 else np.einsum("i,ij->j", a, b)


def _interocular(points: np.ndarray) -> float:
    return float(np.linalg.norm(points[45] - points[36]))


def _to_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    elif img.ndim != 2:
        raise FacecapError(f"image must be (H, W) grey or (H, W, 3) BGR, got shape {img.shape}")
    return img


def _check_image(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))):
        raise FacecapError(f"image must be (H, W) grey or (H, W, 3) BGR, got shape {img.shape}")
    return img


def check_shape_model(mean: np.ndarray, basis: np.ndarray, sd: np.ndarray, triangles: np.ndarray) -> None:
    """Shapes and finiteness of a stored AAM shape model (``ValueError`` when wrong): mean (68, 2),
    basis (n, 136), sd (n,), triangles (m, 3) of landmark indices, a mean with eyes apart."""
    if mean.shape != (N_POINTS, 2) or basis.ndim != 2 or basis.shape[1] != 2 * N_POINTS or sd.shape != (len(basis),):
        raise ValueError("shape arrays have inconsistent shapes")
    if not (np.isfinite(mean).all() and np.isfinite(basis).all() and np.isfinite(sd).all()):
        raise ValueError("non-finite shape model")
    if (triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0
            or not np.issubdtype(triangles.dtype, np.integer) or triangles.min() < 0 or triangles.max() >= N_POINTS):
        raise ValueError("triangles out of range")
    if not _interocular(mean) > 1e-9:
        raise ValueError("degenerate mean shape")
