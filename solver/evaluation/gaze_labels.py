"""Checks of a solve's gaze against hand labels of real footage (issue 19's "Must show").

The labels are the ``"gaze"`` key of ``benchmarks/labels/<video>.json`` (the expression labels'
files; :func:`solver.evaluation.real_bench.check_labels` reads only their ``"segments"``):
``segments`` with inclusive 0-based ``frames`` ``[a, b]`` and a ``gaze`` of ``"lens"`` (the
performer looks into the lens, or at the one place the take's median calibration takes as the
lens), or a direction in the **performer's own** frame: ``"left"`` / ``"right"`` (the performer's
left / right, image right / left in an unmirrored video), ``"up"``, ``"down"``. Directions the
footage never shows are listed in ``absent`` and checked by nothing.

The angles are read back from the eight eyeLook weights a ``solve --format rig`` CSV holds
(:func:`angles_from_eyelook`, the inverse of :func:`solver.tracking.gaze.eyelook_weights` below
weight 1): facecap's convention, ``yaw > 0`` toward the performer's left, ``pitch > 0`` down.

* a **direction** segment passes when, for each eye, the segment's median angle on that axis has
  the labelled sign and is at least ``min_deg`` (default :data:`MIN_DIRECTION_DEG`);
* the yaw's **sign from the image** (:func:`image_sign_checks`): over the labelled frames each
  eye's solved yaw must rise with its detected iris point's offset toward image right (the
  performer's left), which a yaw mirrored by the solver fails even when the performer never glances;
* a **lens** segment passes when, for each eye and axis, 90 % of its frames are within
  ``lens_p90_deg`` of 0 (no false glance as large as one that can be seen in the footage); the
  median is printed beside it but not judged (on a 26 px eye 1 px is ~6° of gaze: an offset of a
  few degrees is below what a label by eye can vouch for).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FacecapError
from ..names import shape_key
from ..tracking.gaze import CORNERS, EYELOOK_FULL_DEG, EYELOOK_SHAPES
from .real_bench import LabelCheck

#: A labelled glance must read at least this far from the lens, degrees: a glance one can label
#: by eye here is ~15° or more, so 3° asks for its sign with a margin over the pixel noise.
MIN_DIRECTION_DEG = 3.0
#: A lens segment: 90 % of its frames within this (about the smallest glance visible by eye in the
#: shared clips' 26–45 px wide eyes, where 15° moves the iris 2–4 px), degrees.
LENS_P90_DEG = 15.0
#: (axis index, sign) of each direction: yaw > 0 toward the performer's left, pitch > 0 down.
DIRECTIONS = {"left": (0, 1.0), "right": (0, -1.0), "down": (1, 1.0), "up": (1, -1.0)}
EYES = ("right eye", "left eye")
AXES = ("yaw", "pitch")


def angles_from_eyelook(names: list[str], weights: np.ndarray, full_deg=EYELOOK_FULL_DEG) -> np.ndarray:
    """(T, 2, 2) yaw/pitch in degrees (row 0 the performer's right eye) from a rig's eyeLook weights.

    Parameters
    ----------
    names : the rig's shape names (any naming: ``eyeLookIn_L``, ``eyeLookInLeft``).
    weights : (T, len(names)) solved weights; NaN rows (lost frames) give NaN angles.
    full_deg : the (in/out, up/down) angles at which a weight is 1
        (:data:`solver.tracking.gaze.EYELOOK_FULL_DEG`).
    """
    W = np.asarray(weights, np.float64)
    col = {}
    keys = [shape_key(n) for n in names]
    for shape in EYELOOK_SHAPES:
        k = shape_key(shape)
        if k not in keys:
            raise FacecapError(f"the weights have no {shape} column: solve a rig with the eight eyeLook shapes")
        col[shape] = W[:, keys.index(k)]
    h, v = full_deg
    right_yaw = (col["eyeLookInRight"] - col["eyeLookOutRight"]) * h     # In of the right eye: to his left
    left_yaw = (col["eyeLookOutLeft"] - col["eyeLookInLeft"]) * h
    right_pitch = (col["eyeLookDownRight"] - col["eyeLookUpRight"]) * v
    left_pitch = (col["eyeLookDownLeft"] - col["eyeLookUpLeft"]) * v
    return np.stack([np.stack([right_yaw, right_pitch], 1), np.stack([left_yaw, left_pitch], 1)], 1)


def take_angles(take) -> np.ndarray:
    """(F, 2, 2) yaw/pitch degrees indexed by 0-based video frame from a solve's weights CSV read
    with :func:`solver.retarget.livelink.read_livelink_csv` (frames without a row are NaN).

    Parameters
    ----------
    take : the read take (``names``, ``weights`` (T, N), ``frames`` (T,) or None: rows are frames).
    """
    A = angles_from_eyelook(take.names, take.weights)
    if take.frames is None:
        return A
    frames = np.asarray(take.frames, np.int64)
    out = np.full((int(frames.max()) + 1 if len(frames) else 0, 2, 2), np.nan)
    out[frames] = A
    return out


def check_gaze_labels(labels: dict, angles_deg: np.ndarray, min_deg: float = MIN_DIRECTION_DEG,
                      lens_p90_deg: float = LENS_P90_DEG) -> list[LabelCheck]:
    """Check solved gaze against a video's gaze labels (module docstring for the rules).

    Parameters
    ----------
    labels : a label file's ``"gaze"`` dict (``segments`` of ``frames`` and ``gaze``).
    angles_deg : (T, 2, 2) yaw/pitch in degrees per frame (:func:`angles_from_eyelook`); NaN = no
        gaze (a segment without any finite frame fails its checks).
    min_deg, lens_p90_deg : thresholds (module constants).

    Returns
    -------
    One :class:`~solver.evaluation.real_bench.LabelCheck` per segment, eye and checked axis.
    """
    A = np.asarray(angles_deg, np.float64).reshape(-1, 2, 2)
    out: list[LabelCheck] = []
    for seg in labels.get("segments", []):
        a, b = (int(x) for x in seg["frames"])
        if not 0 <= a <= b:
            raise FacecapError(f"gaze label segment {seg}: bad frames {seg['frames']}")
        want = seg["gaze"]
        if want != "lens" and want not in DIRECTIONS:
            raise FacecapError(f"gaze label {want!r}: use lens, {', '.join(DIRECTIONS)}")
        name = f"{want} {a}-{b}"
        block = A[a:min(b, len(A) - 1) + 1]
        for e, eye in enumerate(EYES):
            if want == "lens":
                for ax, axis in enumerate(AXES):
                    x = block[:, e, ax]
                    x = x[np.isfinite(x)]
                    med = float(np.median(x)) if len(x) else math.nan
                    p90 = float(np.percentile(np.abs(x), 90)) if len(x) else math.nan
                    # the median is shown, not judged: a few degrees are under a pixel here,
                    # which no label by eye can vouch for
                    out.append(LabelCheck(name, f"{eye} {axis}: 90th percentile of abs <= {lens_p90_deg:g}° "
                                                f"(median {med:+.1f}°)", p90, bool(p90 <= lens_p90_deg)))
            else:
                ax, sign = DIRECTIONS[want]
                x = block[:, e, ax]
                x = x[np.isfinite(x)]
                med = float(np.median(x)) if len(x) else math.nan
                rel = ">=" if sign > 0 else "<="
                out.append(LabelCheck(name, f"{eye} {AXES[ax]} median {rel} {sign * min_deg:+g}°", med,
                                      bool(sign * med >= min_deg)))
    return out


def image_yaw_agreement(points: np.ndarray, eyes: np.ndarray, angles_deg: np.ndarray,
                        frames) -> np.ndarray:
    """Per eye, the correlation of the solved yaw with where the detected iris sits in the image.

    A sign check that needs no glance: along each eye's corner-to-corner axis (image left to
    right), the iris point's offset from the corner midpoint, in eye widths, moves toward image
    right when the performer looks to his left in an unmirrored video, so over a take it must
    correlate positively with the solved yaw (``yaw > 0`` = his left). A yaw the solver mirrors
    makes it negative (a mirrored video flips both, so this checks the solver, not the video). (Pitch is left out: it is shared by both eyes and its image offset mixes in the lids.)

    Parameters
    ----------
    points : (F, 68, 2) landmarks per video frame (NaN rows lost).
    eyes : (F, 2, 3) iris centres ``x, y, confidence`` (row 0 the performer's right eye).
    angles_deg : (F, 2, 2) solved yaw/pitch per video frame (:func:`take_angles`).
    frames : the video frames to use (e.g. the labelled open-eye segments).

    Returns
    -------
    (2,) correlation per eye (NaN with fewer than 3 usable frames or no variation).
    """
    idx = np.asarray(list(frames), np.int64)
    idx = idx[idx < min(len(points), len(eyes), len(angles_deg))]
    out = np.full(2, np.nan)
    for e, (a, b) in enumerate(CORNERS):
        pa, pb = points[idx, a], points[idx, b]
        axis = pb - pa
        width = np.linalg.norm(axis, axis=1)
        offset = np.einsum("ti,ti->t", eyes[idx, e, :2] - 0.5 * (pa + pb), axis) / width ** 2
        yaw = angles_deg[idx, e, 0]
        ok = np.isfinite(offset) & np.isfinite(yaw)
        if ok.sum() >= 3 and np.std(offset[ok]) > 0 and np.std(yaw[ok]) > 0:
            out[e] = float(np.corrcoef(offset[ok], yaw[ok])[0, 1])
    return out


def labelled_frames(labels: dict) -> list[int]:
    """Every frame of a gaze label's segments (open eyes, a face), in order."""
    return sorted({f for seg in labels.get("segments", []) for f in range(int(seg["frames"][0]),
                                                                          int(seg["frames"][1]) + 1)})


def image_sign_checks(labels: dict, points: np.ndarray, eyes: np.ndarray,
                      angles_deg: np.ndarray) -> list[LabelCheck]:
    """:func:`image_yaw_agreement` over the labelled frames as checks (correlation > 0 per eye).

    Parameters
    ----------
    labels : a label file's ``"gaze"`` dict.
    points, eyes, angles_deg : as in :func:`image_yaw_agreement`.
    """
    corr = image_yaw_agreement(points, eyes, angles_deg, labelled_frames(labels))
    return [LabelCheck("image", f"{eye} yaw vs its iris point's image offset: correlation > 0", float(c),
                       bool(np.isfinite(c) and c > 0)) for eye, c in zip(EYES, corr)]
