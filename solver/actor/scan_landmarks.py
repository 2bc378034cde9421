"""68 iBUG landmarks of a 3D face scan: reading, checking, and the scan → rig similarity.

Accepted forms (:func:`read_scan_landmarks`):

* a menpo ``.ljson`` (versions 1–3).  Its point order is used as is when its label groups are
  already in iBUG order; files whose groups come in another order (e.g. menpo3d's ``james.ljson``:
  chin, eye, eye, brow, nose, brow, mouth) are put into iBUG order from the group sizes
  (17 jaw, 5+5 brows, 9 nose, 6+6 eyes, 20 mouth), each pair's subject-right member first
  (the one nearer jaw point 0), keeping the order inside each group;
* a JSON list of 68 ``[x, y, z]`` points, or of 68 scan vertex indices (picked vertices);
* the same as a NumPy array.

:func:`check_scan_landmarks` fits the best similarity from the scan landmarks to the rig's 68
landmark vertices (:func:`solver.geometry.align.umeyama`) and refuses landmarks that do not fit like a
face in iBUG order; :func:`scan_units` turns the similarity scale into a unit.

>>> import numpy as np
>>> mirrored = np.arange(68)[IBUG_MIRROR]
>>> mirrored[[0, 8, 16, 36, 45, 48, 62]].tolist()
[16, 8, 0, 45, 36, 54, 62]
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_json
from ..geometry.align import umeyama

N_LANDMARKS = 68

# iBUG index of the mirror-image landmark (left ↔ right)
IBUG_MIRROR = np.array(
    list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30] + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55] + [64, 63, 62, 61, 60, 67, 66, 65])

#: landmarks that fit the rig worse than this (RMS after the best similarity, as a fraction of
#: the rig's outer-eye-corner distance) are refused.  A real scan (menpo3d james) fits at 0.086;
#: the same landmarks mirrored give 0.49, in the ljson's raw group order 0.36, shuffled or random ≥ 0.6 — see
#: tests/solver/actor/test_scan_landmarks.py and benchmarks/bench_scan_fit.py.
MAX_LANDMARK_RESIDUAL = 0.2

#: scan units recognised from the similarity scale (rig units per scan unit, rig in cm)
UNITS_CM = {"m": 100.0, "dm": 10.0, "cm": 1.0, "mm": 0.1, "in": 2.54}


def read_scan_landmarks(source, scan_vertices: np.ndarray | None = None) -> np.ndarray:
    """68 scan landmarks (68, 3) in iBUG order, in scan units, from a file or an array.

    ``scan_vertices`` resolves vertex-index landmarks.
    """
    if source is None:
        raise FacecapError("no scan landmarks given: pass the scan's 68 iBUG landmarks as a menpo "
                           ".ljson, a JSON list of 68 [x, y, z] points, or a JSON list of 68 "
                           "picked scan vertex indices")
    what = "scan landmarks"
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        data = read_input_json(path, "scan landmark file")
        what = str(path)
        points = points_from_json(data, what)
    else:
        points = np.asarray(source)
    return _as_points(points, scan_vertices, what)


def points_from_json(data, what: str) -> np.ndarray:
    """The points (or vertex indices) of a landmark JSON: a menpo .ljson (its label groups put in
    iBUG order), ``points``, ``landmarks_3d`` or ``vertex_indices``, or a plain list."""
    if isinstance(data, dict):
        if "groups" in data:                                    # ljson v3
            groups = data["groups"]
            if not groups:
                raise InputFileError(f"{what}: the ljson has no landmark groups")
            group = next(iter(groups.values()))
            return _ljson_group(group.get("landmarks", {}), group.get("labels", []), what)
        if "landmarks" in data:                                 # ljson v1/v2
            return _ljson_group(data["landmarks"], data.get("labels", []), what)
        for key in ("points", "landmarks_3d", "vertex_indices"):
            if key in data:
                return _as_array(data[key], what)
        raise InputFileError(f"{what}: JSON object has no 'groups', 'landmarks' or 'points'")
    return _as_array(data, what)


def _as_array(data, what: str) -> np.ndarray:
    try:
        if _flat(data):
            return np.array([np.nan if v is None else v for v in data], dtype=np.float64)
        return np.array([[np.nan] * 3 if p is None else [np.nan if c is None else c for c in p]
                         for p in data], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(f"{what}: expected 68 [x, y, z] points or 68 vertex indices") from None


def _flat(data) -> bool:
    return (isinstance(data, list) and all(v is None or isinstance(v, (int, float)) for v in data)
            and any(v is not None for v in data))


def _ljson_group(landmarks, labels, what: str) -> np.ndarray:
    pts = landmarks.get("points") if isinstance(landmarks, dict) else landmarks
    if pts is None:
        raise InputFileError(f"{what}: ljson landmarks have no 'points'")
    points = _as_array(pts, what)
    if points.shape == (N_LANDMARKS, 3) and labels:
        order = _ibug_order_from_groups(points, labels)
        if order is not None:
            points = points[order]
    return points


def _ibug_order_from_groups(points: np.ndarray, labels) -> np.ndarray | None:
    """Point order that puts ljson label groups into iBUG order, or None if the groups are not
    the 17/5/5/9/6/6/20 iBUG set."""
    masks = [np.asarray(lab.get("mask", []), dtype=np.int64) for lab in labels if isinstance(lab, dict)]
    by_size: dict[int, list[np.ndarray]] = {}
    for m in masks:
        by_size.setdefault(len(m), []).append(m)
    want = {17: 1, 5: 2, 9: 1, 6: 2, 20: 1}
    if sorted(len(m) for m in masks) != sorted(s for s, k in want.items() for _ in range(k)):
        return None
    jaw = by_size[17][0]

    def right_first(pair):   # iBUG puts the subject's right (jaw point 0's side) first
        d = [np.linalg.norm(points[m].mean(0) - points[jaw[0]]) for m in pair]
        return pair if d[0] <= d[1] else pair[::-1]

    brows, eyes = right_first(by_size[5]), right_first(by_size[6])
    order = np.concatenate([jaw, *brows, by_size[9][0], *eyes, by_size[20][0]])
    return order if len(np.unique(order)) == N_LANDMARKS else None


def _as_points(arr: np.ndarray, scan_vertices, what: str) -> np.ndarray:
    arr = np.asarray(arr, dtype=np.float64)
    count = arr.shape[0] if arr.ndim >= 1 else 0
    if arr.ndim == 1:                                           # picked vertex indices
        if count != N_LANDMARKS:
            raise FacecapError(f"{what}: {count} landmark vertex indices, expected {N_LANDMARKS} "
                               "(iBUG 68-point order)")
        if np.isnan(arr).any() or np.any(np.mod(arr, 1) != 0):
            raise FacecapError(f"{what}: landmark vertex indices must be whole numbers")
        if scan_vertices is None:
            raise FacecapError(f"{what}: landmarks are vertex indices but no scan vertices were given")
        idx = arr.astype(np.int64)
        bad = idx[(idx < 0) | (idx >= len(scan_vertices))]
        if bad.size:
            raise FacecapError(f"{what}: landmark vertex indices {bad[:5].tolist()} are out of range "
                               f"for a scan with {len(scan_vertices)} vertices")
        return np.asarray(scan_vertices, dtype=np.float64)[idx]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise FacecapError(f"{what}: landmarks have shape {arr.shape}, expected (68, 3) 3D points")
    if count != N_LANDMARKS:
        raise FacecapError(f"{what}: {count} landmarks, expected {N_LANDMARKS} (iBUG 68-point "
                           "order); a 2D or 51/49-point annotation cannot place the jaw line")
    bad = np.where(~np.isfinite(arr).all(axis=1))[0]
    if bad.size:
        raise FacecapError(f"{what}: landmarks {bad[:8].tolist()} are NaN or infinite: "
                           "every one of the 68 points must be placed")
    return arr


@dataclass
class LandmarkFit:
    """Best similarity ``rig ≈ scale · R · scan + t`` from the scan landmarks to the rig's
    landmark vertices, and its RMS ``residual`` (rig units) and ``relative_residual``
    (fraction of the rig's outer-eye-corner distance)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    residual: float
    relative_residual: float


def fit_landmark_similarity(scan_points: np.ndarray, rig_points: np.ndarray) -> LandmarkFit:
    """Umeyama similarity scan → rig on the 68 landmarks, with its residual."""
    s, R, t = umeyama(scan_points, rig_points)
    res = float(np.sqrt((((s * scan_points @ R.T + t) - rig_points) ** 2).sum(axis=1).mean()))
    eye = float(np.linalg.norm(rig_points[36] - rig_points[45]))
    return LandmarkFit(s, R, t, res, res / eye)


def check_scan_landmarks(scan_points: np.ndarray, rig_points: np.ndarray,
                         max_relative_residual: float = MAX_LANDMARK_RESIDUAL) -> LandmarkFit:
    """The landmark similarity, or a :class:`FacecapError` saying what to check if the scan
    landmarks do not fit the rig's like a face in iBUG order."""
    fit = fit_landmark_similarity(scan_points, rig_points)
    if fit.relative_residual <= max_relative_residual:
        return fit
    hints = []
    mirrored = fit_landmark_similarity(scan_points[IBUG_MIRROR], rig_points)
    if mirrored.relative_residual < 0.6 * fit.relative_residual:
        hints.append(f"they fit much better mirrored ({mirrored.relative_residual:.2f}): left and "
                     "right are swapped (iBUG point 0 is on the subject's right, 16 on the left)")
    if np.linalg.matrix_rank(scan_points - scan_points.mean(0), tol=1e-6 * np.abs(scan_points).max()) < 3:
        hints.append("the points are flat or collinear (2D landmarks with z = 0?)")
    hints.append("check they are the 68 iBUG/Multi-PIE points in iBUG order on this scan, and "
                 "that the rig's landmark vertices are right")
    raise FacecapError(
        f"scan landmarks do not fit the rig's landmark vertices like a face: RMS residual "
        f"{fit.residual:.3g} rig units = {fit.relative_residual:.2f} of the eye-corner distance "
        f"after the best similarity (a real scan fits at about 0.09; limit "
        f"{max_relative_residual}); " + "; ".join(hints))


def scan_units(similarity_scale: float, units: str | float | None = None,
               tolerance: float = 1.35) -> tuple[float, str]:
    """Rig units per scan unit, and a sentence saying how it was chosen.

    ``units`` overrides: a name in :data:`UNITS_CM` or a factor.  Otherwise the landmark
    similarity scale is snapped to the nearest unit (m, dm, cm, mm, in) when within a factor
    ``tolerance`` of it — faces differ in size by less than that, so the actor keeps their own
    size; a scale near no unit is used as is (the actor then gets the template's face size).

    >>> scan_units(0.093)
    (0.1, 'scan is in mm: scale 0.1 (landmark similarity 0.093: face 8% larger than the template)')
    """
    if units is not None:
        if isinstance(units, str):
            if units not in UNITS_CM:
                raise FacecapError(f"unknown scan units {units!r}: use one of {sorted(UNITS_CM)} "
                                   "or a number (rig units per scan unit)")
            return UNITS_CM[units], f"scan is in {units} (given): scale {UNITS_CM[units]:g}"
        scale = float(units)
        if not np.isfinite(scale) or scale <= 0:
            raise FacecapError(f"scan scale must be a positive number, got {units!r}")
        return scale, f"scan scale {scale:g} (given)"
    name, unit = min(UNITS_CM.items(), key=lambda kv: abs(np.log(similarity_scale / kv[1])))
    ratio = similarity_scale / unit
    if abs(np.log(ratio)) <= np.log(tolerance):
        rel = 1.0 / ratio                     # actor face size / template face size
        size = (f"face {abs(rel - 1) * 100:.0f}% {'larger' if rel > 1 else 'smaller'} than "
                "the template")
        return unit, (f"scan is in {name}: scale {unit:g} (landmark similarity "
                      f"{similarity_scale:.3g}: {size})")
    return similarity_scale, (f"scan units unknown: scale {similarity_scale:.4g} from the landmark "
                              "similarity (the actor gets the template's face size; pass the "
                              "units to keep the actor's own)")
