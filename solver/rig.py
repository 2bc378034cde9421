"""Blendshape rigs: neutral vertices, per-shape deltas, names, landmark vertices, regions, faces.

Loaders:

* :func:`load_obj_folder` — one neutral OBJ plus one OBJ per expression with identical topology
  (``.obj`` or ``.obj.xz``), laid out as ``FOLDER/*.obj`` (neutral) + ``FOLDER/expressions/*.obj[.xz]``,
  or every OBJ in one folder with the neutral named ``*neutral*``;
* :func:`load_landmark_vertices` — a JSON list of 68 indices, or an object holding one under
  ``idx_to_landmark_verts``;
* :meth:`Rig.save` / :meth:`Rig.load` — a ``.npz`` cache.

:func:`load_rig` picks the loader from the path, caching parsed OBJ folders under
``~/.cache/facecap`` (``$FACECAP_CACHE``) so the second load takes milliseconds.

>>> import numpy as np
>>> rig = Rig(neutral=np.zeros((3, 3)), deltas=np.ones((1, 3, 3)), names=["jawOpen"])
>>> rig.shape([0.5])[0].tolist()
[0.5, 0.5, 0.5]
"""

from __future__ import annotations

import hashlib
import lzma
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputFileError, OutputFileError
from .fileio import read_input_json
from .fileio import OBJ_SUFFIXES, atomic_write_text, atomic_save_npz, obj_stem, read_npz
from .names import default_region

N_LANDMARKS = 68
REGION_PREFIX = "region_"
#: Motion (rig units; cm for ICT) above which a shape's vertex counts as part of that shape's
#: region ("mouth", "eyes"); the closed-loop benchmark's mouth/jaw metric uses it.
REGION_MOTION_THRESHOLD = 0.2
#: Keys of a landmark-vertex JSON (ICT-FaceKit's ``vertex_indices.json``) holding vertex regions.
REGION_KEYS = {"idx_to_fitting_verts": "face"}
#: Largest vertex coordinate a rig file may hold (rig units): far beyond any face in mm, cm or m.
MAX_COORDINATE = 1e6


@dataclass
class Rig:
    """A linear blendshape model ``V(α) = neutral + Σ αᵢ deltasᵢ``.

    Parameters
    ----------
    neutral : ndarray, shape (V, 3)
        The rest mesh's vertices (rig units).
    deltas : ndarray, shape (N, V, 3)
        Each shape's offset from the neutral.
    names : list of str
        The N shape names.
    landmark_vertices : ndarray, shape (68,), optional
        Vertex indices of the 68 iBUG landmarks, in iBUG order.
    regions : list of str, optional
        "upper"/"lower" per shape (default: from the names).
    face_indices, face_offsets, vertex_regions
        Polygons and named vertex sets (see below).

    Notes
    -----
    Attributes are plain arrays: ``neutral`` (V, 3), ``deltas`` (N, V, 3), ``names`` (N),
    ``landmark_vertices`` (68,) in iBUG order or ``None``, ``regions`` (N) of "upper"/"lower",
    ``face_indices`` + ``face_offsets`` (polygon i uses ``face_indices[face_offsets[i]:face_offsets[i+1]]``),
    ``vertex_regions`` (name → vertex indices) for the regions :meth:`vertex_region` does not
    derive by itself (e.g. ICT's hand-made face mask).
    """

    neutral: np.ndarray
    deltas: np.ndarray
    names: list[str]
    landmark_vertices: np.ndarray | None = None
    regions: list[str] | None = None
    face_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    face_offsets: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))
    vertex_regions: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.neutral = np.asarray(self.neutral, dtype=np.float32)
        self.deltas = np.asarray(self.deltas, dtype=np.float32)
        self.names = [str(n) for n in self.names]
        if self.deltas.shape != (len(self.names),) + self.neutral.shape:
            raise InputFileError(
                f"rig deltas have shape {self.deltas.shape}, expected "
                f"{(len(self.names),) + self.neutral.shape} (one per shape name, same vertex count)")
        if self.regions is None:
            self.regions = [default_region(n) for n in self.names]
        bad = [r for r in self.regions if r not in ("upper", "lower")]
        if len(self.regions) != len(self.names) or bad:
            raise InputFileError("rig regions must be 'upper' or 'lower', one per shape")
        if self.landmark_vertices is not None:
            self.landmark_vertices = check_landmark_vertices(self.landmark_vertices, self.n_vertices)
        self.vertex_regions = {str(k): check_vertex_set(v, self.n_vertices, f"vertex region {k!r}")
                               for k, v in dict(self.vertex_regions).items()}
        self._derived_regions: dict[str, np.ndarray] = {}

    @property
    def n_shapes(self) -> int:
        return len(self.names)

    @property
    def n_vertices(self) -> int:
        return self.neutral.shape[0]

    @property
    def upper_mask(self) -> np.ndarray:
        """Boolean (N,) mask of upper-face shapes."""
        return np.array([r == "upper" for r in self.regions], dtype=bool)

    def shape(self, weights) -> np.ndarray:
        """Vertices (V, 3) for weights (N,), in float64."""
        w = np.asarray(weights, dtype=np.float64)
        return self.neutral.astype(np.float64) + np.tensordot(w, self.deltas, axes=1)

    def landmark_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """``(neutral (68, 3), deltas (N, 68, 3))`` of the landmark vertices, float64."""
        if self.landmark_vertices is None:
            raise InputFileError("the rig has no landmark vertices: pass --landmark-vertices FILE "
                                 "(a JSON list of 68 vertex indices in iBUG order)")
        idx = self.landmark_vertices
        return self.neutral[idx].astype(np.float64), self.deltas[:, idx].astype(np.float64)

    def vertex_region(self, name: str) -> np.ndarray:
        """Vertex indices of a named region: the stored one, else derived from the shapes.

        ``"face"`` — the frontal face skin the metrics use (stored for ICT: its
        ``idx_to_fitting_verts``); derived: every vertex some shape moves by more than 0.01 rig units.
        ``"mouth"`` — face vertices some ``jaw*``/``mouth*`` shape moves by at least
        :data:`REGION_MOTION_THRESHOLD`; ``"eyes"`` — likewise for ``eye*`` shapes (lids).
        """
        if name in self.vertex_regions:
            return self.vertex_regions[name]
        if name not in self._derived_regions:
            self._derived_regions[name] = self._derive_region(name)
        return self._derived_regions[name]

    def _derive_region(self, name: str) -> np.ndarray:
        mag = np.linalg.norm(self.deltas, axis=2)  # (N, V)
        if name == "face":
            return np.flatnonzero(mag.max(0) > 0.01)
        prefixes = {"mouth": ("jaw", "mouth"), "eyes": ("eye",)}.get(name)
        if prefixes is None:
            raise KeyError(f"unknown vertex region {name!r} (known: face, mouth, eyes, "
                           f"{', '.join(self.vertex_regions) or 'no stored ones'})")
        face = self.vertex_region("face")
        sel = [i for i, n in enumerate(self.names) if n.lower().startswith(prefixes)]
        if not sel:
            return face[:0]
        return face[mag[sel][:, face].max(0) >= REGION_MOTION_THRESHOLD]

    def faces(self) -> list[np.ndarray]:
        """Polygons as a list of vertex-index arrays."""
        o = self.face_offsets
        return [self.face_indices[o[i]:o[i + 1]] for i in range(len(o) - 1)]

    def with_landmarks(self, landmark_vertices) -> "Rig":
        """This rig with other landmark vertices (arrays are shared, not copied)."""
        return Rig(self.neutral, self.deltas, self.names, landmark_vertices, list(self.regions),
                   self.face_indices, self.face_offsets, dict(self.vertex_regions))

    def with_vertex_regions(self, **regions: np.ndarray) -> "Rig":
        """This rig with (more) stored vertex regions (arrays are shared, not copied)."""
        return Rig(self.neutral, self.deltas, self.names, self.landmark_vertices, list(self.regions),
                   self.face_indices, self.face_offsets, {**self.vertex_regions, **regions})

    def subset(self, names: list[str]) -> "Rig":
        """A rig with only the named shapes, in the given order."""
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise InputFileError(f"rig has no shapes named {missing}")
        sel = [index[n] for n in names]
        return Rig(self.neutral, self.deltas[sel], list(names), self.landmark_vertices,
                   [self.regions[i] for i in sel], self.face_indices, self.face_offsets,
                   dict(self.vertex_regions))

    def save(self, path: str | os.PathLike) -> None:
        """Write the rig as ``.npz`` (atomically)."""
        arrays = dict(neutral=self.neutral, deltas=self.deltas, names=np.array(self.names),
                      regions=np.array(self.regions), face_indices=self.face_indices,
                      face_offsets=self.face_offsets, format=np.array("facecap-rig-1"))
        if self.landmark_vertices is not None:
            arrays["landmark_vertices"] = self.landmark_vertices
        for name, idx in self.vertex_regions.items():
            arrays[REGION_PREFIX + name] = idx
        atomic_save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Rig":
        """Read a rig written by :meth:`save` (every array checked: shapes, finite, indices in range)."""
        path = Path(path)
        data = read_npz(path, "rig")
        if "format" not in data or str(data["format"]) != "facecap-rig-1":
            raise InputFileError(f"{path}: not a facecap rig .npz (no 'format' marker)")
        try:
            lmv = data["landmark_vertices"] if "landmark_vertices" in data else None
            regions = {k[len(REGION_PREFIX):]: data[k] for k in data if k.startswith(REGION_PREFIX)}
            rig = cls(data["neutral"], data["deltas"], list(data["names"]), lmv,
                      list(data["regions"]), data["face_indices"], data["face_offsets"], regions)
        except InputFileError as exc:
            raise InputFileError(f"{path}: {exc}") from None
        except (ValueError, KeyError, TypeError, IndexError, OverflowError) as exc:
            raise InputFileError(f"{path}: cannot read rig .npz ({exc})") from None
        check_rig_arrays(rig, path)
        return rig


def check_rig_arrays(rig: "Rig", source) -> None:
    """A loaded rig's arrays are usable: vertices (V, 3) finite, polygon indices in range."""
    if rig.neutral.ndim != 2 or rig.neutral.shape[1] != 3 or rig.n_vertices == 0:
        raise InputFileError(f"{source}: rig vertices have shape {rig.neutral.shape}, expected (V, 3)")
    if not (np.isfinite(rig.neutral).all() and np.isfinite(rig.deltas).all()):
        raise InputFileError(f"{source}: the rig's vertices contain NaN or infinite values")
    if max(np.abs(rig.neutral).max(), np.abs(rig.deltas).max(initial=0.0)) > MAX_COORDINATE:
        raise InputFileError(f"{source}: the rig's vertex coordinates exceed {MAX_COORDINATE:g} rig units; "
                             "export it in centimetres or metres")
    if rig.n_shapes == 0:
        raise InputFileError(f"{source}: the rig has no shapes (blendshapes); a rig needs a neutral and "
                             "at least one expression")
    # compared as the weights CSV's readers compare its columns: ignoring case and outer spaces
    keys = [str(n).strip().lower() for n in rig.names]
    if "" in keys:
        raise InputFileError(f"{source}: shape {keys.index('') + 1} has an empty "
                             "name; every shape needs a name (its column in the weights CSV)")
    counts = Counter(keys)
    dup = sorted({n for n, k in zip(rig.names, keys) if counts[k] > 1})
    if dup:
        raise InputFileError(f"{source}: several shapes are named {', '.join(dup[:5])}; shape names "
                             "must be unique (ignoring case, as the weights CSV's columns are read)")
    fi, fo = np.asarray(rig.face_indices), np.asarray(rig.face_offsets)
    if (fi.ndim != 1 or fo.ndim != 1 or fo.size < 1 or fo[0] != 0 or fo[-1] != fi.size
            or (np.diff(fo) < 0).any() or (fi.size and (fi.min() < 0 or fi.max() >= rig.n_vertices))):
        raise InputFileError(f"{source}: the rig's polygons are inconsistent (indices out of range "
                             "or offsets not increasing); write the rig again")


def check_landmark_vertices(indices, n_vertices: int) -> np.ndarray:
    """Validate 68 distinct integer vertex indices in ``[0, n_vertices)``.

    >>> check_landmark_vertices([0] * 68, 100)
    Traceback (most recent call last):
    ...
    solver.errors.InputFileError: landmark vertices: index 0 is listed 68 times (landmarks 0, 1, 2 …); each of the 68 landmarks needs its own vertex
    """
    arr = np.asarray(indices)
    if arr.ndim != 1 or arr.shape[0] != N_LANDMARKS:
        raise InputFileError(f"landmark vertices: expected {N_LANDMARKS} indices (iBUG order), "
                             f"got {arr.size}")
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputFileError("landmark vertices must be integer vertex indices")
    if not np.issubdtype(arr.dtype, np.integer):
        if not (np.isfinite(arr).all() and np.all(np.mod(arr, 1) == 0)):
            raise InputFileError("landmark vertices must be integer vertex indices")
        if np.abs(arr).max() > np.iinfo(np.int64).max / 2:
            raise InputFileError("landmark vertex indices are out of range")
    arr = arr.astype(np.int64)
    bad = arr[(arr < 0) | (arr >= n_vertices)]
    if bad.size:
        raise InputFileError(f"landmark vertex indices {bad[:5].tolist()} are out of range for a "
                             f"rig with {n_vertices} vertices")
    values, counts = np.unique(arr, return_counts=True)
    if (counts > 1).any():
        v = int(values[np.argmax(counts)])
        where = np.flatnonzero(arr == v)
        raise InputFileError(f"landmark vertices: index {v} is listed {len(where)} times (landmarks "
                             f"{', '.join(map(str, where[:3]))}{' …' if len(where) > 3 else ''}); "
                             "each of the 68 landmarks needs its own vertex")
    return arr


def check_vertex_set(indices, n_vertices: int, what: str) -> np.ndarray:
    """Validate a set of integer vertex indices in ``[0, n_vertices)``."""
    try:
        arr = np.asarray(indices)
        integral = arr.dtype != bool and (np.issubdtype(arr.dtype, np.integer) or (
            np.issubdtype(arr.dtype, np.floating) and np.isfinite(arr).all() and np.all(np.mod(arr, 1) == 0)))
    except (TypeError, ValueError):
        integral = False
    if not integral or arr.ndim != 1:
        raise InputFileError(f"{what}: expected a list of integer vertex indices")
    if arr.size and (arr.min() < 0 or arr.max() >= n_vertices):
        raise InputFileError(f"{what}: vertex indices must lie in 0..{n_vertices - 1}")
    return arr.astype(np.int64)


def load_vertex_regions(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Vertex regions stored beside the landmark vertices in a JSON object (:data:`REGION_KEYS`)."""
    data = read_input_json(path, "landmark-vertex file")
    if not isinstance(data, dict):
        return {}
    return {name: check_vertex_set(data[key], np.iinfo(np.int64).max, f"{path}: {key}")
            for key, name in REGION_KEYS.items() if isinstance(data.get(key), list)}


#: Landmark-vertex files an OBJ-set folder may hold (ICT-FaceKit ships ``vertex_indices.json``),
#: used when no landmark file is given (:func:`find_landmark_file`).
LANDMARK_FILE_NAMES = ("vertex_indices.json", "landmark_vertices.json")


def find_landmark_file(rig_path: str | os.PathLike) -> Path | None:
    """The landmark-vertex JSON inside an OBJ-set folder (one of :data:`LANDMARK_FILE_NAMES`), or
    None (also for a rig ``.npz``, which keeps its landmark vertices itself).

    >>> find_landmark_file("no/such/folder") is None
    True
    """
    folder = Path(rig_path)
    if not folder.is_dir():
        return None
    return next((folder / n for n in LANDMARK_FILE_NAMES if (folder / n).is_file()), None)


def load_landmark_vertices(path: str | os.PathLike, n_vertices: int | None = None) -> np.ndarray:
    """Read 68 landmark vertex indices from JSON (a list, or ``{"idx_to_landmark_verts": [...]}``)."""
    path = Path(path)
    data = read_input_json(path, "landmark-vertex file")
    if isinstance(data, dict):
        for key in ("idx_to_landmark_verts", "landmark_vertices", "landmarks"):
            if key in data:
                data = data[key]
                break
        else:
            raise InputFileError(f"{path}: JSON object has no 'idx_to_landmark_verts' list")
    if not isinstance(data, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                             for v in data):
        raise InputFileError(f"{path}: expected a JSON list of 68 vertex indices")
    try:
        return check_landmark_vertices(data, n_vertices if n_vertices is not None else np.iinfo(np.int64).max)
    except InputFileError as exc:
        raise InputFileError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------------------- OBJ
def _open_text(path: Path) -> str:
    try:
        if path.suffix == ".xz":
            with lzma.open(path, "rt", encoding="utf-8", errors="replace") as fh:
                return fh.read()
        return path.read_text(encoding="utf-8", errors="replace")
    except (OSError, lzma.LZMAError, EOFError) as exc:
        raise InputFileError(f"{path}: cannot read OBJ ({exc})") from None


#: Token counts of a ``v`` line: ``x y z``, ``x y z w`` (the OBJ spec's optional weight) and the
#: common vertex-colour extension ``x y z r g b`` (``x y z r g b a``); any other count is refused.
OBJ_VERTEX_TOKENS = (3, 4, 6, 7)


def read_obj(path: str | os.PathLike, with_faces: bool = True):
    """Vertices (V, 3) and, if asked, ``(face_indices, face_offsets)`` (0-based) of an OBJ file.

    As the OBJ spec says: a ``v`` line is ``x y z`` with an optional weight ``w`` or the common
    per-vertex colour ``r g b`` (on some vertices only, too); only ``x y z`` are kept. A negative
    face index is relative to the vertices read *so far* (``-1`` is the last ``v`` line above the
    face). Every problem is one :class:`InputFileError` naming the line: a malformed or non-finite
    (``inf``, ``nan``) vertex, a face corner that is not a vertex number or refers to no vertex.
    """
    path = Path(path)
    text = _open_text(path)
    vert_lines, vert_numbers, face_lines = [], [], []
    for number, line in enumerate(text.splitlines(), 1):
        head = line[:2]
        if head in ("v ", "v\t"):
            vert_lines.append(line[2:])
            vert_numbers.append(number)
        elif with_faces and head in ("f ", "f\t"):
            face_lines.append((number, len(vert_lines), line[2:]))
    if not vert_lines:
        raise InputFileError(f"{path}: OBJ file has no vertices")
    verts = _obj_vertices(path, vert_lines, vert_numbers)
    if not with_faces:
        return verts
    indices, offsets = [], [0]
    for number, n_before, line in face_lines:
        for tok in line.split():
            try:
                c = int(tok.split("/")[0])
            except ValueError:
                raise InputFileError(f"{path}: line {number}: malformed face 'f {line.strip()[:40]}' "
                                     "(vertex numbers expected)") from None
            i = c - 1 if c > 0 else n_before + c  # negative: relative to the vertices read so far
            if c == 0 or not 0 <= i < len(vert_lines):
                raise InputFileError(f"{path}: line {number}: face corner {c} refers to a vertex that "
                                     f"does not exist ({n_before} vertices above it, {len(vert_lines)} "
                                     "in the file)")
            indices.append(i)
        offsets.append(len(indices))
    return verts, (np.array(indices, np.int32), np.array(offsets, np.int32))


def _obj_vertices(path: Path, vert_lines: list[str], vert_numbers: list[int]) -> np.ndarray:
    """(V, 3) float64 of the ``v`` lines' first three numbers; the others checked to be numbers.
    Every token is parsed in one NumPy call (a per-line list of lists is several times slower on
    a 26k-vertex rig); the first three of each line are then picked by their offsets."""
    rows = [ln.split() for ln in vert_lines]
    counts = np.fromiter(map(len, rows), np.int64, len(rows))
    bad = np.flatnonzero(~np.isin(counts, OBJ_VERTEX_TOKENS))
    if bad.size:
        k = int(bad[0])
        raise InputFileError(f"{path}: line {vert_numbers[k]}: a 'v' line needs x y z (optionally w, or a "
                             f"colour r g b), found {counts[k]} values")
    try:
        flat = np.array(" ".join(vert_lines).split(), dtype=np.float64)
    except ValueError:
        number = next(n for row, n in zip(rows, vert_numbers) if not _all_numbers(row))
        raise InputFileError(f"{path}: line {number}: a 'v' line holds something that is not a "
                             "number") from None
    if (counts == 3).all():
        verts = flat.reshape(-1, 3)
    else:
        starts = np.cumsum(counts) - counts
        verts = flat[starts[:, None] + np.arange(3)]
    bad = np.flatnonzero(~np.isfinite(verts).all(axis=1))
    if bad.size:
        raise InputFileError(f"{path}: line {vert_numbers[bad[0]]}: a vertex coordinate is not finite "
                             f"({' '.join(rows[bad[0]][:3])}); export the mesh again")
    return verts


def _all_numbers(tokens: list[str]) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def _obj_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.name.lower().endswith(OBJ_SUFFIXES))


def find_obj_set(folder: str | os.PathLike) -> tuple[Path, list[Path]]:
    """``(neutral OBJ, expression OBJs)`` of an OBJ-set folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: rig folder not found")
    top = _obj_files(folder)
    expr_dir = folder / "expressions"
    if expr_dir.is_dir() and top:
        neutrals = [p for p in top if "neutral" in p.name.lower()] or top
        return neutrals[0], _obj_files(expr_dir)
    neutrals = [p for p in top if "neutral" in p.name.lower()]
    if not neutrals:
        raise InputFileError(f"{folder}: no neutral OBJ found (name one '*neutral*.obj', or put "
                             "the expressions in an 'expressions/' sub-folder)")
    return neutrals[0], [p for p in top if p != neutrals[0]]


def load_obj_folder(folder: str | os.PathLike, landmark_vertices=None) -> Rig:
    """Build a rig from an OBJ set (neutral + one OBJ per expression, identical topology)."""
    neutral_path, expr_paths = find_obj_set(folder)
    if not expr_paths:
        raise InputFileError(f"{folder}: no expression OBJs found beside the neutral")
    neutral, (fi, fo) = read_obj(neutral_path)
    deltas = np.empty((len(expr_paths),) + neutral.shape, np.float32)
    for k, p in enumerate(expr_paths):
        verts = read_obj(p, with_faces=False)
        if verts.shape != neutral.shape:
            raise InputFileError(f"{p}: has {verts.shape[0]} vertices but the neutral "
                                 f"{neutral_path.name} has {neutral.shape[0]}: all OBJs of a rig "
                                 "need identical topology")
        deltas[k] = verts - neutral
    names = [obj_stem(p.name) for p in expr_paths]
    rig = Rig(neutral, deltas, names, landmark_vertices, None, fi, fo)
    check_rig_arrays(rig, folder)
    return rig


def _cache_dir() -> Path:
    return Path(os.environ.get("FACECAP_CACHE", Path.home() / ".cache" / "facecap"))


def _folder_fingerprint(folder: Path) -> str:
    """A key of the OBJ set's *content*: each file's role, name and a hash of its bytes.

    Not path + size + mtime: archive extraction and copies keep sizes and times, so two
    equal-size files swapped would give the old shapes. Hashing is ~1 GB/s (ICT's 54 OBJs, 0.1 s),
    far below parsing them."""
    neutral, exprs = find_obj_set(folder)
    h = hashlib.sha256(b"facecap-obj-set-2\n")
    for role, p in [("neutral", neutral), *(("expression", p) for p in exprs)]:
        h.update(f"{role}|{p.name}|".encode())
        try:
            with open(p, "rb") as fh:
                h.update(hashlib.file_digest(fh, "sha256").digest())
        except OSError as exc:
            raise InputFileError(f"{p}: cannot read OBJ ({exc.strerror or exc})") from None
    return h.hexdigest()[:24]


def load_rig(path: str | os.PathLike, landmark_vertices: str | os.PathLike | np.ndarray | None = None,
             use_cache: bool = True) -> Rig:
    """Load a rig from an OBJ-set folder or a ``.npz``; optionally attach landmark vertices.

    Parameters
    ----------
    path : str or PathLike
        An OBJ-set folder (a neutral OBJ plus one OBJ per expression; ICT's ``.obj.xz`` too) or a
        rig ``.npz`` (:meth:`Rig.save`).
    landmark_vertices : str, PathLike or ndarray, optional
        A JSON path or an array of 68 vertex indices.
    use_cache : bool, default True
        Reuse the parsed OBJ set from the rig cache (keyed on the files' content).

    Returns
    -------
    Rig
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: rig not found (give an OBJ-set folder or a rig .npz)")
    if path.is_dir():
        rig = None
        cache = _cache_dir() / f"rig-{_folder_fingerprint(path)}.npz" if use_cache else None
        if cache is not None and cache.exists():
            try:
                rig = Rig.load(cache)
            except InputFileError:
                rig = None
        if rig is None:
            rig = load_obj_folder(path)
            if cache is not None:
                try:
                    rig.save(cache)
                except (OSError, OutputFileError):
                    pass  # a read-only home only costs speed
    elif path.suffix == ".npz":
        rig = Rig.load(path)
    else:
        raise InputFileError(f"{path}: unknown rig format (expected an OBJ-set folder or .npz)")
    if landmark_vertices is not None:
        regions = {}
        if isinstance(landmark_vertices, (str, os.PathLike)):
            regions = load_vertex_regions(landmark_vertices)
            landmark_vertices = load_landmark_vertices(landmark_vertices, rig.n_vertices)
        rig = rig.with_landmarks(landmark_vertices)
        if regions:
            rig = rig.with_vertex_regions(**regions)
    return rig


def obj_set_paths(names: list[str], folder: str | os.PathLike) -> list[Path]:
    """The files :func:`write_obj_set` writes: ``neutral.obj``, then ``expressions/<name>.obj``."""
    folder = Path(folder)
    return [folder / "neutral.obj", *(folder / "expressions" / f"{name}.obj" for name in names)]


def write_obj_set(rig: Rig, folder: str | os.PathLike, where=None) -> Path:
    """Write ``rig`` as an OBJ set that :func:`load_obj_folder` reads back: ``neutral.obj`` and
    ``expressions/<name>.obj`` (same faces).  Each file is written atomically; ``where`` maps each
    target to the path actually written (an :meth:`solver.fileio.OutputPlan.staged`, so the whole
    set appears at once)."""
    folder = Path(folder)
    if where is None:
        (folder / "expressions").mkdir(parents=True, exist_ok=True)
        where = lambda p: p   # noqa: E731
    o = rig.face_offsets
    face_text = "".join("f " + " ".join(str(i + 1) for i in rig.face_indices[o[k]:o[k + 1]]) + "\n"
                        for k in range(len(o) - 1))

    def write(path: Path, verts: np.ndarray) -> None:
        atomic_write_text(where(path), "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in verts) + face_text)

    paths = obj_set_paths(rig.names, folder)
    write(paths[0], rig.neutral)
    for path, delta in zip(paths[1:], rig.deltas):
        write(path, rig.neutral + delta)
    return folder
