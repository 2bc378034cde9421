"""3D facial marker captures → blendshape weights (paper, "3D Spatial Constraints", eq. E_3D).

Inputs:

* marker trajectories: a CSV like ``../shared/data/mocap/animface_markers/`` (columns ``frame``,
  optional ``maya_time_film24``, ``time_s``, then ``<marker>_x``, ``<marker>_y``, ``<marker>_z``; empty
  cells = marker not seen) or a C3D file (read with the maintained ``c3d`` package; points with a
  negative residual are missing);
* a marker map: JSON ``{"marker name": vertex_index, …}`` saying which rig vertex each marker sits on.

Solve per frame (:func:`solve_marker_weights`):

1. Rigid alignment. Markers and rig differ by a similarity (units, head pose). A global scale is
   estimated once (Umeyama on the reference frame), then every frame is aligned rigidly (Kabsch)
   to the rig — head motion removed — with weights that favour the *stable* markers (forehead,
   nose bridge; any marker whose name contains one of ``stable_patterns``) and Huber-style
   reweighting of the rest, alternating with the weight solve: align to the current solved shape
   ``B0 + Bα`` so expression does not bias the pose.
2. Bounded fit ``min ‖B0 + Bα − T‖² + β‖α‖₁ + ε‖α‖²``, ``0 ≤ α ≤ 1``. With α ≥ 0 the L1 term is
   linear (β·Σα), so this is a strictly convex box QP, solved by projected Newton
   (:func:`solver.fitting.box_qp.solve_box_qp`). Completing the square gives the same problem as bounded least
   squares on ``‖[B; √ε I] α − [T − B0; −β/(2√ε)·1]‖²`` (``method="bvls"``: SciPy's ``lsq_linear``,
   exact but ~500× slower; kept as the reference the tests compare against).

By default targets are *delta-transferred*: ``T = B0 + (aligned markers − aligned reference frame)``,
so the performer's own resting face maps to the rig's neutral and only motion is solved
(``relative=False`` gives the paper's absolute targets, which also fit the identity difference).

Marker map for a new rig (:func:`marker_map_from_landmarks`): a neutral-ish marker frame is aligned
to the rig by a similarity on markers with obvious iBUG landmark equivalents (eye corners, nose
tip, mouth corners, brows, chin; :data:`ANIMFACE_TO_IBUG` for AnimFace names), then each marker takes
the nearest rig vertex among the candidate (face skin) vertices. ``solver/data/animface_ict_marker_map.json``
was made this way (see :func:`build_animface_ict_map`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_json, read_input_text
from ..geometry.align import umeyama

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
ANIMFACE_ICT_MAP = DATA_DIR / "animface_ict_marker_map.json"
STABLE_PATTERNS = ("forehead", "nosetop", "nose_top", "nosebridge", "nasion", "head_", "temple")

# AnimFace marker → iBUG-68 landmark (0-based), for the initial similarity alignment. The
# performer's L/R: AnimFace "L" markers have larger x, the performer's left as in ICT (+x left);
# iBUG 36–41 is the performer's right eye, 42–47 the left, 48 the right mouth corner, 54 the left.
ANIMFACE_TO_IBUG = {
    "Reyebrow_Outside": 17, "Reyebrow_M": 19, "Reyebrow_Inside": 21,
    "Leyebrow_Inside": 22, "Leyebrow_M": 24, "Leyebrow_Outside": 26,
    "NoseTop": 27, "NoseHead": 30,
    "Reye_Outside": 36, "Reye_Inside": 39, "Leye_Inside": 42, "Leye_Outside": 45,
    "Mouth_Rend": 48, "Mouth_Up": 51, "Mouth_Lend": 54, "Mouth_Down": 57, "Chin": 8,
}


@dataclass
class MarkerTrajectories:
    """``positions[t, m]`` = marker ``names[m]`` at ``times[t]`` (NaN when not seen)."""

    names: list[str]
    positions: np.ndarray  # (T, M, 3)
    times: np.ndarray      # (T,)
    frames: np.ndarray     # (T,) integer frame numbers
    units: str = ""
    path: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    def select(self, names: list[str]) -> np.ndarray:
        """Positions (T, len(names), 3) of the named markers."""
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise FacecapError(f"{self.path or 'markers'}: no markers named {missing}")
        return self.positions[:, [index[n] for n in names]]


# ================================================================ readers
def read_markers_csv(path: str | os.PathLike) -> MarkerTrajectories:
    """Read a marker CSV (``frame``, ``time_s`` …, ``<marker>_x/_y/_z``); errors name the line."""
    path = Path(path)
    text = read_input_text(path, "marker CSV")
    rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
    if not rows:
        raise InputFileError(f"{path}: empty marker CSV")
    header = [h.strip() for h in rows[0]]
    xyz = {}
    for i, h in enumerate(header):
        if len(h) > 2 and h[-2:].lower() in ("_x", "_y", "_z"):
            xyz.setdefault(h[:-2], {})[h[-1].lower()] = i
    names = [n for n, cols in xyz.items() if set(cols) == {"x", "y", "z"}]
    if not names:
        raise InputFileError(f"{path}:1: no '<marker>_x,<marker>_y,<marker>_z' columns in the header")
    lower = [h.lower() for h in header]
    t_col = next((lower.index(c) for c in ("time_s", "time") if c in lower), None)
    f_col = lower.index("frame") if "frame" in lower else None
    cols = np.array([[xyz[n][a] for a in "xyz"] for n in names])
    pos, times, frames = [], [], []
    for k, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputFileError(f"{path}:{k}: row has {len(row)} cells but the header has {len(header)}")
        try:
            vals = np.array([float(c) if c.strip() else math.nan for c in row])
        except ValueError:
            bad = next(c for c in row if c.strip() and not _is_number(c))
            raise InputFileError(f"{path}:{k}: {bad!r} is not a number") from None
        pos.append(vals[cols])
        frames.append(int(vals[f_col]) if f_col is not None and math.isfinite(vals[f_col]) else k - 2)
        times.append(vals[t_col] if t_col is not None else math.nan)
    if not pos:
        raise InputFileError(f"{path}: no data rows")
    _check_positions(np.array(pos), path)
    times_arr = np.array(times)
    if not np.isfinite(times_arr).all():
        times_arr = np.arange(len(pos), dtype=np.float64)  # no time column: frame index
    return MarkerTrajectories(names, np.array(pos), times_arr, np.array(frames), "", str(path))


#: Largest marker coordinate (capture units: mm, cm or m) a file may hold.
MAX_MARKER_COORDINATE = 1e6


def _check_positions(pos: np.ndarray, path) -> None:
    bad = np.isinf(pos) | (np.abs(np.nan_to_num(pos)) > MAX_MARKER_COORDINATE)
    if bad.any():
        raise InputFileError(f"{path}: frame {int(np.argwhere(bad)[0][0])}: a marker coordinate is infinite or "
                             f"beyond ±{MAX_MARKER_COORDINATE:g}; leave a marker that was not seen empty")
    if not np.isfinite(pos).any():
        raise InputFileError(f"{path}: no marker position in any frame (every cell empty)")


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_c3d(path: str | os.PathLike) -> MarkerTrajectories:
    """Read marker trajectories from a C3D file (``c3d`` package); invalid points become NaN."""
    try:
        import c3d
    except ImportError:
        raise FacecapError("reading C3D needs the 'c3d' package: pip install 'facecap[c3d]'") from None
    path = Path(path)
    from ..fileio import MAX_NPZ_BYTES, check_input_file

    check_input_file(path, "C3D file", MAX_NPZ_BYTES)
    try:
        with open(path, "rb") as fh:
            reader = c3d.Reader(fh)
            names = [str(n).strip() for n in reader.point_labels]
            rate = float(reader.point_rate)
            units = ""
            try:
                units = reader.get("POINT:UNITS").string_value.strip()
            except (AttributeError, KeyError, ValueError):
                pass
            pos, frames = [], []
            for fno, points, _analog in reader.read_frames():
                p = np.array(points[:, :3], dtype=np.float64)
                p[points[:, 3] < 0] = np.nan  # residual < 0: the point was not reconstructed
                pos.append(p)
                frames.append(int(fno))
    except InputFileError:
        raise
    except Exception as exc:  # noqa: BLE001 — the c3d package raises anything on a damaged file
        raise InputFileError(f"{path}: cannot read C3D ({type(exc).__name__}: {str(exc)[:100]})") from None
    if not pos:
        raise InputFileError(f"{path}: C3D file has no frames")
    if not (math.isfinite(rate) and rate > 0):
        raise InputFileError(f"{path}: C3D point rate {rate} is not a positive number")
    _check_positions(np.array(pos), path)
    frames_arr = np.array(frames)
    return MarkerTrajectories(names, np.array(pos), (frames_arr - frames_arr[0]) / rate, frames_arr, units,
                              str(path))


def read_markers(path: str | os.PathLike) -> MarkerTrajectories:
    """Read a marker CSV or a ``.c3d`` file."""
    return read_c3d(path) if str(path).lower().endswith(".c3d") else read_markers_csv(path)


def load_marker_map(path: str | os.PathLike, n_vertices: int | None = None) -> dict[str, int]:
    """Read a marker → vertex JSON ``{"name": index}`` and check the indices."""
    path = Path(path)
    data = read_input_json(path, "marker map")
    if isinstance(data, dict) and isinstance(data.get("markers"), dict):
        data = data["markers"]
    if not isinstance(data, dict) or not data:
        raise InputFileError(f"{path}: expected a JSON object {{\"marker name\": vertex_index, …}}")
    out = {}
    for name, v in data.items():
        if not isinstance(v, int) or isinstance(v, bool) or v < 0 or (n_vertices is not None and v >= n_vertices):
            raise InputFileError(f"{path}: marker {name!r} maps to {v!r}, which is not a vertex index"
                                 + (f" in [0, {n_vertices})" if n_vertices else ""))
        out[str(name)] = int(v)
    return out


# ================================================================ alignment
def stable_weights(names: list[str], patterns=STABLE_PATTERNS, stable: float = 10.0) -> np.ndarray:
    """Alignment weight per marker: ``stable`` for names matching a pattern, 1 otherwise."""
    return np.array([stable if any(p in n.lower() for p in patterns) else 1.0 for n in names])


# ================================================================ solving
@dataclass
class MarkerSolve:
    """Per-frame weights (T, N), the fit's RMS residual per frame (rig units) and the global scale."""

    weights: np.ndarray
    rms: np.ndarray
    scale: float
    marker_names: list[str]


def fit_weights_3d(B: np.ndarray, d: np.ndarray, beta: float = 1e-3, eps: float = 1e-6,
                   alpha0: np.ndarray | None = None, method: str = "qp") -> np.ndarray:
    """``argmin ‖Bα − d‖² + β‖α‖₁ + ε‖α‖²`` over ``0 ≤ α ≤ 1`` (B: (3M, N), d: (3M,)).

    ``method="qp"`` (default): the box QP ``½αᵀ(2BᵀB + 2εI)α + (β·1 − 2Bᵀd)ᵀα`` by projected Newton
    (:func:`solver.fitting.box_qp.solve_box_qp`, ~0.1 ms, warm-started from ``alpha0``); ``"bvls"``: SciPy's
    ``lsq_linear`` on the augmented least-squares system (the reference; ~50 ms per frame here).
    """
    if eps <= 0:
        raise ValueError("eps must be > 0 (the Tikhonov term makes the problem strictly convex)")
    N = B.shape[1]
    if method == "qp":
        from ..fitting.box_qp import solve_box_qp

        A = 2.0 * (B.T @ B) + 2.0 * eps * np.eye(N)
        c = beta - 2.0 * (B.T @ d)
        x0 = np.zeros(N) if alpha0 is None else alpha0
        return np.clip(solve_box_qp(A, c, x0, 0.0, 1.0, max_iter=50, tol=1e-12), 0.0, 1.0)
    se = math.sqrt(eps)
    A = np.vstack([B, se * np.eye(N)])
    b = np.concatenate([d, np.full(N, -beta / (2 * se))])
    return np.clip(lsq_linear(A, b, bounds=(0.0, 1.0), method="bvls").x, 0.0, 1.0)  # BVLS leaves ±1e-19


def solve_marker_weights(rig, traj: MarkerTrajectories, marker_map: dict[str, int], beta: float = 1e-3,
                         eps: float = 1e-6, relative: bool = True, reference_frame: int = 0,
                         stable_patterns=STABLE_PATTERNS, passes: int = 10,
                         tol: float = 1e-4) -> MarkerSolve:
    """Solve every frame of ``traj`` into rig weights (see module docstring).

    ``beta``/``eps`` are in rig units² (cm² for ICT). Pose and weights alternate (at most ``passes``
    times) until no weight changes by more than ``tol``. Frames where fewer than 4 mapped markers
    are seen get NaN weights.
    """
    names = [n for n in traj.names if n in marker_map]
    if len(names) < 4:
        raise FacecapError(f"only {len(names)} markers of the capture are in the marker map; need ≥ 4 "
                           f"(capture has {traj.names[:5]}…, map has {list(marker_map)[:5]}…)")
    verts = np.array([marker_map[n] for n in names])
    if verts.max() >= rig.n_vertices:
        raise FacecapError(f"marker map indexes vertex {verts.max()} but the rig has {rig.n_vertices}")
    P = traj.select(names)                                     # (T, M, 3)
    B0 = rig.neutral[verts].astype(np.float64)                 # (M, 3)
    Bd = rig.deltas[:, verts].astype(np.float64)               # (N, M, 3)
    Bmat = Bd.reshape(rig.n_shapes, -1).T                      # (3M, N)
    w_align = stable_weights(names, stable_patterns)

    ref = P[reference_frame]
    ok = np.isfinite(ref).all(1)
    if ok.sum() < 4:
        raise FacecapError(f"reference frame {reference_frame} sees only {ok.sum()} mapped markers")
    scale = umeyama(ref[ok], B0[ok], w_align[ok])[0]
    # the performer's resting markers in rig space (relative mode): motion is measured from here
    home = _align_frame(ref, B0, scale, w_align)[0] if relative else B0
    if relative:
        home = np.where(np.isfinite(home), home, B0)

    T_, N = len(P), rig.n_shapes
    W = np.full((T_, N), np.nan)
    rms = np.full(T_, np.nan)
    for k in range(T_):
        aligned, seen = _align_frame(P[k], home, scale, w_align)
        if aligned is None:
            continue
        rows = np.repeat(seen, 3)
        alpha = np.zeros(N)
        for _ in range(max(1, passes)):  # alternate pose and weights until the weights settle
            target = aligned - home + B0  # = aligned in absolute mode (home is B0)
            new = fit_weights_3d(Bmat[rows], (target - B0)[seen].ravel(), beta, eps, alpha)
            settled = np.abs(new - alpha).max() < tol
            alpha = new
            moved = np.tensordot(alpha, Bd, axes=1)
            # re-align to the solved shape so the expression does not bias the head pose
            aligned, _ = _align_frame(P[k], home + moved, scale, w_align, seen)
            if settled:
                break
        target = aligned - home + B0
        resid = (B0 + np.tensordot(alpha, Bd, axes=1) - target)[seen]
        W[k] = alpha
        rms[k] = float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1))))
    return MarkerSolve(W, rms, scale, names)


def _align_frame(points: np.ndarray, target: np.ndarray, scale: float, w_align: np.ndarray,
                 seen: np.ndarray | None = None):
    """Rigidly align one frame's (scaled) markers to ``target`` (M, 3): Kabsch + Huber reweighting."""
    seen = np.isfinite(points).all(1) & np.isfinite(target).all(1) if seen is None else seen
    if seen.sum() < 4:
        return None, seen
    src = scale * points[seen]
    dst = target[seen]
    w = w_align[seen].copy()
    for _ in range(3):  # IRLS: markers far off after alignment (moving skin) count less
        _, R, t = umeyama(src, dst, w, with_scale=False)
        r = np.linalg.norm(src @ R.T + t - dst, axis=1)
        c = 1.345 * max(float(np.median(r)), 1e-6)
        w = w_align[seen] * np.where(r <= c, 1.0, c / np.maximum(r, 1e-12))
    aligned = np.full_like(points, np.nan)
    aligned[seen] = src @ R.T + t
    return aligned, seen


# ================================================================ marker maps
def marker_map_from_landmarks(rig, traj: MarkerTrajectories, marker_to_landmark: dict[str, int],
                              candidates: np.ndarray | None = None, frame: int = 0) -> dict[str, int]:
    """Map every marker to its nearest rig vertex after a similarity alignment on landmark markers.

    ``marker_to_landmark``: marker name → iBUG landmark index (0–67) for markers with an obvious
    landmark equivalent; ``candidates``: the vertices markers may land on (default: all).
    """
    if rig.landmark_vertices is None:
        raise FacecapError("the rig needs landmark vertices to build a marker map")
    known = [n for n in marker_to_landmark if n in traj.names]
    if len(known) < 4:
        raise FacecapError(f"only {len(known)} markers have landmark equivalents; need ≥ 4")
    P = traj.positions[frame]
    idx = {n: i for i, n in enumerate(traj.names)}
    src = np.array([P[idx[n]] for n in known])
    dst = rig.neutral[[rig.landmark_vertices[marker_to_landmark[n]] for n in known]].astype(np.float64)
    good = np.isfinite(src).all(1)
    s, R, t = umeyama(src[good], dst[good])
    cand = np.arange(rig.n_vertices) if candidates is None else np.asarray(candidates, np.int64)
    from scipy.spatial import cKDTree

    tree = cKDTree(rig.neutral[cand].astype(np.float64))
    out = {}
    for n, p in zip(traj.names, P):
        if np.isfinite(p).all():
            out[n] = int(cand[tree.query(s * R @ p + t)[1]])
    return out


def build_animface_ict_map(rig, markers_csv: str | os.PathLike, vertex_indices_json: str | os.PathLike,
                           out: str | os.PathLike | None = None) -> dict[str, int]:
    """How ``solver/data/animface_ict_marker_map.json`` was made: AnimFace frame 0 (neutral) aligned
    to ICT by :data:`ANIMFACE_TO_IBUG`, nearest ICT face-mask vertex (``idx_to_fitting_verts``)."""
    traj = read_markers_csv(markers_csv)
    cand = np.asarray(json.loads(Path(vertex_indices_json).read_text())["idx_to_fitting_verts"], np.int64)
    mapping = marker_map_from_landmarks(rig, traj, ANIMFACE_TO_IBUG, cand, frame=0)
    if out is not None:
        from ..fileio import atomic_write_text

        atomic_write_text(out, json.dumps(mapping, indent=1) + "\n")
    return mapping
