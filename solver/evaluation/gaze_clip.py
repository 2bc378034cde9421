"""Eyes that look around in the detector-in-the-loop clips: the irises moved by a known gaze.

:func:`shift_irises` moves what is inside each eye's 6-point lid contour (iBUG 36–41, 42–47) of a
frame by ``r·sin(yaw)`` along the eye line and ``r·sin(pitch)`` across it (the head's own axes,
:func:`head_axes`) while the lids and the skin stay put, in facecap's gaze convention
(:mod:`solver.tracking.gaze`, angles in the head's frame): ``yaw > 0`` looks toward the performer's
left (ARKit/ICT "Left"), which in an upright frontal image moves the irises toward image *right*
(+x); ``pitch > 0`` looks down, toward image bottom (+y). On a rolled head the shifts turn with the
eye line (moving along the image's rows there would mix yaw into pitch). ``r``, the iris centre's rotation
radius in pixels, is :data:`RADIUS_FRACTION` of the eye's corner-to-corner width.

How: the eye's content is made into an "eyeball" image — the pixels inside the lid polygon, and
outside it the sclera's colour (the median of the eye's brightest third of pixels), so that the
trailing side of a shifted iris shows white of the eye, not skin dragged in — then translated with
``cv2.warpAffine`` and pasted back through the lid polygon's mask (anti-aliased). A translation
is a plain stand-in for a rotating eyeball (no foreshortening of the iris); it moves the iris and
pupil by the known amount, which is what the gaze solvers read.

:func:`gaze_schedule` builds the benchmark's segments (lens, look left, right, up, down, lens);
:func:`write_gaze_clip` writes a neutral clip of a face photo whose eyes follow them
(``benchmarks/bench_gaze_clips.py``).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import atomic_path
from ..landmarks.eyes import EYE_POINTS
from .synth_video import expression_frames

#: iBUG indices of each eye's lid contour: the performer's right eye (image left), then the left
#: (the landmarks stage's table).
LID_CONTOURS = EYE_POINTS
#: Iris-centre displacement radius as a fraction of the eye's corner-to-corner width: a ~12 mm
#: eyeball against a ~24 mm palpebral fissure. (The solver's own eyeball model,
#: :data:`solver.tracking.gaze.IRIS_RADIUS`, uses 10 mm / 30 mm = 1/3, so a perfectly located iris
#: solves to ``asin(1.5·sin θ)``: larger than the true angle, with the same sign.)
RADIUS_FRACTION = 0.5
#: The benchmark's gaze segments: (name, yaw°, pitch°) in facecap's convention (pitch > 0 = down).
SEGMENTS = (("lens", 0.0, 0.0), ("left 20°", 20.0, 0.0), ("right 20°", -20.0, 0.0),
            ("up 15°", 0.0, -15.0), ("down 15°", 0.0, 15.0), ("lens", 0.0, 0.0))


def head_axes(landmarks68: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The head's own image directions: ``u``, the unit vector from the performer's right outer eye
    corner (iBUG 36) to the left (45) — "toward the performer's left" — and ``n``, ``u`` turned a
    quarter toward image down — "down" in the head's frame. On an upright face these are image +x
    and +y; on a rolled head (the breakingbad photo's eye line slopes 27°) they turn with it, so a
    yaw moves the irises along the eye line, not along the image's rows."""
    p = np.asarray(landmarks68, np.float64)
    d = p[45] - p[36]
    norm = float(np.linalg.norm(d))
    u = d / norm if norm > 0 else np.array([1.0, 0.0])
    return u, np.array([-u[1], u[0]])


def iris_offsets(landmarks68: np.ndarray, yaw: float, pitch: float,
                 radius_fraction: float = RADIUS_FRACTION) -> np.ndarray:
    """(2, 2) pixel shifts ``(dx, dy)`` of each eye (row 0 the performer's right eye) for a gaze
    ``yaw``, ``pitch`` in radians (facecap's convention, in the head's frame): ``r·sin(yaw)`` along
    the eye line and ``r·sin(pitch)`` across it (:func:`head_axes`), ``r`` = ``radius_fraction`` ×
    the eye's corner-to-corner width in ``landmarks68``."""
    p = np.asarray(landmarks68, np.float64)
    u, n = head_axes(p)
    out = np.zeros((2, 2))
    for e, idx in enumerate(LID_CONTOURS):
        r = radius_fraction * float(np.linalg.norm(p[idx[3]] - p[idx[0]]))
        out[e] = r * np.sin(yaw) * u + r * np.sin(pitch) * n
    return out


def shift_irises(frame: np.ndarray, landmarks68: np.ndarray, yaw: float, pitch: float,
                 radius_fraction: float = RADIUS_FRACTION, lid_coupling: float = 0.0) -> np.ndarray:
    """A copy of the BGR (or grey) uint8 ``frame`` with both eyes' irises turned to ``yaw``,
    ``pitch`` (radians, facecap's convention: yaw > 0 toward the performer's left = image right,
    pitch > 0 down), moved inside the lid contours of ``landmarks68`` (68, 2) only.

    ``lid_coupling`` > 0: on an up-look the upper lid rises with the eye, by that fraction of the
    iris's shift (lid–eye coordination: the upper lid follows vertical gaze about one to one,
    Becker & Fuchs 1988, "Lid-eye coordination during vertical gaze changes in man and monkey");
    the opening it uncovers shows the moved eyeball. Down-looks keep the lids (a lowered lid would
    need the lid's skin, which the photo does not have).

    Raises
    ------
    FacecapError
        If the landmarks are not 68 finite points.
    """
    img = np.asarray(frame)
    p = np.asarray(landmarks68, np.float64)
    if p.shape != (68, 2) or not np.isfinite(p).all():
        raise FacecapError(f"landmarks68 must be 68 finite (x, y) points, got shape {p.shape}")
    out = img.astype(np.float32)
    shifts = iris_offsets(p, yaw, pitch, radius_fraction)
    _, down = head_axes(p)
    h, w = img.shape[:2]
    for idx, (dx, dy) in zip(LID_CONTOURS, shifts):
        poly = p[list(idx)]
        opened = poly.copy()
        rise = float(np.dot((dx, dy), down))     # the shift's "down" component in the head's frame
        if lid_coupling > 0 and rise < 0:        # the two upper-lid points (iBUG 37, 38 / 43, 44)
            opened[1:3] += lid_coupling * rise * down
        pad = int(np.ceil(max(abs(dx), abs(dy)))) + 3
        x0, y0 = np.maximum(np.floor(poly.min(0)).astype(int) - pad, 0)
        x1, y1 = np.minimum(np.ceil(poly.max(0)).astype(int) + pad + 1, (w, h))
        if x1 <= x0 or y1 <= y0:
            continue
        patch = out[y0:y1, x0:x1]
        mask = np.zeros(patch.shape[:2], np.float32)
        cv2.fillPoly(mask, [np.round((poly - (x0, y0)) * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
        inside = mask > 0.5
        if opened is not poly and (opened != poly).any():   # paste through the raised lid's opening
            mask = np.zeros(patch.shape[:2], np.float32)
            cv2.fillPoly(mask, [np.round((opened - (x0, y0)) * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
        if not inside.any():
            continue
        eye = patch.reshape(patch.shape[0], patch.shape[1], -1)
        grey = eye.mean(axis=2)[inside]
        sclera = np.median(eye[inside][grey >= np.quantile(grey, 2 / 3)], axis=0)
        ball = np.where(inside[..., None], eye, sclera[None, None, :]).astype(np.float32)
        M = np.float32([[1, 0, dx], [0, 1, dy]])
        moved = cv2.warpAffine(ball, M, (ball.shape[1], ball.shape[0]), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=[float(v) for v in sclera])
        moved = moved.reshape(eye.shape)
        blended = eye * (1 - mask[..., None]) + moved * mask[..., None]
        out[y0:y1, x0:x1] = blended.reshape(patch.shape)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def gaze_schedule(frames_per_segment: int = 20, segments=SEGMENTS) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """Per-frame true gaze (T, 2) ``yaw, pitch`` in radians and the segments ``(name, start, end)``
    (frame ranges, end exclusive) of ``segments`` ((name, yaw°, pitch°), ...), each
    ``frames_per_segment`` frames long."""
    n = int(frames_per_segment)
    if n < 1:
        raise FacecapError(f"frames_per_segment must be at least 1, got {n}")
    angles = np.repeat(np.deg2rad([[y, pt] for _, y, pt in segments]), n, axis=0)
    spans = [(name, i * n, (i + 1) * n) for i, (name, _, _) in enumerate(segments)]
    return angles, spans


def write_gaze_clip(image: np.ndarray, landmarks68: np.ndarray, out_path: str | os.PathLike,
                    frames_per_segment: int = 20, fps: float = 30.0, seed: int = 0,
                    head_amount: float = 0.3, segments=SEGMENTS, lid_coupling: float = 0.0) -> tuple[np.ndarray, list]:
    """Write a neutral-face clip of the photo ``image`` (landmarks ``landmarks68``) whose eyes follow
    :func:`gaze_schedule`: :func:`~solver.evaluation.synth_video.expression_frames` with zero
    expression and a small in-plane head motion (``head_amount``), each frame's irises then moved
    by :func:`shift_irises` inside that frame's own (warped) lid contours (``lid_coupling``: the upper
    lids rise with up-looks). mp4v, written atomically.

    Returns ``(true gaze (T, 2) yaw/pitch radians, segments [(name, start, end), ...])``.
    """
    out_path = Path(out_path)
    if not out_path.parent.exists():
        raise InputFileError(f"{out_path}: folder {out_path.parent} does not exist")
    angles, spans = gaze_schedule(frames_per_segment, segments)
    img = np.asarray(image)
    h, w = img.shape[:2]
    zero = np.zeros((len(angles), 68, 2))
    with atomic_path(out_path, suffix=out_path.suffix or ".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise InputFileError(f"{out_path}: OpenCV cannot write an mp4v video here (try a .mp4 name)")
        try:
            frames = expression_frames(img, landmarks68, len(angles), seed=seed, offsets=zero,
                                       head_amount=head_amount)
            for (frame, pts), (yaw, pitch) in zip(frames, angles):
                writer.write(shift_irises(frame, pts, yaw, pitch, lid_coupling=lid_coupling))
        finally:
            writer.release()
    return angles, spans
