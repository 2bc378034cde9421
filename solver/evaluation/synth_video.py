"""Synthetic expressive face videos with exact landmarks, made by warping one real photo.

A photo with 68 annotated iBUG landmarks is warped (piecewise-affine, :mod:`solver.geometry.warp`) through a
sequence of landmark configurations: an expression offset per frame plus a small head motion
(similarity transform). A ring of points around the face moves rigidly with the head and the frame
border stays fixed, so the background warps smoothly and the deformation stays on the face. The true
landmarks of every frame are known exactly, which makes the video a ground truth for landmark
detectors and the AAM (see ``benchmarks/bench_aam.py``).

Expression offsets come from either

* :func:`procedural_expression_offsets` — built in, needs no data: jaw open, smile, pucker, brow raise,
  frown, blinks/winks, mouth and jaw sideways, lip stretch as parametric displacements of the 68 points
  in a face-aligned frame scaled by the inter-ocular distance, keyed randomly and blended smoothly; or
* :func:`rig_expression_offsets` — a blendshape rig's landmark deltas (e.g. ICT-FaceKit driven by a
  Live Link Face take) projected frontally and carried into the photo by a similarity transform.

Caveat: the warp is the same piecewise-affine family an AAM uses, and texture never changes except by
the optional photometric variation, noise and blur — real faces wrinkle, shade and show teeth.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import atomic_path
from ..geometry.align import umeyama
from ..geometry.warp import delaunay_triangles, face_ring_points, frame_border_points, warp_fast
from ..landmarks.eyes import EYE_POINTS

OUTER_EYE = (36, 45)
_JAW = np.arange(17)


# ----------------------------------------------------------------------------- geometry helpers

def interocular(points: np.ndarray) -> float:
    """Distance between the outer eye corners (iBUG 36 and 45)."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(p[OUTER_EYE[1]] - p[OUTER_EYE[0]]))


def face_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(origin, ex, ey, d)``: eye midpoint, unit axis along the eyes, unit axis down the face, IOD."""
    p = np.asarray(points, dtype=np.float64)
    ex = p[45] - p[36]
    d = float(np.linalg.norm(ex))
    if not np.isfinite(d) or d < 1.0:
        raise FacecapError("landmarks: the outer eye corners (points 36 and 45) coincide or are missing")
    ex = ex / d
    ey = np.array([-ex[1], ex[0]])  # image y points down, so this is "down the face"
    return 0.5 * (p[36] + p[45]), ex, ey, d


def frame_face(image: np.ndarray, landmarks68: np.ndarray, size: tuple[int, int] = (640, 360),
               iod: float = 80.0, centre: tuple[float, float] = (0.5, 0.45)) -> tuple[np.ndarray, np.ndarray]:
    """Rescale and crop ``image`` to ``size`` (width, height) with the face's IOD at ``iod`` pixels.

    Returns ``(image, landmarks)`` in the new frame. Downscaling uses area averaging (no aliasing).
    """
    pts = np.asarray(landmarks68, dtype=np.float64)
    scale = iod / interocular(pts)
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=interp)
    # pixel centres: x_new = (x + 0.5)·scale − 0.5
    p = (pts + 0.5) * scale - 0.5
    c = 0.5 * (p.min(0) + p.max(0))
    shift = np.array([size[0] * centre[0], size[1] * centre[1]]) - c
    M = np.array([[1, 0, shift[0]], [0, 1, shift[1]]], dtype=np.float64)
    out = cv2.warpAffine(small, M, (int(size[0]), int(size[1])), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT)
    return out, p + shift


# ----------------------------------------------------------------------------- expression models

def _channel_fields(points: np.ndarray) -> dict[str, np.ndarray]:
    """Unit displacement fields (68, 2) in face units (x along the eyes, y down) per expression."""
    p = np.asarray(points, dtype=np.float64)
    o, ex, ey, d = face_axes(p)
    local = np.c_[(p - o) @ ex, (p - o) @ ey] / d  # landmarks in face units

    def field(entries: dict) -> np.ndarray:
        f = np.zeros((68, 2))
        for idx, v in entries.items():
            f[list(np.atleast_1d(idx))] += v
        return f

    prof = np.sin(np.pi * _JAW / 16.0) ** 1.5  # 0 at the ears, 1 at the chin
    jaw = np.zeros((68, 2))
    jaw[_JAW, 1] = 0.30 * prof
    jaw[[55, 56, 57, 58, 59], 1] += [0.17, 0.23, 0.25, 0.23, 0.17]
    jaw[[65, 66, 67], 1] += [0.22, 0.24, 0.22]
    jaw[[48, 54, 60, 64], 1] += 0.10
    jaw[[48, 60], 0] += 0.02
    jaw[[54, 64], 0] -= 0.02
    jaw[[50, 51, 52, 61, 62, 63], 1] -= 0.01
    jaw[[31, 32, 33, 34, 35], 1] += 0.005

    smile = field({(48, 60): [-0.08, -0.05], (54, 64): [0.08, -0.05], (49, 59): [-0.04, -0.025],
                   (53, 55): [0.04, -0.025], (50, 58, 61, 67): [-0.015, -0.01],
                   (52, 56, 63, 65): [0.015, -0.01], (40, 41, 46, 47): [0.0, -0.015],
                   (3, 4): [-0.012, 0.0], (12, 13): [0.012, 0.0], (31,): [-0.01, -0.01],
                   (35,): [0.01, -0.01]})
    pucker = field({(48, 60): [0.07, 0.0], (54, 64): [-0.07, 0.0], (49, 59): [0.035, 0.0],
                    (53, 55): [-0.035, 0.0], (50, 51, 52): [0.0, -0.015], (56, 57, 58): [0.0, 0.02],
                    (61, 62, 63): [0.0, 0.01], (65, 66, 67): [0.0, -0.005]})
    brow = field({(17, 26): [0.0, -0.07], (18, 25): [0.0, -0.09], (19, 20, 23, 24): [0.0, -0.11],
                  (21, 22): [0.0, -0.10], (37, 38, 43, 44): [0.0, -0.012]})
    frown = field({(20,): [0.02, 0.04], (21,): [0.035, 0.055], (22,): [-0.035, 0.055],
                   (23,): [-0.02, 0.04], (19, 24): [0.0, 0.02], (37, 38, 43, 44): [0.0, 0.01]})
    mouth_side = np.zeros((68, 2))
    mouth_side[48:68, 0] = 0.06
    mouth_side[[54, 64], 0] += 0.02  # the leading corner stretches
    jaw_side = np.zeros((68, 2))
    jaw_side[_JAW, 0] = 0.06 * prof
    jaw_side[[55, 56, 57, 58, 59, 65, 66, 67], 0] = 0.045
    stretch = field({(48, 60): [-0.06, 0.01], (54, 64): [0.06, 0.01], (49, 59): [-0.03, 0.0],
                     (53, 55): [0.03, 0.0], (50, 51, 52): [0.0, 0.012], (56, 57, 58): [0.0, -0.012],
                     (5, 6): [-0.01, 0.0], (10, 11): [0.01, 0.0]})
    blink_r = np.zeros((68, 2))  # image-left eye, performer's right (36–41)
    blink_r[[37, 38]] = 0.9 * (local[[41, 40]] - local[[37, 38]])
    blink_r[[40, 41], 1] = -0.01
    blink_l = np.zeros((68, 2))  # image-right eye, performer's left (42–47)
    blink_l[[43, 44]] = 0.9 * (local[[47, 46]] - local[[43, 44]])
    blink_l[[46, 47], 1] = -0.01
    return dict(jaw_open=jaw, smile=smile, pucker=pucker, brow_raise=brow, frown=frown,
                mouth_side=mouth_side, jaw_side=jaw_side, stretch=stretch,
                blink_right=blink_r, blink_left=blink_l)


EXPRESSION_CHANNELS = ("jaw_open", "smile", "pucker", "brow_raise", "frown", "mouth_side",
                       "jaw_side", "stretch", "blink_right", "blink_left")
_SIGNED = {"mouth_side", "jaw_side"}


def _smooth_keys(n_frames: int, rng: np.random.Generator, hold: tuple[int, int] = (10, 22)
                 ) -> np.ndarray:
    """Random expression weights ``(T, C)``: keyed poses blended with a smoothstep."""
    chans = [c for c in EXPRESSION_CHANNELS if not c.startswith("blink")]
    keys_t, keys_w = [0], [np.zeros(len(chans))]
    t = 0
    while t < n_frames:
        t += int(rng.integers(hold[0], hold[1] + 1))
        w = np.zeros(len(chans))
        if rng.random() > 0.12:  # sometimes return to neutral
            active = rng.choice(len(chans), size=int(rng.integers(1, 4)), replace=False)
            w[active] = rng.uniform(0.35, 1.0, size=len(active))
            for i in active:
                if chans[i] in _SIGNED and rng.random() < 0.5:
                    w[i] = -w[i]
            if chans.index("smile") in active and chans.index("pucker") in active:
                w[chans.index("pucker")] = 0.0  # contradictory
        keys_t.append(t)
        keys_w.append(w)
    kt = np.array(keys_t, dtype=np.float64)
    kw = np.array(keys_w)
    frames = np.arange(n_frames, dtype=np.float64)
    seg = np.clip(np.searchsorted(kt, frames, side="right") - 1, 0, len(kt) - 2)
    u = (frames - kt[seg]) / (kt[seg + 1] - kt[seg])
    u = u * u * (3 - 2 * u)
    weights = kw[seg] * (1 - u)[:, None] + kw[seg + 1] * u[:, None]
    # blinks: short events on both eyes, sometimes a wink
    blinks = np.zeros((n_frames, 2))
    t = int(rng.integers(5, 40))
    while t < n_frames:
        length = int(rng.integers(4, 8))
        shape = np.sin(np.linspace(0, np.pi, length)) ** 0.7
        which = [0, 1] if rng.random() < 0.75 else [int(rng.integers(0, 2))]
        amp = rng.uniform(0.6, 1.0)
        end = min(n_frames, t + length)
        for e in which:
            blinks[t:end, e] = np.maximum(blinks[t:end, e], amp * shape[:end - t])
        t += int(rng.integers(25, 90))
    return np.c_[weights, blinks]


def procedural_expression_offsets(landmarks68: np.ndarray, n_frames: int, seed: int = 0,
                                  scale: float = 1.0) -> np.ndarray:
    """Expression offsets ``(T, 68, 2)`` in pixels for a face with these neutral landmarks.

    Needs no data: ten parametric expression channels (see :data:`EXPRESSION_CHANNELS`) keyed at random
    every 10–22 frames (1–3 channels at a time, weights 0.35–1) and blended smoothly, plus blinks.
    Displacements scale with the inter-ocular distance and follow the face's in-plane orientation.
    """
    pts = np.asarray(landmarks68, dtype=np.float64)
    _, ex, ey, d = face_axes(pts)
    fields = _channel_fields(pts)
    basis = np.stack([fields[c] for c in EXPRESSION_CHANNELS])  # (C, 68, 2) face units
    rng = np.random.default_rng(seed)
    w = _smooth_keys(int(n_frames), rng) * scale
    local = np.tensordot(w, basis, axes=1)  # (T, 68, 2)
    return d * (local[..., :1] * ex + local[..., 1:] * ey)


def rig_expression_offsets(rig, weights: np.ndarray, landmarks68: np.ndarray,
                           rotation: np.ndarray | None = None) -> np.ndarray:
    """Expression offsets ``(T, 68, 2)`` in pixels from a rig's landmark deltas driven by ``weights``.

    The rig's 68 landmark vertices are projected frontally (x right, y down = −rig y) and carried onto
    the photo by the similarity that best maps the projected neutral onto ``landmarks68``.
    ``rotation`` (3, 3), for a face seen turned: the rig (y up, z out of the face) is first rotated
    by it, so the offsets are foreshortened as the face's own are.
    """
    neutral, deltas = rig.landmark_basis()
    if rotation is not None:
        R = np.asarray(rotation, np.float64)
        neutral, deltas = neutral @ R.T, deltas @ R.T
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != deltas.shape[0]:
        raise FacecapError(f"rig weights must be (T, {deltas.shape[0]}), got {w.shape}")
    flip = np.array([1.0, -1.0])
    s, R, _ = umeyama(neutral[:, :2] * flip, landmarks68)
    d2 = deltas[..., :2] * flip  # (N, 68, 2)
    local = np.tensordot(w, d2, axes=1)  # (T, 68, 2)
    return s * local @ R.T


def photo_head_rotation(rig, landmarks68: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """The head's rotation (3, 3) in a photo, in the rig's frame (y up, z out of the face), for
    :func:`rig_expression_offsets`: ``cv2.solvePnP`` of the rig's neutral landmark vertices (the
    jaw line left out: on a photo it follows the silhouette) onto ``landmarks68``, with the camera
    :meth:`Camera.guess <solver.geometry.camera.Camera.guess>` makes for ``image_size`` (w, h).
    A frontal face gives about the identity; a face turned 3/4 its turn, so the rig's offsets are
    foreshortened as that face's own would be."""
    from ..geometry.camera import Camera

    neutral, _ = rig.landmark_basis()
    cam = Camera.guess(*image_size)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]], np.float64)
    obj = neutral[17:] - neutral[17:].mean(0)
    img = np.asarray(landmarks68, np.float64)[17:]
    # start from a frontal face (the model turned 180° about x into OpenCV's camera) at the
    # distance its size suggests
    span = np.ptp(obj[:, 0]) / max(np.ptp(img[:, 0]), 1e-6)
    rvec, tvec = np.array([np.pi, 0.0, 0.0]), np.array([0.0, 0.0, cam.fx * span])
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, rvec.reshape(3, 1), tvec.reshape(3, 1), True,
                                  cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise FacecapError("the head pose of the photo could not be estimated from its landmarks")
    R_cv = cv2.Rodrigues(rvec)[0]
    return np.diag([1.0, -1.0, -1.0]) @ R_cv   # back to image x right, y up, z towards the viewer


def livelink_rig_offsets(rig, take, landmarks68: np.ndarray, n_frames: int,
                         step: int | None = None) -> np.ndarray:
    """Expression offsets ``(n_frames, 68, 2)`` from a Live Link Face take driving a rig.

    ``take`` is a :class:`solver.retarget.livelink.Take` or a CSV path; its ARKit channels are mapped onto the
    rig's shapes by name (:func:`solver.names.map_shape_names`), clipped to [0, 1], and every
    ``step``-th row is used (default: spread ``n_frames`` rows over the whole take, so a
    range-of-motion take shows its whole range).
    """
    from ..retarget.livelink import read_livelink_csv
    from ..names import map_shape_names

    if not hasattr(take, "weights"):
        take = read_livelink_csv(take)
    w = np.clip(map_shape_names(take.names, rig.names).apply(take.weights), 0.0, 1.0)
    step = max(1, len(w) // int(n_frames)) if step is None else int(step)
    w = w[::step][:n_frames]
    if len(w) < n_frames:
        raise FacecapError(f"the take has only {len(w)} rows at step {step}; "
                           f"{n_frames} frames were asked for")
    return rig_expression_offsets(rig, w, landmarks68)


def head_motion(n_frames: int, rng: np.random.Generator, amount: float = 1.0) -> np.ndarray:
    """Per-frame ``(angle rad, log scale, tx, ty)`` ``(T, 4)``; translations in IOD units.

    Sums of two slow sinusoids per parameter: about ±5°, ±4 % scale, ±0.25 IOD sideways.
    """
    t = np.arange(n_frames, dtype=np.float64)
    amp = np.array([np.deg2rad(5.0), 0.04, 0.25, 0.15]) * amount
    out = np.zeros((n_frames, 4))
    for k in range(4):
        for _ in range(2):
            period = rng.uniform(40, 140)
            out[:, k] += 0.5 * amp[k] * np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))
    return out - out[:1]  # start at the photo's pose


def _apply_similarity(points: np.ndarray, centre: np.ndarray, motion: np.ndarray, d: float) -> np.ndarray:
    ang, logs, tx, ty = motion
    c, s = np.cos(ang), np.sin(ang)
    R = np.exp(logs) * np.array([[c, -s], [s, c]])
    return (points - centre) @ R.T + centre + d * np.array([tx, ty])


# ----------------------------------------------------------------------------- rendering

def _as_bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise FacecapError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {img.shape}")
    if img.shape[2] == 4:
        img = img[..., :3]
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def expression_frames(image: np.ndarray, landmarks68: np.ndarray, n_frames: int, seed: int = 0,
                      offsets: np.ndarray | None = None, head_amount: float = 1.0,
                      expression_scale: float = 1.0, photometric: float = 0.0,
                      noise_sigma: float = 0.0, blur_sigma: float = 0.0, warp: str = "pwa",
                      eyelids: bool = False) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield ``(frame BGR uint8, true landmarks (68, 2))`` for each synthetic frame.

    ``offsets`` (T, 68, 2) pixel expression offsets (default: :func:`procedural_expression_offsets`).
    ``warp``: ``"pwa"`` — piecewise-affine over the Delaunay mesh of the landmarks, ring and border
    (the AAM's own warp family); ``"smooth"`` — a thin-plate spline through the same points, applied
    as a piecewise-affine warp over a fine mesh (a lattice every 0.12 IOD inside the face ring, moved
    by the spline), so texture inside each landmark triangle bends non-affinely, as the AAM cannot
    model exactly. The landmarks are mesh vertices either way, so they stay exact.
    ``photometric`` (0–1) scales a per-frame gain, bias and left–right lighting gradient;
    ``noise_sigma`` adds Gaussian pixel noise (grey levels); ``blur_sigma`` a Gaussian blur (pixels).
    ``eyelids``: draw closing eyes as lids (:func:`shade_closed_eyelids`); the warp alone only
    squashes the open eye into a dark slit, which detectors read as a half-open eye.
    """
    img = _as_bgr(image)
    if warp not in ("pwa", "smooth"):
        raise FacecapError(f"warp must be 'pwa' or 'smooth', got {warp!r}")
    pts = np.asarray(landmarks68, dtype=np.float64)
    if pts.shape != (68, 2) or not np.isfinite(pts).all():
        raise FacecapError(f"landmarks68 must be 68 finite (x, y) points, got shape {pts.shape}")
    n_frames = int(n_frames)
    if n_frames < 1:
        raise FacecapError(f"n_frames must be at least 1, got {n_frames}")
    h, w = img.shape[:2]
    rng = np.random.default_rng(seed)
    if offsets is None:
        offsets = procedural_expression_offsets(pts, n_frames, seed=seed, scale=expression_scale)
    else:
        offsets = np.asarray(offsets, dtype=np.float64) * expression_scale
        if offsets.shape != (n_frames, 68, 2):
            raise FacecapError(f"offsets must be ({n_frames}, 68, 2), got {offsets.shape}")
    motion = head_motion(n_frames, rng, head_amount)
    _, _, _, d = face_axes(pts)
    centre = pts.mean(0)
    ring = face_ring_points(pts, scale=1.7, n=18)
    border = frame_border_points(w, h, per_side=4)
    src = np.vstack([pts, ring, border])
    if warp == "smooth":
        grid = _interior_grid(pts, ring, d)
        src_all = np.vstack([src, grid])
        tris = delaunay_triangles(src_all)
    else:
        tris = delaunay_triangles(src)
    inner_gap0 = inner_lip_gap(pts)
    eye_gaps0 = eye_gaps(pts)
    skin = lid_colours(img, pts) if eyelids else None
    xs = (np.arange(w) - w / 2) / w
    for t in range(n_frames):
        face = _apply_similarity(pts + offsets[t], centre, motion[t], d)
        ring_t = _apply_similarity(ring, centre, motion[t], d)
        dst = np.vstack([face, ring_t, border])
        if warp == "smooth":
            dst_all = np.vstack([dst, _smooth_vertices(src, dst, grid)])
            frame = warp_fast(img, src_all, dst_all, tris, (h, w)).astype(np.float32)
        else:
            frame = warp_fast(img, src, dst, tris, (h, w)).astype(np.float32)
        darken_open_mouth(frame, face, inner_gap0, d)
        if eyelids:
            shade_closed_eyelids(frame, face, eye_gaps0, skin)
        if photometric > 0:
            gain = 1.0 + photometric * rng.uniform(-0.15, 0.15)
            bias = photometric * rng.uniform(-12, 12)
            grad = photometric * rng.uniform(-0.2, 0.2)
            frame = frame * (gain + grad * xs)[None, :, None] + bias
        if blur_sigma > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), blur_sigma)
        if noise_sigma > 0:
            frame = frame + noise_sigma * rng.standard_normal(size=frame.shape, dtype=np.float32)
        yield np.clip(frame + 0.5, 0, 255).astype(np.uint8), face


def inner_lip_gap(points: np.ndarray) -> float:
    """Mean distance (pixels) between the upper and lower inner lip points (iBUG 61–63, 67–65)."""
    p = np.asarray(points, np.float64)
    return float(np.linalg.norm(p[[61, 62, 63]] - p[[67, 66, 65]], axis=1).mean())


def darken_open_mouth(frame: np.ndarray, points: np.ndarray, rest_gap: float, iod: float) -> None:
    """Darken the inner-lip polygon of an opening mouth, in place on a float32 BGR ``frame``.

    A closed-mouth photo or scan has no mouth interior: opened, it shows its lips stretched. Once the
    inner lips (``points``, iBUG 60–67) part by more than 0.5 px beyond ``rest_gap``, the polygon is
    multiplied down to 0.4 (teeth stay visible), fully at a gap of 0.15 ``iod``.
    """
    gap = inner_lip_gap(points) - rest_gap
    if gap <= 0.5:
        return
    h, w = frame.shape[:2]
    mask = np.zeros((h, w), np.float32)
    cv2.fillPoly(mask, [np.round(np.asarray(points)[60:68] * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
    mask = cv2.GaussianBlur(mask, (0, 0), 1.0)
    dark = 0.6 * min(1.0, gap / (0.15 * iod))
    frame *= (1.0 - dark * mask)[..., None]


EYES = EYE_POINTS                  # each eye's six lid points, iBUG 36–41 and 42–47
_UPPER_LOWER = (((37, 41), (38, 40)), ((43, 47), (44, 46)))


def eye_gaps(points: np.ndarray) -> np.ndarray:
    """Mean upper-to-lower lid distance (2,) of each eye (iBUG 37–41/38–40 and 43–47/44–46)."""
    p = np.asarray(points, np.float64)
    return np.array([np.mean([np.linalg.norm(p[u] - p[l]) for u, l in pairs]) for pairs in _UPPER_LOWER])


def eyelid_closure(points: np.ndarray, open_gaps: np.ndarray) -> np.ndarray:
    """How far each eye is shut (2,), 0 = as open as ``open_gaps``, 1 = lids touching."""
    return np.clip(1.0 - eye_gaps(points) / np.maximum(np.asarray(open_gaps, np.float64), 1e-6), 0.0, 1.0)


def lid_colours(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mean BGR colour (2, 3) of each eye's upper-lid skin in a photo with open eyes: a band
    0.05–0.12 inter-ocular distances above the upper lid (below the brow)."""
    img = np.asarray(image, np.float32)
    p = np.asarray(points, np.float64)
    _, _, ey, d = face_axes(p)
    out = np.zeros((2, 3))
    for k, eye in enumerate(EYES):
        upper = p[list(eye[:4])]
        band = np.vstack([upper - ey * 0.05 * d, (upper - ey * 0.12 * d)[::-1]])
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(mask, [np.round(band * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        out[k] = img[mask > 0].mean(0) if mask.any() else img.reshape(-1, 3).mean(0)
    return out


def shade_closed_eyelids(frame: np.ndarray, points: np.ndarray, open_gaps: np.ndarray,
                         skin: np.ndarray, start: float = 0.35, full: float = 0.85) -> np.ndarray:
    """Paint closing eyes as lids, in place on a float32 BGR ``frame``; returns the lid opacity (2,).

    The piecewise-affine warp moves the lid landmarks but keeps the eye's own texture (lashes, iris,
    sclera) squashed between them, so a shut eye stays a dark slit that detectors read as half
    open. Here, once an eye's closure (:func:`eyelid_closure`) passes ``start``, the slit and the lid
    margins around it fade to the lid-skin colour ``skin`` (2, 3) (:func:`lid_colours` of the
    photo), with a thin lash line where the lids meet; fully so at ``full``. Why hand-written: no
    library draws eyelids; this is a shading rule, the lid landmarks still come from the rig.
    """
    p = np.asarray(points, np.float64)
    h, w = frame.shape[:2]
    _, _, ey, d = face_axes(p)
    out = np.zeros(2)
    for k, (eye, c) in enumerate(zip(EYES, eyelid_closure(p, open_gaps))):
        u = np.clip((c - start) / (full - start), 0.0, 1.0)
        alpha = u * u * (3 - 2 * u)
        out[k] = alpha
        if alpha <= 0:
            continue
        upper = p[list(eye[:4])] - ey * 0.05 * d               # corners and upper lid, raised
        lower = p[[eye[3], eye[4], eye[5], eye[0]]] + ey * 0.025 * d
        ring = np.vstack([upper, lower])
        x0, y0 = np.floor(ring.min(0)).astype(int) - 3
        x1, y1 = np.ceil(ring.max(0)).astype(int) + 4
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            continue
        roi = frame[y0:y1, x0:x1]
        off = np.array([x0, y0])
        mask = np.zeros(roi.shape[:2], np.float32)
        cv2.fillPoly(mask, [np.round((ring - off) * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
        mask = cv2.GaussianBlur(mask, (0, 0), max(0.6, 0.012 * d)) * alpha
        roi *= (1.0 - mask)[..., None]
        roi += mask[..., None] * np.asarray(skin[k], np.float32)[None, None, :]
        # the lash line where the lids meet: through the corners and the lid midpoints
        # (closed lids meet low, nearer the lower lid's curve)
        mid = np.vstack([p[eye[0]], 0.35 * p[eye[1]] + 0.65 * p[eye[5]], 0.35 * p[eye[2]] + 0.65 * p[eye[4]],
                         p[eye[3]]])
        lash = np.zeros(roi.shape[:2], np.float32)
        cv2.polylines(lash, [np.round((mid - off) * 16).astype(np.int32)], False, 1.0,
                      max(1, int(round(0.018 * d))), cv2.LINE_AA, 4)
        lash = cv2.GaussianBlur(lash, (0, 0), 0.6) * (0.8 * alpha)
        roi *= (1.0 - lash)[..., None]
    return out


def _interior_grid(landmarks: np.ndarray, ring: np.ndarray, d: float) -> np.ndarray:
    """Lattice points (spacing ≈ 0.12 IOD) inside the face ring, at least 0.06 IOD from any landmark."""
    from scipy.spatial import Delaunay, cKDTree

    step = 0.12 * d
    lo, hi = ring.min(0), ring.max(0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step))
    grid = np.c_[gx.ravel(), gy.ravel()]
    grid = grid[Delaunay(ring).find_simplex(grid) >= 0]
    near = cKDTree(np.vstack([landmarks, ring])).query(grid)[0]
    return grid[near > 0.06 * d]


def _smooth_vertices(src_ctrl: np.ndarray, dst_ctrl: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Where the grid points go under the thin-plate spline through the control points.

    Control points closer than 1.5 px to an earlier one are left out of the spline: a closed mouth
    has coincident inner-lip points that move apart, which no continuous spline can follow (the
    landmark mesh itself still places them exactly).
    """
    from scipy.interpolate import RBFInterpolator
    from scipy.spatial import cKDTree

    keep = np.ones(len(src_ctrl), bool)
    for i, j in sorted(cKDTree(src_ctrl).query_pairs(1.5)):
        if keep[i]:
            keep[j] = False
    rbf = RBFInterpolator(src_ctrl[keep], (dst_ctrl - src_ctrl)[keep], kernel="thin_plate_spline")
    return grid + rbf(grid)


def make_expression_video(image: np.ndarray, landmarks68: np.ndarray, out_path: str | os.PathLike,
                          n_frames: int, seed: int = 0, fps: float = 30.0,
                          landmarks_csv: str | os.PathLike | None = None, **kwargs
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Write a synthetic expressive video of the face in ``image`` and return its true landmarks.

    ``image`` BGR (or grey) photo with landmarks ``landmarks68`` (68, 2), 0-based pixels. The video is
    written with ``cv2.VideoWriter`` (mp4v) to a temporary file and renamed into place. Extra keyword
    arguments go to :func:`expression_frames` (``offsets``, ``head_amount``, ``expression_scale``,
    ``photometric``, ``noise_sigma``, ``blur_sigma``). With ``landmarks_csv`` the true landmarks are
    also written as a solver landmark CSV.

    Returns ``(true_landmarks (T, 68, 2), times (T,))``.
    """
    img = _as_bgr(image)
    h, w = img.shape[:2]
    return write_landmarked_video(expression_frames(img, landmarks68, n_frames, seed=seed, **kwargs),
                                  out_path, (w, h), fps, landmarks_csv)


def write_landmarked_video(frames, out_path: str | os.PathLike, size: tuple[int, int], fps: float = 30.0,
                           landmarks_csv: str | os.PathLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Write ``(frame BGR uint8, landmarks (68, 2))`` pairs as an mp4v video of ``size`` (w, h)
    (atomically) and, with ``landmarks_csv``, the landmarks as a solver landmark CSV.

    Returns ``(true_landmarks (T, 68, 2), times (T,))``.
    """
    out_path = Path(out_path)
    if not out_path.parent.exists():
        raise InputFileError(f"{out_path}: folder {out_path.parent} does not exist")
    w, h = size
    truth = []
    with atomic_path(out_path, suffix=out_path.suffix or ".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise InputFileError(f"{out_path}: OpenCV cannot write an mp4v video here (try a .mp4 name)")
        try:
            for frame, pts in frames:
                writer.write(frame)
                truth.append(pts)
        finally:
            writer.release()
    true = np.stack(truth)
    times = np.arange(len(true)) / float(fps)
    if landmarks_csv is not None:
        from ..landmarks.io import LandmarkTrack, write_landmarks_csv
        write_landmarks_csv(landmarks_csv, LandmarkTrack(np.arange(len(true)), times, true, w, h))
    return true, times
