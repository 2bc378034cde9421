"""Reading ground truth for :mod:`solver.evaluation.evaluate`, and matching its frames to a solved take.

Ground truth comes as

* **weights** on the rig: a Live Link Face CSV or a facecap weights CSV (names mapped onto the rig
  with :func:`solver.names.map_shape_names`) — :func:`read_weights`;
* **meshes**: one OBJ (``.obj`` / ``.obj.xz``) or a folder of them, one per frame, any topology —
  :func:`read_meshes`. A file's frame number is the last run of digits in its name
  (``smile_0120.obj`` → 120); a single file without digits needs ``frame=``;
* **correspondences** for the rigid alignment: a JSON list of ``[gt_vertex, rig_vertex]`` pairs
  (or ``{"pairs": [...]}``) — :func:`read_correspondences`; or **landmarks**: 68 ground-truth
  vertex indices or 68 ``[x, y, z]`` points in iBUG order (a JSON list, ``{"points": ...}``, or a
  menpo ``.ljson``), paired with the rig's landmark vertices — :func:`read_landmarks`.

Frames are matched (:func:`match_frames`) by frame number when both sides have them, else by
time (nearest within half a frame); frames that do not overlap are an error that says so.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import obj_stem, read_input_json
from .evaluate import Correspondences


@dataclass
class WeightTake:
    """A weights take on the rig's shapes: ``weights`` (T, N) in rig order (NaN rows = lost)."""

    weights: np.ndarray
    times: np.ndarray
    frames: np.ndarray | None
    path: str
    notes: list[str] = field(default_factory=list)


def read_weights(path: str | Path, rig, role: str = "solved", allow_missing: bool = False) -> WeightTake:
    """Read a weights CSV and map its columns onto ``rig.names``.

    ``role="solved"``: every rig shape must have a column (a solve for this rig). ``"ground truth"``:
    names are mapped (ARKit/Live Link Face/_L_R spellings); rig shapes nothing drives are an error
    unless ``allow_missing`` (they are then taken as 0 and listed in ``notes``).
    """
    from ..retarget.livelink import read_livelink_csv
    from ..names import map_shape_names

    take = read_livelink_csv(path)
    mapping = map_shape_names(take.names, rig.names)
    missing = mapping.unmapped_targets
    if len(missing) == rig.n_shapes:
        raise FacecapError(f"{path}: its {len(take.names)} columns ({', '.join(take.names[:4])}, …) match none "
                           f"of the rig's shapes ({', '.join(rig.names[:4])}, …): weights for another rig?")
    notes = []
    if missing:
        listed = ", ".join(missing[:6]) + (" …" if len(missing) > 6 else "")
        if role == "solved" or not allow_missing:
            hint = ("solve again with this rig" if role == "solved"
                    else "pass --allow-missing-shapes to take them as 0")
            raise FacecapError(f"{path}: no column for the rig shapes {listed} ({len(missing)} of "
                               f"{rig.n_shapes}): {hint}")
        notes.append(f"{Path(path).name}: no column for {listed}; taken as 0")
    W = mapping.apply(take.weights)
    if role == "solved":   # a solve writes a lost frame as a whole empty row
        W[~np.isfinite(W).all(1)] = np.nan
    return WeightTake(W, take.times, take.frames, str(path), notes)


@dataclass
class MeshTake:
    """Ground-truth meshes: ``vertices[t]`` (V', 3) for frame ``frames[t]``; ``triangles`` (F, 3)."""

    frames: np.ndarray
    labels: list[str]
    vertices: list[np.ndarray]
    triangles: np.ndarray
    paths: list[str]


_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def read_meshes(path: str | Path, frame: int | None = None) -> MeshTake:
    """Ground-truth OBJ(s): a file or a folder of ``*.obj`` / ``*.obj.xz`` (see the module docstring)."""
    from ..rig import read_obj
    from ..geometry.meshes import triangulate

    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.name.lower().endswith((".obj", ".obj.xz")))
        if not files:
            raise InputFileError(f"{path}: no .obj files in the folder")
    elif path.exists():
        files = [path]
    else:
        raise InputFileError(f"{path}: ground-truth mesh not found (give an OBJ or a folder of OBJs)")
    frames = []
    for p in files:
        m = _DIGITS.search(obj_stem(p.name))
        if len(files) == 1 and frame is not None:
            frames.append(int(frame))
        elif m:
            frames.append(int(m.group(1)))
        else:
            raise InputFileError(f"{p}: no frame number in the file name; name the files like "
                                 "'smile_0120.obj' (frame 120)" + (" or pass --gt-frame N" if len(files) == 1 else ""))
    if len(set(frames)) != len(frames):
        raise InputFileError(f"{path}: several OBJs have the same frame number")
    verts, tris = [], None
    for p in files:
        v, (fi, fo) = read_obj(p)
        if tris is None:
            tris = triangulate(fi, fo)
        elif len(v) != len(verts[0]):
            raise InputFileError(f"{p}: has {len(v)} vertices but {files[0].name} has {len(verts[0])}; "
                                 "give meshes of one topology per folder")
        verts.append(v)
    order = np.argsort(frames)
    return MeshTake(np.asarray(frames)[order], [obj_stem(files[i].name) for i in order],
                    [verts[i] for i in order], tris, [str(files[i]) for i in order])


def read_correspondences(path: str | Path, rig_vertices: int) -> Correspondences:
    """``[[gt_vertex, rig_vertex], ...]`` (or ``{"pairs": [...]}``) → :class:`Correspondences`."""
    data = read_input_json(path, "correspondence JSON")
    if isinstance(data, dict):
        data = data.get("pairs", data.get("correspondences"))
    arr = np.asarray(data if data is not None else [], dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3 or not np.all(np.mod(arr, 1) == 0):
        raise InputFileError(f"{path}: expected a JSON list of at least 3 [ground_truth_vertex, rig_vertex] "
                             "integer pairs")
    arr = arr.astype(np.int64)
    if arr.min() < 0 or arr[:, 1].max() >= rig_vertices:
        raise InputFileError(f"{path}: rig vertex indices must be in 0..{rig_vertices - 1}")
    return Correspondences(rig_index=arr[:, 1], gt_index=arr[:, 0])


def read_landmarks(path: str | Path, rig) -> Correspondences:
    """68 ground-truth landmarks (vertex indices or 3D points, iBUG order) ↔ the rig's landmark vertices."""
    if rig.landmark_vertices is None:
        raise FacecapError("landmark correspondences need the rig's landmark vertices (--landmark-vertices)")
    from ..actor.scan_landmarks import points_from_json

    # read as fit-actor --scan reads a scan's: a menpo .ljson's label groups in iBUG order (its raw
    # order fit ICT's landmarks at 0.36 of the eye distance), ``points``, ``landmarks``, a plain list
    arr = points_from_json(read_input_json(path, "ground-truth landmark JSON"), str(path))
    lmv = np.asarray(rig.landmark_vertices, np.int64)
    if arr.shape == (68,) and np.all(np.mod(arr, 1) == 0):
        return Correspondences(rig_index=lmv, gt_index=arr.astype(np.int64))
    if arr.shape[-2:] == (68, 3) and arr.ndim in (2, 3) and np.isfinite(arr).all():
        _check_face_points(arr.reshape(-1, 68, 3), rig.neutral[lmv], path)
        return Correspondences(rig_index=lmv, gt_points=arr)
    raise InputFileError(f"{path}: expected 68 vertex indices or 68 [x, y, z] points (iBUG order), "
                         f"got an array of shape {arr.shape}")


#: :func:`_check_face_points`: the loosest fit (RMS after the best similarity, as a fraction of the
#: rig's eye-corner distance) of ground-truth landmarks to the rig's. Looser than ``fit-actor
#: --scan``'s 0.2 for a neutral scan: ground truth shows expressions on another face (ICT's own
#: jawOpen alone fits its neutral at 0.11, a real scan's neutral at 0.086), while what is no face
#: lies far above (mirrored 0.49, shuffled or random ≥ 0.6: ``solver.actor.scan_landmarks``).
MAX_GT_LANDMARK_RESIDUAL = 0.4


def _check_face_points(frames: np.ndarray, rig_points: np.ndarray, path) -> None:
    """Each set of 68 ground-truth points must fit the rig's landmark vertices like a face, as
    ``fit-actor --scan`` checks a scan's (:func:`solver.actor.scan_landmarks.check_scan_landmarks`,
    with :data:`MAX_GT_LANDMARK_RESIDUAL`): collinear points aligned the ground truth anyhow and
    reported 32.8 cm."""
    from ..actor.scan_landmarks import check_scan_landmarks

    for k, points in enumerate(frames):
        try:
            check_scan_landmarks(points, np.asarray(rig_points, np.float64), MAX_GT_LANDMARK_RESIDUAL)
        except FacecapError as exc:
            where = f" (frame {k})" if len(frames) > 1 else ""
            said = str(exc).replace("scan landmarks do not fit", "they do not fit", 1)
            raise InputFileError(f"{path}: ground-truth landmarks{where}: {said}") from None


def _step(times: np.ndarray) -> float:
    d = np.diff(np.sort(times))
    d = d[d > 1e-9]
    return float(np.median(d)) if d.size else np.inf


def match_frames(a_frames, a_times, b_frames, b_times, mode: str = "auto", time_offset: float = 0.0,
                 tolerance: float | None = None, names: tuple[str, str] = ("solved", "ground truth")
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Row pairs ``(ia, ib)`` of two takes showing the same instant.

    ``mode``: ``"frame"`` (equal frame numbers), ``"time"`` (``b_time + time_offset`` nearest to
    ``a_time`` within ``tolerance``, default half the smaller frame step), ``"index"`` (row k ↔ row
    k), or ``"auto"`` (frame numbers if both have them, else time). No overlap is an error.
    """
    a_times = None if a_times is None else np.asarray(a_times, np.float64)
    b_times = None if b_times is None else np.asarray(b_times, np.float64)
    if mode == "auto":
        mode = "frame" if a_frames is not None and b_frames is not None else "time"
    if mode == "index":
        n = min(len(a_times if a_frames is None else a_frames), len(b_times if b_frames is None else b_frames))
        ia = ib = np.arange(n)
    elif mode == "frame":
        if a_frames is None or b_frames is None:
            raise FacecapError(f"the {names[0] if a_frames is None else names[1]} take has no frame numbers: "
                               "match by time (--match time) or row order (--match index)")
        _, ia, ib = np.intersect1d(np.asarray(a_frames), np.asarray(b_frames), return_indices=True)
    elif mode == "time":
        if a_times is None or b_times is None:
            raise FacecapError("matching by time needs times on both takes")
        bt = b_times + time_offset
        tol = tolerance if tolerance is not None else 0.5 * min(_step(a_times), _step(bt))
        tol = tol if np.isfinite(tol) else 1e-6
        order = np.argsort(bt)
        pos = np.clip(np.searchsorted(bt[order], a_times), 1, max(len(bt) - 1, 1))
        left, right = order[np.maximum(pos - 1, 0)], order[np.minimum(pos, len(bt) - 1)]
        best = np.where(np.abs(bt[left] - a_times) <= np.abs(bt[right] - a_times), left, right)
        ok = np.abs(bt[best] - a_times) <= tol + 1e-9
        ia, ib = np.flatnonzero(ok), best[ok]
    else:
        raise FacecapError(f"unknown frame matching {mode!r} (auto, frame, time, index)")
    if not len(ia):
        raise FacecapError(f"the {names[0]} and {names[1]} frames do not overlap: {names[0]} "
                           f"{_span(a_frames, a_times)}, {names[1]} {_span(b_frames, b_times, time_offset)}"
                           "; check the files, or match differently (--match frame|time|index, --time-offset S)")
    return np.asarray(ia), np.asarray(ib)


def _span(frames, times, offset: float = 0.0) -> str:
    parts = []
    if frames is not None and len(frames):
        parts.append(f"frames {int(np.min(frames))}–{int(np.max(frames))}")
    if times is not None and len(times) and np.isfinite(times).any():
        parts.append(f"{np.nanmin(times) + offset:.3f}–{np.nanmax(times) + offset:.3f} s")
    return " / ".join(parts) or "(empty)"
