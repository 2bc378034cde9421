"""Reading and writing 68-point iBUG landmark tracks.

Formats (detected from the file's content, not only its extension):

* **solver CSV** — header ``frame,time,x0,y0,…,x67,y67``; pixel coordinates, 0-based (the centre of the
  top-left pixel is (0, 0)); a lost frame has ``frame`` and ``time`` and 136 empty cells. An optional
  first line ``# width=640 height=360`` records the image size (lines starting with ``#`` are comments).
  Optionally six more columns ``iris_rx,iris_ry,iris_rc,iris_lx,iris_ly,iris_lc``: the iris / pupil
  centre and its confidence of the performer's right and left eye (:mod:`solver.landmarks.eyes`;
  empty cells = no centre). Files without them read as before (no eyes).
  Optionally, after those, ``score_<ARKit name>`` columns: the detector's own blendshape scores
  (:mod:`solver.landmarks.scores`; MediaPipe's), all empty on a frame without them.
* **OpenFace 2.0 CSV** (``FeatureExtraction`` output) — columns ``frame, face_id, timestamp, confidence,
  success, …, x_0…x_67, y_0…y_67, …`` (names may have leading spaces). OpenFace numbers frames from 1;
  they are converted to 0-based. Rows with ``success`` = 0 become lost frames. With several faces the
  lowest ``face_id`` is kept. With a ``timestamp`` column every row needs a finite one (a NaN or
  empty cell is refused with its line: the take is never re-timed); without it, 30 fps is assumed.
  A duplicated column is refused.
* **iBUG .pts** — ``version: 1`` / ``n_points: 68`` / ``{`` / 68 lines ``x y`` / ``}``, 1-based pixel
  coordinates (converted to 0-based). One frame.
* **JSON** — ``{"format": "facecap-landmarks", "version": 1, "width": W, "height": H,
  "frames": [{"frame": 0, "time": 0.0, "points": [[x, y], …] or null}, …]}``, each frame optionally
  with ``"eyes": [[x, y, confidence] or null, [x, y, confidence] or null]`` (right, left eye); also accepted: a bare list
  of 68 ``[x, y]`` pairs or ``{"points": [[x, y], …]}`` (one frame, 0-based).

:func:`read_landmarks` ends in :func:`check_track` (frames and times increasing,
a sane image size); all writers are atomic (:mod:`solver.fileio`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Iterator

import numpy as np

from ..errors import InputFileError
from ..fileio import read_input_text
from ..fileio import atomic_open, atomic_write_text

if TYPE_CHECKING:     # scores.py imports OpenCV and MediaPipe's loader; a landmark file needs neither
    from .scores import TakeScores

N_POINTS = 68
SOLVER_COLUMNS = ["frame", "time"] + [f"{a}{i}" for i in range(N_POINTS) for a in ("x", "y")]
#: Optional iris-centre columns after the landmarks: x, y, confidence of the right, then the left eye.
IRIS_COLUMNS = [f"iris_{e}{a}" for e in ("r", "l") for a in ("x", "y", "c")]
#: Prefix of the optional blendshape-score columns (after the iris columns, if any).
SCORE_PREFIX = "score_"
JSON_FORMAT = "facecap-landmarks"
#: Bounds of a track's frame indices (11 days at 1000 fps) and image sides.
MAX_FRAME_INDEX = 10**9
MAX_IMAGE_SIDE = 100_000
#: Bounds of a track's average frame rate, frames per second (those of ``landmarks --fps``).
MIN_TRACK_FPS, MAX_TRACK_FPS = 0.01, 1000.0


@dataclass
class LandmarkTrack:
    """A sequence of 68-point landmark frames.

    Attributes:
        frames: (T,) int64 frame indices (0-based).
        times: (T,) float64 timestamps in seconds.
        points: (T, 68, 2) float64 pixel coordinates (0-based); a lost frame is a row of NaN.
        width, height: image size in pixels when known, else None.
        eyes: (T, 2, 3) iris centres ``x, y, confidence`` of the performer's right and left eye
            (:mod:`solver.landmarks.eyes`; NaN rows where an eye has none), or None when the source
            gave no eyes.
    """

    frames: np.ndarray
    times: np.ndarray
    points: np.ndarray
    width: int | None = None
    height: int | None = None
    source: str | None = field(default=None, compare=False)
    #: How the points were already smoothed ("kalman": ``python -m solver landmarks --smooth``), or None
    #: (raw detections). A solve does not smooth such a track again (no double smoothing).
    smoothed: str | None = field(default=None, compare=False)
    eyes: np.ndarray | None = field(default=None, compare=False)
    #: The detector's own blendshape scores (:class:`~solver.landmarks.scores.TakeScores`), or None.
    scores: TakeScores | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64).reshape(-1, N_POINTS, 2)
        n = self.points.shape[0]
        self.frames = np.asarray(self.frames, dtype=np.int64).reshape(-1)
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        if self.frames.shape[0] != n or self.times.shape[0] != n:
            raise ValueError(f"LandmarkTrack: {n} point frames but {self.frames.shape[0]} frame "
                             f"indices and {self.times.shape[0]} times")
        # A frame is either fully present or fully lost: partial NaN rows are normalised to lost.
        partial = np.isnan(self.points).any(axis=(1, 2))
        self.points[partial] = np.nan
        if self.eyes is not None:
            self.eyes = np.array(self.eyes, dtype=np.float64).reshape(-1, 2, 3)
            if self.eyes.shape[0] != n:
                raise ValueError(f"LandmarkTrack: {n} point frames but {self.eyes.shape[0]} eye rows")
            self.eyes[partial] = np.nan
            self.eyes[np.isnan(self.eyes).any(axis=2)] = np.nan

    def get_eyes(self, i: int) -> np.ndarray | None:
        """Eyes (2, 3) of the i-th row (NaN rows for eyes without a centre), or None without eyes."""
        return None if self.eyes is None else self.eyes[i].copy()

    def eyes_by_frame(self) -> dict[int, np.ndarray] | None:
        """Frame index → eyes (2, 3) for rows with at least one eye, or None without eyes."""
        if self.eyes is None:
            return None
        seen = np.isfinite(self.eyes[:, :, 0]).any(axis=1)
        return {int(self.frames[i]): self.eyes[i].copy() for i in np.flatnonzero(seen)}

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def lost(self) -> np.ndarray:
        """(T,) bool: True where the frame has no landmarks."""
        return np.isnan(self.points).any(axis=(1, 2))

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(width, height) when known."""
        if self.width is None or self.height is None:
            return None
        return int(self.width), int(self.height)

    def get(self, i: int) -> np.ndarray | None:
        """Landmarks (68, 2) of the i-th row, or None when that frame is lost."""
        p = self.points[i]
        return None if np.isnan(p).any() else p.copy()

    def __iter__(self) -> Iterator[tuple[int, float, np.ndarray | None]]:
        """Yields ``(frame, time, points (68, 2) or None)`` — the same shape as the video iterator."""
        for i in range(len(self)):
            yield int(self.frames[i]), float(self.times[i]), self.get(i)

    @classmethod
    def from_frames(cls, items: Iterable[tuple[int, float, np.ndarray | None]],
                    width: int | None = None, height: int | None = None,
                    eyes: dict[int, np.ndarray] | None = None, scores=None) -> "LandmarkTrack":
        """Build from ``(frame, time, points or None)`` tuples (e.g. ``iter_video_landmarks``);
        ``eyes`` maps frame indices to their (2, 3) eyes (None: the track has no eyes); ``scores``
        the detector's blendshape scores (:class:`~solver.landmarks.scores.TakeScores`)."""
        frames, times, pts = [], [], []
        for frame, time, p in items:
            frames.append(frame)
            times.append(time)
            pts.append(np.full((N_POINTS, 2), np.nan) if p is None
                       else np.asarray(p, dtype=np.float64).reshape(N_POINTS, 2))
        points = np.stack(pts) if pts else np.zeros((0, N_POINTS, 2))
        eye_rows = None if eyes is None else eyes_rows(frames, eyes)
        return cls(np.array(frames, dtype=np.int64), np.array(times, dtype=np.float64), points,
                   width, height, eyes=eye_rows, scores=scores)

    @classmethod
    def single(cls, points: np.ndarray, width: int | None = None,
               height: int | None = None) -> "LandmarkTrack":
        """A one-frame track (frame 0, time 0) — for a photo."""
        return cls(np.array([0]), np.array([0.0]), np.asarray(points, dtype=np.float64)[None],
                   width, height)


def eyes_rows(frames, eyes: dict[int, np.ndarray]) -> np.ndarray:
    """(T, 2, 3) eyes for ``frames`` from a frame → eyes mapping (NaN where a frame has none)."""
    out = np.full((len(frames), 2, 3), np.nan)
    for i, f in enumerate(frames):
        e = eyes.get(int(f))
        if e is not None:
            out[i] = np.asarray(e, dtype=np.float64).reshape(2, 3)
    return out


# --------------------------------------------------------------------------------------- reading

def read_landmarks(path: str | os.PathLike) -> LandmarkTrack:
    """Read a landmark file in any supported format (see module docstring).

    Parameters
    ----------
    path : str or PathLike
        A facecap or OpenFace CSV, a ``.pts`` or a JSON landmark file.

    Returns
    -------
    LandmarkTrack
        Frames, times and (T, 68, 2) points (NaN rows = lost), checked by :func:`check_track`.
    """
    path = Path(path)
    text = read_input_text(path, "landmark file")
    stripped = text.lstrip()
    if not stripped:
        raise InputFileError(f"{path}: file is empty")
    if stripped[0] in "[{":
        track = _parse_json(text, path)
    elif stripped.startswith("version") or stripped.startswith("n_points") or path.suffix.lower() == ".pts":
        track = _parse_pts(text, path)
    else:
        track = _parse_csv(text, path)
    track.source = str(path)
    track.smoothed = _smoothed_marker(text)

    return check_track(track, path)


def _num(cell: str, path: Path, line: int, column: str) -> float:
    try:
        return float(cell)
    except ValueError:
        raise InputFileError(f"{path}, line {line}: column '{column}' is not a number: {cell!r}") from None


def _index(cell: str, path: Path, line: int, column: str) -> int:
    v = _num(cell, path, line, column)
    if not (math.isfinite(v) and v == int(v) and 0 <= v <= MAX_FRAME_INDEX + 1):
        raise InputFileError(f"{path}, line {line}: column '{column}' must be a whole number ≥ 0, got {cell!r}")
    return int(v)


def _parse_csv(text: str, path: Path) -> LandmarkTrack:
    lines = text.splitlines()
    width = height = None
    header_line = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            width, height = _parse_size_comment(s, width, height)
            continue
        header_line = i
        break
    if header_line is None:
        raise InputFileError(f"{path}: no header line; expected 'frame,time,x0,y0,…,x67,y67' "
                             "or an OpenFace 2.0 CSV")
    header = [h.strip() for h in next(csv.reader([lines[header_line]]))]
    body = ((i + 1, row) for i, row in enumerate(csv.reader(io.StringIO("\n".join(lines))))
            if i > header_line)
    if "x_0" in header and "y_0" in header:
        return _parse_openface(header, body, path)
    if header[:2] == ["frame", "time"] and "x0" in header:
        return _parse_solver_csv(header, body, path, width, height, header_line + 1)
    raise InputFileError(
        f"{path}, line {header_line + 1}: unrecognised CSV header (starts {', '.join(header[:4])!r}); "
        "expected the solver's 'frame,time,x0,y0,…,x67,y67' or OpenFace 2.0 columns 'x_0…x_67,y_0…y_67'")


def _smoothed_marker(text: str) -> str | None:
    """The ``# smoothed=kalman`` comment of a solver CSV's first lines, or None."""
    for line in text.splitlines()[:4]:
        line = line.strip()
        if line.startswith("#"):
            for tok in line.lstrip("#").split():
                if tok.startswith("smoothed="):
                    return tok.partition("=")[2] or None
    return None


def _parse_size_comment(s: str, width, height):
    # "# width=640 height=360" — anything else in a comment is ignored.
    for tok in s.lstrip("#").replace(",", " ").split():
        key, _, val = tok.partition("=")
        if key in ("width", "height") and val.isdigit() and len(val) <= 6:
            if key == "width":
                width = int(val)
            else:
                height = int(val)
    return width, height


def _split_optional_columns(header: list[str]) -> tuple[list[str], bool, list[str]]:
    """``(landmark columns, with iris columns, score names)`` of a solver CSV header."""
    n_score = 0
    while n_score < len(header) and header[len(header) - 1 - n_score].startswith(SCORE_PREFIX):
        n_score += 1
    names = [h[len(SCORE_PREFIX):] for h in header[len(header) - n_score:]]
    base = header[:len(header) - n_score]
    with_eyes = base[len(SOLVER_COLUMNS):] == IRIS_COLUMNS
    return (base[:len(SOLVER_COLUMNS)] if with_eyes else base), with_eyes, names


def _parse_solver_csv(header, body, path: Path, width, height, header_lineno: int) -> LandmarkTrack:
    base, with_eyes, score_names = _split_optional_columns(header)
    if len(set(score_names)) != len(score_names) or "" in score_names:
        raise InputFileError(f"{path}, line {header_lineno}: the score_ columns must each name one "
                             "blendshape, once (e.g. score_cheekPuff)")
    if base != SOLVER_COLUMNS:
        missing = [c for c in SOLVER_COLUMNS if c not in header]
        extra = [c for c in header if c not in SOLVER_COLUMNS + IRIS_COLUMNS and not c.startswith(SCORE_PREFIX)]
        what = []
        if missing:
            what.append(f"missing {', '.join(missing[:5])}{'…' if len(missing) > 5 else ''}")
        if extra:
            what.append(f"unexpected {', '.join(extra[:5])}{'…' if len(extra) > 5 else ''}")
        if not what:
            what.append("columns out of order")
        raise InputFileError(f"{path}, line {header_lineno}: wrong columns ({'; '.join(what)}); "
                             f"expected frame,time,x0,y0,…,x67,y67 ({len(SOLVER_COLUMNS)} columns)")
    frames, times, pts, eyes, score_rows = [], [], [], [], []
    n_cols = len(header)
    for lineno, row in body:
        if not row or all(not c.strip() for c in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        if len(row) != n_cols:
            raise InputFileError(f"{path}, line {lineno}: {len(row)} values, expected {n_cols} "
                                 "(frame, time and 68 x/y pairs; leave cells empty for a lost frame)")
        if score_names:
            score_rows.append(_csv_scores(row[len(row) - len(score_names):], score_names, path, lineno))
            row = row[:len(row) - len(score_names)]
        if with_eyes:
            eyes.append(_csv_eyes(row[len(SOLVER_COLUMNS):], path, lineno))
            row = row[:len(SOLVER_COLUMNS)]
        f = _num(row[0], path, lineno, "frame")
        if not (math.isfinite(f) and 0 <= f <= MAX_FRAME_INDEX and f == int(f)):
            raise InputFileError(f"{path}, line {lineno}: frame must be a non-negative integer, got {row[0]!r}")
        t = _num(row[1], path, lineno, "time")
        cells = [c.strip() for c in row[2:]]
        empty = [c == "" or c.lower() == "nan" for c in cells]
        if all(empty):
            p = np.full((N_POINTS, 2), np.nan)
        elif any(empty):
            k = empty.index(True)
            raise InputFileError(f"{path}, line {lineno}: {sum(empty)} of 136 coordinates empty "
                                 f"(first: {SOLVER_COLUMNS[k + 2]}); a lost frame must leave all 136 empty")
        else:
            vals = [_num(c, path, lineno, SOLVER_COLUMNS[j + 2]) for j, c in enumerate(cells)]
            p = np.array(vals, dtype=np.float64).reshape(N_POINTS, 2)
        frames.append(int(f))
        times.append(t)
        pts.append(p)
    if not frames:
        raise InputFileError(f"{path}: header but no landmark rows")
    scores = None
    if score_names:
        from .scores import TakeScores

        scores = TakeScores()
        for f, v, p in zip(frames, score_rows, pts):
            if v is not None and not np.isnan(p).any():     # a lost frame keeps no scores
                scores.add(f, score_names, v)
    return LandmarkTrack(np.array(frames), np.array(times), np.stack(pts), width, height,
                         eyes=np.array(eyes) if with_eyes else None, scores=scores)


def _csv_scores(cells, names: list[str], path: Path, lineno: int) -> np.ndarray | None:
    """A frame's scores from its score cells (None when all are empty)."""
    cells = [c.strip() for c in cells]
    if all(c == "" for c in cells):
        return None
    if any(c == "" for c in cells):
        raise InputFileError(f"{path}, line {lineno}: some score_ cells are empty; leave all of a "
                             "frame's scores empty, or fill them all")
    return np.array([_num(c, path, lineno, SCORE_PREFIX + n) for c, n in zip(cells, names)], np.float64)


def _csv_eyes(cells, path: Path, lineno: int) -> np.ndarray:
    """(2, 3) eyes from the six iris cells (an eye with any empty cell has no centre)."""
    out = np.full((2, 3), np.nan)
    for e in range(2):
        part = [c.strip() for c in cells[3 * e: 3 * e + 3]]
        if all(c and c.lower() != "nan" for c in part):
            out[e] = [_num(c, path, lineno, IRIS_COLUMNS[3 * e + j]) for j, c in enumerate(part)]
    return out


def _parse_openface(header, body, path: Path) -> LandmarkTrack:
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:  # which of the two columns is the right one cannot be told: refuse, never pick one
        raise InputFileError(f"{path}: OpenFace CSV has the column {dup[0]!r} more than once"
                             f"{f' (and {len(dup) - 1} more)' if len(dup) > 1 else ''}; keep one of each")
    idx = {h: i for i, h in enumerate(header)}
    missing = [f"{a}_{i}" for a in ("x", "y") for i in range(N_POINTS) if f"{a}_{i}" not in idx]
    if missing:
        raise InputFileError(f"{path}: OpenFace CSV lacks {len(missing)} landmark columns "
                             f"(first: {missing[0]}); expected x_0…x_67 and y_0…y_67")
    xi = [idx[f"x_{i}"] for i in range(N_POINTS)]
    yi = [idx[f"y_{i}"] for i in range(N_POINTS)]
    fi, ti, si, ci = idx.get("frame"), idx.get("timestamp"), idx.get("success"), idx.get("face_id")
    n_cols = len(header)
    rows = []  # (frame, face_id, time, points)
    for lineno, row in body:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != n_cols:
            raise InputFileError(f"{path}, line {lineno}: {len(row)} values, expected {n_cols} "
                                 "(as many as the header)")
        frame = len(rows) if fi is None else _index(row[fi], path, lineno, "frame") - 1
        face = 0 if ci is None else _index(row[ci], path, lineno, "face_id")
        time = math.nan if ti is None else _num(row[ti], path, lineno, "timestamp")
        if ti is not None and not math.isfinite(time):
            # Refused rather than re-timed: the file's own clock is the take's timing, and
            # filling one row from the frame number would assume a rate the file never states.
            raise InputFileError(f"{path}, line {lineno}: timestamp {row[ti].strip()!r} is not a time in "
                                 "seconds; every row of an OpenFace CSV with a timestamp column needs one")
        ok = True if si is None else _num(row[si], path, lineno, "success") > 0.5
        if ok:
            p = np.empty((N_POINTS, 2))
            for k in range(N_POINTS):
                p[k, 0] = _num(row[xi[k]], path, lineno, f"x_{k}")
                p[k, 1] = _num(row[yi[k]], path, lineno, f"y_{k}")
        else:
            p = np.full((N_POINTS, 2), np.nan)
        rows.append((frame, face, time, p))
    if not rows:
        raise InputFileError(f"{path}: OpenFace CSV has a header but no rows")
    # Several faces (FaceLandmarkVidMulti): keep the lowest face id, one row per frame.
    keep_face = min(r[1] for r in rows)
    seen: set[int] = set()
    kept = []
    for r in rows:
        if r[1] == keep_face and r[0] not in seen:
            seen.add(r[0])
            kept.append(r)
    frames = np.array([r[0] for r in kept])
    times = np.array([r[2] for r in kept], dtype=np.float64)
    if ti is None:  # no timestamp column at all: assume 30 fps so the track stays usable
        times = frames / 30.0
    return LandmarkTrack(frames, times, np.stack([r[3] for r in kept]))


def _parse_pts(text: str, path: Path) -> LandmarkTrack:
    lines = text.splitlines()
    n_expected = None
    i = 0
    # header: "version: 1", "n_points: 68", then "{"
    while i < len(lines):
        s = lines[i].strip()
        i += 1
        if not s:
            continue
        if s == "{":
            break
        key, sep, val = s.partition(":")
        if not sep:
            raise InputFileError(f"{path}, line {i}: expected 'version: 1', 'n_points: 68' or '{{', got {s!r}")
        if key.strip() == "n_points":
            try:
                n_expected = int(val)
            except ValueError:
                raise InputFileError(f"{path}, line {i}: n_points is not an integer: {val.strip()!r}") from None
    else:
        raise InputFileError(f"{path}: no '{{' line opening the point list (iBUG .pts format)")
    pts = []
    closed = False
    while i < len(lines):
        s = lines[i].strip()
        i += 1
        if not s:
            continue
        if s == "}":
            closed = True
            break
        parts = s.split()
        if len(parts) != 2:
            raise InputFileError(f"{path}, line {i}: expected two numbers 'x y', got {s!r}")
        pts.append((_num(parts[0], path, i, "x"), _num(parts[1], path, i, "y")))
    if not closed:
        raise InputFileError(f"{path}, line {i}: point list is not closed by '}}'")
    if n_expected is not None and n_expected != len(pts):
        raise InputFileError(f"{path}: header says n_points: {n_expected} but {len(pts)} points follow")
    if len(pts) != N_POINTS:
        raise InputFileError(f"{path}: {len(pts)} points, expected {N_POINTS} (iBUG 68-point markup)")
    # .pts is 1-based (Matlab convention of the 300-W annotations): subtract 1 for 0-based pixels.
    return LandmarkTrack.single(np.array(pts) - 1.0)


def _json_points(obj, path: Path, where: str) -> np.ndarray | None:
    if obj is None:
        return None
    try:
        arr = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(f"{path}: {where}: points must be a list of [x, y] numbers") from None
    if arr.shape != (N_POINTS, 2):
        raise InputFileError(f"{path}: {where}: points have shape {arr.shape}, expected ({N_POINTS}, 2)")
    return arr


def _parse_json(text: str, path: Path) -> LandmarkTrack:
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}, line {exc.lineno}: invalid JSON ({exc.msg})") from None
    if isinstance(obj, list):
        return LandmarkTrack.single(_json_points(obj, path, "top-level list"))
    if not isinstance(obj, dict):
        raise InputFileError(f"{path}: JSON must be an object or a list of points")
    if "frames" not in obj:
        if "points" in obj:
            p = _json_points(obj["points"], path, "'points'")
            if p is None:
                raise InputFileError(f"{path}: 'points' is null")
            return LandmarkTrack.single(p, *_json_size(obj, path))
        raise InputFileError(f"{path}: JSON has neither 'frames' nor 'points' "
                             f"(expected the {JSON_FORMAT!r} layout)")
    items = obj["frames"]
    if not isinstance(items, list) or not items:
        raise InputFileError(f"{path}: 'frames' must be a non-empty list")
    frames, times, pts, eyes = [], [], [], []
    for k, item in enumerate(items):
        if not isinstance(item, dict):
            raise InputFileError(f"{path}: frames[{k}] must be an object with frame, time, points")
        frame, time = item.get("frame", k), item.get("time", math.nan)
        if not (isinstance(frame, int) and not isinstance(frame, bool) and 0 <= frame <= MAX_FRAME_INDEX
                and isinstance(time, (int, float)) and not isinstance(time, bool)):
            raise InputFileError(f"{path}: frames[{k}]: 'frame' must be a whole number ≥ 0 and 'time' "
                                 "a number of seconds")
        frames.append(frame)
        times.append(float(time))
        p = _json_points(item.get("points"), path, f"frames[{k}]")
        pts.append(np.full((N_POINTS, 2), np.nan) if p is None else p)
        eyes.append(_json_eyes(item.get("eyes"), path, k))
    times_arr = np.array(times)
    if np.isnan(times_arr).any():
        raise InputFileError(f"{path}: some frames lack 'time' (seconds)")
    has_eyes = any(e is not None for e in eyes)
    eye_rows = np.stack([np.full((2, 3), np.nan) if e is None else e for e in eyes]) if has_eyes else None
    return LandmarkTrack(np.array(frames), times_arr, np.stack(pts), *_json_size(obj, path), eyes=eye_rows)


def _json_eyes(obj, path: Path, k: int) -> np.ndarray | None:
    if obj is None:
        return None
    if not isinstance(obj, list) or len(obj) != 2:
        raise InputFileError(f"{path}: frames[{k}]: 'eyes' must be [right, left], each [x, y, confidence] or null")
    out = np.full((2, 3), np.nan)
    for e, v in enumerate(obj):
        if v is None:
            continue
        try:
            arr = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.zeros(0)
        if arr.shape != (3,):
            raise InputFileError(f"{path}: frames[{k}]: each eye must be [x, y, confidence] or null")
        out[e] = arr
    return out


def _json_size(obj: dict, path: Path) -> tuple[int | None, int | None]:
    size = obj.get("width"), obj.get("height")
    if size == (None, None):
        return size
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_IMAGE_SIDE for v in size):
        raise InputFileError(f"{path}: 'width' and 'height' must be whole pixel counts in 1..{MAX_IMAGE_SIDE} "
                             f"(or both left out), got {size[0]!r}x{size[1]!r}")
    return size


# --------------------------------------------------------------------------------------- writing

def _fmt(v: float) -> str:
    return "" if math.isnan(v) else f"{v:.3f}"


def write_landmarks_csv(path: str | os.PathLike, track: LandmarkTrack) -> None:
    """Write the solver CSV (``frame,time,x0,y0,…``; lost frames as empty cells)."""
    out = io.StringIO()
    if track.image_size is not None:
        out.write(f"# width={track.width} height={track.height}\n")
    with_eyes = track.eyes is not None
    names = _score_names(track.scores)
    out.write(",".join(SOLVER_COLUMNS + (IRIS_COLUMNS if with_eyes else [])
                       + [SCORE_PREFIX + n for n in names]) + "\n")
    flat = track.points.reshape(len(track), -1)
    for i in range(len(track)):
        row = flat[i]
        cells = [""] * row.size if np.isnan(row).any() else [f"{v:.3f}" for v in row]
        if with_eyes:
            cells += _eye_cells(track.eyes[i])
        if names:
            cells += _score_cells(track.scores.get(int(track.frames[i]), names), len(names))
        out.write(f"{int(track.frames[i])},{track.times[i]:.6f}," + ",".join(cells) + "\n")
    atomic_write_text(path, out.getvalue())


def _score_names(scores) -> list[str]:
    """The score columns a track's scores need (none without scores)."""
    return list(scores.names) if scores is not None and len(scores) and scores.names else []


def _score_cells(values: np.ndarray | None, n: int) -> list[str]:
    if values is None or np.isnan(values).any():
        return [""] * n
    return [f"{v:.4f}" for v in values]


def _eye_cells(eyes: np.ndarray | None) -> list[str]:
    cells = []
    for e in range(2):
        v = None if eyes is None else np.asarray(eyes, np.float64).reshape(2, 3)[e]
        cells += ["", "", ""] if v is None or np.isnan(v).any() else [f"{v[0]:.3f}", f"{v[1]:.3f}", f"{v[2]:.3f}"]
    return cells


class LandmarkCsvWriter:
    """Stream rows into a solver CSV without holding the track in memory; atomic on success.

    >>> with LandmarkCsvWriter("L.csv", width=640, height=360) as w:   # doctest: +SKIP
    ...     for frame, time, points in iter_video_landmarks("v.mp4"):
    ...         w.write(frame, time, points)                          # points None = lost

    Rows go to a temporary file beside ``path``, renamed into place when the block ends without an
    exception (on an exception the temporary file is removed and ``path`` is left untouched).
    """

    def __init__(self, path: str | os.PathLike, width: int | None = None, height: int | None = None,
                 smoothed: str | None = None, eyes: bool = False, score_names=None) -> None:
        self.path = Path(path)
        self.eyes = bool(eyes)   # write the iris columns
        self.score_names = list(score_names or [])   # write these score_ columns
        self.width, self.height = width, height
        self.smoothed = smoothed
        self.rows = 0
        self.lost = 0
        self._fh = None
        self._ctx = None

    def __enter__(self) -> "LandmarkCsvWriter":
        self._ctx = atomic_open(self.path)
        self._fh = self._ctx.__enter__()
        if self.width is not None and self.height is not None:
            self._fh.write(f"# width={int(self.width)} height={int(self.height)}\n")
        if self.smoothed:
            self._fh.write(f"# smoothed={self.smoothed}\n")
        self._fh.write(",".join(SOLVER_COLUMNS + (IRIS_COLUMNS if self.eyes else [])
                                + [SCORE_PREFIX + n for n in self.score_names]) + "\n")
        return self

    def write(self, frame: int, time: float, points: np.ndarray | None, eyes: np.ndarray | None = None,
              scores: np.ndarray | None = None) -> None:
        """Append one frame; ``points`` (68, 2) or None for a lost frame; ``eyes`` (2, 3) or None
        (written only when the writer was opened with ``eyes=True``); ``scores`` in the order of
        ``score_names`` or None."""
        if points is None or np.isnan(points).any():
            cells = "," * (2 * N_POINTS - 1)
            self.lost += 1
        else:
            cells = ",".join(f"{v:.3f}" for v in np.asarray(points, dtype=np.float64).reshape(-1))
        if self.eyes:
            cells += "," + ",".join(_eye_cells(None if points is None else eyes))
        if self.score_names:
            cells += "," + ",".join(_score_cells(None if points is None else scores, len(self.score_names)))
        self._fh.write(f"{int(frame)},{float(time):.6f},{cells}\n")
        self.rows += 1

    def __exit__(self, exc_type, exc, tb):
        return self._ctx.__exit__(exc_type, exc, tb)


def write_openface_csv(path: str | os.PathLike, track: LandmarkTrack) -> None:
    """Write the landmark subset of an OpenFace 2.0 CSV (1-based frames, success/confidence columns)."""
    cols = (["frame", "face_id", "timestamp", "confidence", "success"]
            + [f"x_{i}" for i in range(N_POINTS)] + [f"y_{i}" for i in range(N_POINTS)])
    out = io.StringIO()
    out.write(", ".join(cols) + "\n")  # OpenFace separates header names by ", "
    lost = track.lost
    for i in range(len(track)):
        p = track.points[i]
        if lost[i]:
            xs = ys = ["0"] * N_POINTS
        else:
            xs = [f"{v:.3f}" for v in p[:, 0]]
            ys = [f"{v:.3f}" for v in p[:, 1]]
        ok = 0 if lost[i] else 1
        out.write(", ".join([str(int(track.frames[i]) + 1), "0", f"{track.times[i]:.3f}",
                             f"{0.0 if lost[i] else 0.98:.2f}", str(ok)] + xs + ys) + "\n")
    atomic_write_text(path, out.getvalue())


def write_pts(path: str | os.PathLike, points: np.ndarray | LandmarkTrack) -> None:
    """Write one frame as an iBUG ``.pts`` file (1-based coordinates)."""
    if isinstance(points, LandmarkTrack):
        if len(points) != 1:
            raise InputFileError(f"{path}: a .pts file holds one frame; the track has {len(points)}")
        points = points.points[0]
    p = np.asarray(points, dtype=np.float64).reshape(N_POINTS, 2)
    if np.isnan(p).any():
        raise InputFileError(f"{path}: cannot write a lost frame (NaN landmarks) as .pts")
    lines = ["version: 1", f"n_points:  {N_POINTS}", "{"]
    lines += [f"{x + 1.0:.3f} {y + 1.0:.3f}" for x, y in p]
    lines.append("}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_landmarks_json(path: str | os.PathLike, track: LandmarkTrack) -> None:
    """Write the facecap JSON layout (null points for lost frames)."""
    lost = track.lost
    frames = [{"frame": int(track.frames[i]), "time": round(float(track.times[i]), 6),
               "points": None if lost[i] else np.round(track.points[i], 3).tolist()}
              for i in range(len(track))]
    if track.eyes is not None:
        for i, item in enumerate(frames):
            e = track.eyes[i]
            if np.isfinite(e).any():
                item["eyes"] = [None if np.isnan(v).any() else np.round(v, 3).tolist() for v in e]
    obj = {"format": JSON_FORMAT, "version": 1, "width": track.width, "height": track.height,
           "frames": frames}
    atomic_write_text(path, json.dumps(obj, separators=(",", ":")) + "\n")


def write_landmarks(path: str | os.PathLike, track: LandmarkTrack, format: str | None = None) -> None:
    """Write ``track`` in the format named by ``format`` ('csv', 'openface', 'pts', 'json') or by the
    file extension (.csv → solver CSV, .pts, .json)."""
    fmt = format or {".csv": "csv", ".pts": "pts", ".json": "json"}.get(Path(path).suffix.lower())
    writers = {"csv": write_landmarks_csv, "openface": write_openface_csv, "pts": write_pts,
               "json": write_landmarks_json}
    if fmt not in writers:
        raise InputFileError(f"{path}: unknown landmark format {fmt or Path(path).suffix!r}; "
                             "use .csv, .pts or .json (or format='openface')")
    writers[fmt](path, track)


#: Bounds of a track's times, seconds (Live Link time of day and long takes fit easily).
MAX_ABS_TIME = 1e9


def check_track(track, source=None):
    """``track`` (a :class:`~solver.landmarks.io.LandmarkTrack`) if its frames are usable as a take,
    else an :class:`InputFileError` saying which row breaks which rule: frame indices ≥ 0 and
    strictly increasing (no duplicates), times finite and strictly increasing at an average rate of
    0.01 to 1000 frames per second, the image size (if any) whole pixels. Landmark *values* are not judged here: an absurd frame is the session's to
    reject, so one bad frame never spoils a take (:mod:`solver.landmarks.screening`).

    >>> check_track(LandmarkTrack([0, 2, 1], [0.0, 0.1, 0.2], np.zeros((3, 68, 2))), "L.csv")
    Traceback (most recent call last):
    ...
    solver.errors.InputFileError: L.csv: row 3 (frame 1) goes backwards from the row before (frame numbers 2 → 1); frame numbers must increase strictly (sort the rows and remove duplicates)
    """
    label = source or track.source or "landmarks"
    if not np.isfinite(track.times).all():
        k = int(np.flatnonzero(~np.isfinite(track.times))[0])
        raise InputFileError(f"{label}: frame {int(track.frames[k])} has no valid time (NaN/empty "
                             "'time' cells); every frame needs its time in seconds")
    if len(track) and (track.frames.min() < 0 or track.frames.max() > MAX_FRAME_INDEX
                       or np.abs(track.times).max() > MAX_ABS_TIME):
        raise InputFileError(f"{label}: frame numbers must lie in 0..{MAX_FRAME_INDEX} and times within "
                             f"±{MAX_ABS_TIME:g} s")
    for name, values in (("frame numbers", track.frames), ("times", track.times)):
        bad = np.flatnonzero(np.diff(values) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            what = "repeats" if values[k] == values[k - 1] else "goes backwards from"
            raise InputFileError(
                f"{label}: row {k + 1} (frame {int(track.frames[k])}) {what} the row before "
                f"({name} {values[k - 1]:g} → {values[k]:g}); {name} must increase strictly "
                "(sort the rows and remove duplicates)")
    if len(track) > 1:   # times in ms or µs (or frame numbers as times) make every later step absurd
        span = float(track.times[-1] - track.times[0])
        rate = float(track.frames[-1] - track.frames[0]) / span
        if not MIN_TRACK_FPS * (1 - 1e-9) <= rate <= MAX_TRACK_FPS * (1 + 1e-9):
            raise InputFileError(
                f"{label}: frames {int(track.frames[0])}–{int(track.frames[-1])} span {span:g} s, "
                f"{rate:.3g} frames per second; a take runs at {MIN_TRACK_FPS:g} to {MAX_TRACK_FPS:g} "
                "(the 'time' column must be seconds from the take's start, not milliseconds or frames)")
    for side in (track.width, track.height):
        if side is not None and not (isinstance(side, (int, np.integer)) and not isinstance(side, bool)
                                     and 0 < side <= MAX_IMAGE_SIDE):
            raise InputFileError(f"{label}: image size {track.width}x{track.height} is not two whole pixel "
                                 f"counts in 1..{MAX_IMAGE_SIDE}")
    return track
