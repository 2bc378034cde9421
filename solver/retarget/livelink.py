"""Live Link Face CSV takes: read them, and write solved weights either as a true Live Link Face
take (:func:`write_livelink_csv`) or in facecap's rig-named layout (:func:`write_weights_csv`).

Layout of Epic's Live Link Face export (63 columns, in this order)::

    Timecode,BlendshapeCount,EyeBlinkLeft,…,TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,…,RightEyeRoll
    13:13:04:31.652,61,0.1236470118,…

* ``Timecode`` is ``HH:MM:SS:FF.mmm``. ``FF`` counts frames at **60 per second even for 30 fps
  takes** (a 30 fps take advances ``FF`` by 2 per row) and ``.mmm`` is the fraction of such a
  1/60 s frame, so ``seconds = 3600·HH + 60·MM + SS + (FF + 0.mmm) / 60``.
* The count column is spelt ``BlendshapeCount`` by the current app (v1.4.2 takes) and
  ``BlendShapeCount`` by older ones; both are read (any case), the current spelling is written
  (consumers such as NeuroSync_Player drop the column by that exact name). Its value is the number
  of value columns after it: 61 (52 shapes + 3 head + 6 eye angles).
* Rows are written at the app's own **60 per second** by default (:data:`LLF_FPS`): consumers
  (NeuroSync_Player, pylivelinkface's ``send_recording.py``) stream rows at a fixed 60/s whatever the
  timecodes say, so a take at the video's 30 or 23.976 fps would play 2× or 2.5× fast.
  :func:`resample_rows` puts the rows on that grid at true times (see :func:`write_livelink_csv`).
* The 52 shape columns are ARKit's names in PascalCase in the app's order (:data:`LIVELINK_SHAPES`);
  ``…Left``/``…Right`` is the performer's own side. Values are written ``%.10f``, never empty, never
  negative; they are nominally 0..1 and may slightly exceed 1. Head and eye angles are radians (see
  :func:`head_ypr_to_livelink` for their signs).

Files written by :func:`write_weights_csv` (facecap's *rig layout*, ``--format rig``) are **not** Live
Link Face takes: one column per rig shape under the rig's own names (in rig order), ``HeadYaw,
HeadPitch, HeadRoll`` in facecap's sign convention (:func:`solver.geometry.rotations.rvec_to_ypr`), no eye columns
and a trailing ``frame`` column; NaN values (e.g. a lost frame) are written as empty cells and read
back as NaN. :func:`read_livelink_csv` reads both; ``Take.head_convention`` tells them apart.

>>> import io, tempfile, os, numpy as np
>>> d = tempfile.mkdtemp(); p = os.path.join(d, "w.csv")
>>> write_weights_csv(p, ["jawOpen", "eyeBlink_L"], np.array([[0.5, 0.0], [0.25, 1.0]]), [0.0, 1 / 30])
>>> take = read_livelink_csv(p)
>>> take.names, take.weights.tolist(), round(take.fps)
(['jawOpen', 'eyeBlink_L'], [[0.5, 0.0], [0.25, 1.0]], 30)
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_text
from ..fileio import atomic_write_text
from ..names import ARKIT_NAMES, ShapeMapping, map_shape_names

TIMECODE_RATE = 60.0  # Live Link Face counts the FF field at 60/s whatever the take's frame rate
HEAD_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll")
EYE_COLUMNS = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
               "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
LIVELINK_SHAPES = [n[0].upper() + n[1:] for n in ARKIT_NAMES]  # the app's 52 shape columns, in order
COUNT_COLUMN = "BlendshapeCount"  # the current app's spelling (v1.4.2); older takes: BlendShapeCount
LIVELINK_COLUMNS = ["Timecode", COUNT_COLUMN, *LIVELINK_SHAPES, *HEAD_COLUMNS, *EYE_COLUMNS]
#: Rows per second of the Live Link Face files facecap writes, unless told otherwise: the app's own
#: rate, at which every known consumer plays the rows (one row per 1/60 s, timecodes unread).
LLF_FPS = 60.0
LLF_FPS_HELP = ("rows per second of the Live Link Face file: a number, or 'source' for the take's own "
                f"rate (default {LLF_FPS:g}, the app's rate, at which Live Link players stream rows); "
                "only a Live Link Face output uses it (no effect on the rig layout)")
LOST_POLICIES = ("hold", "interpolate", "zero", "drop")
_COUNT_COLUMNS = {"blendshapecount"}  # lower-cased; covers BlendShapeCount and BlendshapeCount
_NON_SHAPE = {c.lower() for c in HEAD_COLUMNS + EYE_COLUMNS} | _COUNT_COLUMNS | {"timecode", "frame"}
_TIMECODE = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2})[:;](\d+)(?:\.(\d+))?\s*$")


@dataclass
class Take:
    """One capture take: ``weights[t, i]`` is shape ``names[i]`` at ``times[t]`` seconds.

    ``times`` are the timecode in seconds (time of day, not shifted to start at 0),
    ``head_ypr`` is (T, 3) yaw/pitch/roll in radians as the file has them (zeros when the file has
    no head columns; in :attr:`head_convention`), ``eye_ypr`` is (T, 6) ``LeftEyeYaw … RightEyeRoll``
    (zeros when absent), ``fps`` is estimated from the median time step (NaN with fewer than two
    distinct times), ``frames`` holds the ``frame`` column of files written by facecap (``None``
    otherwise), ``count_column`` is the header's spelling of ``BlendShapeCount`` ("" if absent).
    """

    names: list[str]
    weights: np.ndarray
    times: np.ndarray
    head_ypr: np.ndarray
    fps: float
    frames: np.ndarray | None = None
    path: str = ""
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    eye_ypr: np.ndarray | None = None
    count_column: str = "BlendShapeCount"

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def head_convention(self) -> str:
        """``"facecap"`` for facecap's rig layout (it has a ``frame`` column), else ``"livelink"``."""
        return "facecap" if self.frames is not None else "livelink"


def parse_timecode(text: str) -> float:
    """``HH:MM:SS:FF.mmm`` (FF at 60/s, mmm = fraction of a 1/60 s frame) → seconds.

    >>> round(parse_timecode("13:13:04:31.652"), 6)
    47584.527533
    """
    m = _TIMECODE.match(text)
    if not m:
        raise ValueError(f"bad timecode {text!r} (expected HH:MM:SS:FF.mmm)")
    hh, mm, ss, ff = (int(m.group(i)) for i in range(1, 5))
    frac = float("0." + m.group(5)) if m.group(5) else 0.0
    if mm >= 60 or ss >= 60:
        raise ValueError(f"bad timecode {text!r} (minutes/seconds must be < 60)")
    return 3600.0 * hh + 60.0 * mm + ss + (ff + frac) / TIMECODE_RATE


def format_timecode(seconds: float) -> str:
    """Seconds → ``HH:MM:SS:FF.mmm`` with FF at 60/s (the inverse of :func:`parse_timecode`).

    >>> format_timecode(parse_timecode("13:13:04:31.652"))
    '13:13:04:31.652'
    """
    if not math.isfinite(seconds) or seconds < 0:
        raise ValueError(f"cannot write a timecode for time {seconds!r} s (need a finite value ≥ 0)")
    # Work in integer thousandths of a 1/60 s frame so rounding never produces FF = 60 or mmm = 1000.
    ticks = int(round(seconds * TIMECODE_RATE * 1000.0))
    frames, milli = divmod(ticks, 1000)
    whole_seconds, ff = divmod(frames, int(TIMECODE_RATE))
    hh, rest = divmod(whole_seconds, 3600)
    mm, ss = divmod(rest, 60)
    return f"{hh:02d}:{mm:02d}:{ss:02d}:{ff:02d}.{milli:03d}"


def _estimate_fps(times: np.ndarray) -> float:
    steps = np.diff(times)
    steps = steps[steps > 1e-6]  # some takes repeat their first row
    if steps.size == 0:
        return float("nan")
    fps = 1.0 / float(np.median(steps))
    nearest = round(fps)
    # never 0: a take slower than 0.5 rows/s (an image folder at --fps 0.02) keeps its own rate
    return float(nearest) if nearest >= 1 and abs(fps - nearest) < 0.05 * nearest else fps


def _cell(text: str, path: Path, line: int, column: str) -> float:
    text = text.strip()
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise InputFileError(f"{path}:{line}: column {column!r} has {text!r}, which is not a "
                             "number") from None


def read_livelink_csv(path: str | os.PathLike) -> Take:
    """Read a Live Link Face CSV take (or a facecap weights CSV) into a :class:`Take`.

    Parameters
    ----------
    path : str or PathLike
        The CSV file (either spelling of the count column, ``BlendshapeCount`` or ``BlendShapeCount``).

    Returns
    -------
    Take
        Names, weights (T, N), times, head and eye angles.

    Raises :class:`InputFileError` naming the file and line for a missing file, a missing
    ``Timecode`` column, a column named twice (ignoring case), rows with the wrong number of cells,
    bad timecodes or non-numeric values. Empty cells are read as NaN.
    """
    path = Path(path)
    text = read_input_text(path, "Live Link Face CSV")
    rows = list(csv.reader(io.StringIO(text)))
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    if not rows:
        raise InputFileError(f"{path}: empty file (expected a Live Link Face CSV with a header row)")
    header = [h.strip() for h in rows[0]]
    lower = [h.lower() for h in header]
    if "timecode" not in lower:
        raise InputFileError(f"{path}:1: no 'Timecode' column; this is not a Live Link Face CSV "
                             f"(header starts {', '.join(header[:4])})")
    dup = sorted({h for h in lower if h and lower.count(h) > 1})
    if dup:  # which copy holds the channel cannot be told: refuse rather than read one
        name = header[lower.index(dup[0])]
        raise InputFileError(f"{path}:1: the column {name!r} appears {lower.count(dup[0])} times (names "
                             f"compared ignoring case){f', and {len(dup) - 1} more' if len(dup) > 1 else ''};"
                             " keep one of each")
    col = {h: i for i, h in enumerate(lower)}
    shape_cols = [i for i, h in enumerate(lower) if h and h not in _NON_SHAPE]
    if not shape_cols:
        raise InputFileError(f"{path}:1: no blendshape columns in the header")
    head_cols = [col.get(h.lower()) for h in HEAD_COLUMNS]
    eye_cols = [col.get(h.lower()) for h in EYE_COLUMNS]
    n_cols = len(header)
    times, values, heads, eyes, frames = [], [], [], [], []
    t_col, f_col = col["timecode"], col.get("frame")
    for k, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue  # blank line
        if len(row) != n_cols:
            raise InputFileError(f"{path}:{k}: row has {len(row)} cells but the header has "
                                 f"{n_cols}; the file is truncated or malformed")
        try:
            times.append(parse_timecode(row[t_col]))
        except ValueError as exc:
            raise InputFileError(f"{path}:{k}: {exc}") from None
        values.append([_cell(row[i], path, k, header[i]) for i in shape_cols])
        heads.append([_cell(row[i], path, k, header[i]) if i is not None else 0.0 for i in head_cols])
        eyes.append([_cell(row[i], path, k, header[i]) if i is not None else 0.0 for i in eye_cols])
        if f_col is not None:
            f = _cell(row[f_col], path, k, "frame")
            if not (math.isfinite(f) and f == int(f) and f >= 0):
                raise InputFileError(f"{path}:{k}: column 'frame' has {row[f_col]!r}, expected a video frame "
                                     "number (an integer from 0)")
            frames.append(int(f))
    if not times:
        raise InputFileError(f"{path}: no data rows after the header")
    times_arr = _checked_times(np.array(times), path)
    _check_values(np.array(values, dtype=np.float64),
                  np.hstack([np.reshape(heads, (-1, 3)), np.reshape(eyes, (-1, len(EYE_COLUMNS)))]), path)
    return Take(
        names=[header[i] for i in shape_cols],
        weights=np.array(values, dtype=np.float64).reshape(len(times), len(shape_cols)),
        times=times_arr,
        head_ypr=np.array(heads, dtype=np.float64).reshape(len(times), 3),
        fps=_estimate_fps(times_arr),
        frames=np.array(frames, dtype=np.int64) if f_col is not None else None,
        path=str(path),
        eye_ypr=np.array(eyes, dtype=np.float64).reshape(len(times), len(EYE_COLUMNS)),
        count_column=next((h for h in header if h.lower() in _COUNT_COLUMNS), ""),
    )


#: Largest magnitude of a value cell (weights are about 0..1, angles radians): beyond it the
#: column is not what its name says.
MAX_VALUE = 1e3


def _checked_times(times: np.ndarray, path: Path) -> np.ndarray:
    """Timecodes as increasing seconds: a take that runs past midnight (a drop of more than 12 h)
    continues on the next day; any other backwards step is an error, and so are rows that all have
    one time (repeats are allowed: the app repeats its first row)."""
    wraps = np.concatenate([[0.0], np.cumsum(np.diff(times) < -43200.0)]) * 86400.0
    times = times + wraps
    if len(times) > 1 and np.ptp(times) == 0:   # repeats are fine, a take that never advances has no timing
        raise InputFileError(f"{path}: every data row has the Timecode {format_timecode(times[0] % 86400)}; "
                             "the take needs the time of each row (export it again from Live Link Face)")
    back = np.flatnonzero(np.diff(times) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputFileError(f"{path}: data row {k + 1} goes back in time ({format_timecode(times[k - 1] % 86400)} → "
                             f"{format_timecode(times[k] % 86400)}); sort the rows by Timecode")
    return times


def _check_values(weights: np.ndarray, angles: np.ndarray, path: Path) -> None:
    for what, a in (("blendshape", weights), ("head/eye angle", angles)):
        bad = np.isinf(a) | (np.abs(np.nan_to_num(a)) > MAX_VALUE)
        if bad.any():
            row = int(np.argwhere(bad)[0][0]) + 2
            raise InputFileError(f"{path}:{row}: a {what} value is infinite or beyond ±{MAX_VALUE:g}; weights are "
                                 "about 0..1 and angles radians")


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.10f}"


def write_weights_csv(path: str | os.PathLike, shape_names: list[str], weights, times,
                      head_ypr=None, frames=None) -> None:
    """Write solved weights in facecap's rig layout (``--format rig``), atomically.

    This is *not* a Live Link Face take (use :func:`write_livelink_csv` for that): the columns are
    ``Timecode, BlendShapeCount, <shape_names…>, HeadYaw, HeadPitch, HeadRoll, frame`` under the
    rig's own names. ``weights`` is (T, N) (NaN → empty cell), ``times`` (T,) seconds ≥ 0,
    ``head_ypr`` (T, 3) radians in facecap's convention (:func:`solver.geometry.rotations.rvec_to_ypr`; zeros if
    ``None``), ``frames`` (T,) integers (0..T-1 if ``None``).
    """
    names, w, t = _take_arrays(shape_names, weights, times)
    head = _angles(head_ypr, len(t), 3, "head_ypr")
    fr = np.arange(len(t)) if frames is None else np.asarray(frames).reshape(-1)
    if fr.shape[0] != len(t):
        raise ValueError(f"frames has {fr.shape[0]} entries for {len(t)} rows")
    bad = [n for n in names if n.lower() in _NON_SHAPE]
    if bad:
        raise ValueError(f"shape names {bad} clash with Live Link Face column names")

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["Timecode", "BlendShapeCount", *names, *HEAD_COLUMNS, "frame"])
    for k in range(len(t)):
        writer.writerow([format_timecode(float(t[k])), len(names), *map(_fmt, w[k]),
                         *map(_fmt, head[k]), int(fr[k])])
    atomic_write_text(path, buf.getvalue())


# --------------------------------------------------------------------------- true Live Link Face takes

def head_ypr_to_livelink(ypr) -> np.ndarray:
    """facecap head yaw/pitch/roll (:func:`solver.geometry.rotations.rvec_to_ypr`) → Live Link Face ``HeadYaw,
    HeadPitch, HeadRoll``: ``(−yaw, pitch, −roll)``; works on (3,) or (T, 3).

    facecap's angles are right-handed about the model axes (ICT: +x the performer's left, +y up, +z
    out of the face, which are also ARKit's face-anchor axes) with ``H = Ry(yaw)·Rx(pitch)·Rz(roll)``.
    Live Link Face publishes the Unreal ``FRotator`` of the ARKit face transform after Epic's
    ARKit→Unreal change of axes (``X = −z, Y = x, Z = y``, quaternion ``(−qz, qx, qy, −qw)``, in
    Epic's AppleARKit face-support code), in radians, not negated (its "mirrored" mode, which keeps
    ARKit's ``…Left`` names on the performer's left). That reflection flips the sense of yaw and
    roll, not pitch, and ``FRotator``'s order (yaw, then pitch, then roll) is the same as facecap's,
    so the map is exact for any rotation, not only small ones. In words: ``HeadYaw > 0`` the face
    turns toward the performer's right, ``HeadPitch > 0`` chin down, ``HeadRoll > 0`` the head
    tilts toward the performer's left shoulder. The eye columns of the real takes in
    ``shared/data/captures/livelinkface`` follow the same rule (pitch rises with ``EyeLookDown…``,
    yaw with gaze toward the performer's right, |r| ≥ 0.98); their head columns are all zero, so
    the head signs rest on Epic's code and that analogy. The map is its own inverse
    (:func:`head_ypr_from_livelink` is the same function).

    >>> head_ypr_to_livelink([0.1, 0.2, 0.3]).tolist()
    [-0.1, 0.2, -0.3]
    """
    return np.asarray(ypr, dtype=np.float64) * np.array([-1.0, 1.0, -1.0])


head_ypr_from_livelink = head_ypr_to_livelink


def _fill_lost(values: np.ndarray, times: np.ndarray, lost: str) -> np.ndarray:
    """Replace NaN cells column by column: ``hold`` the last finite value (leading NaNs take the
    first one), ``interpolate`` linearly in time (ends held), or ``zero``; an all-NaN column → 0."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return values
    if lost == "zero":
        return np.where(bad, 0.0, values)
    out = values.copy()
    good = ~bad
    has = good.any(axis=0)
    if lost == "interpolate":
        for c in np.flatnonzero(bad.any(axis=0) & has):
            out[bad[:, c], c] = np.interp(times[bad[:, c]], times[good[:, c]], values[good[:, c], c])
    else:  # hold: index of the last good row at or before each row, else the first good row
        rows = np.arange(len(values))[:, None]
        last = np.maximum.accumulate(np.where(good, rows, -1), axis=0)
        last = np.where(last < 0, good.argmax(axis=0)[None, :], last)
        out = np.take_along_axis(values, last, axis=0)
    out[:, ~has] = 0.0
    return out


def _take_arrays(names, weights, times) -> tuple[list[str], np.ndarray, np.ndarray]:
    """A writer's shape names, weights (T, N) and times (T,) as checked plain arrays."""
    names = [str(n) for n in names]
    w = np.asarray(weights, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if w.ndim != 2 or w.shape[1] != len(names):
        raise ValueError(f"weights must be (T, {len(names)}), got {w.shape}")
    if t.shape[0] != w.shape[0]:
        raise ValueError(f"times has {t.shape[0]} entries for {w.shape[0]} weight rows")
    return names, w, t


def _angles(a, n_rows: int, width: int, what: str) -> np.ndarray:
    if a is None:
        return np.zeros((n_rows, width))
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n_rows, width):
        raise ValueError(f"{what} must be ({n_rows}, {width}), got {np.shape(a)}")
    return a


def parse_llf_fps(value) -> float | None:
    """A Live Link Face file's rows per second: a number (``60``, ``"29.97"``) or ``"source"``
    (→ ``None``: the take's own rows and times); ``None`` → :data:`LLF_FPS`.

    >>> parse_llf_fps("source"), parse_llf_fps("30"), parse_llf_fps(None)
    (None, 30.0, 60.0)
    """
    if value is None:
        return LLF_FPS
    text = str(value).strip().lower()
    if text == "source":
        return None
    try:
        fps = float(text)
    except ValueError:
        fps = math.nan
    if not (math.isfinite(fps) and 1.0 <= fps <= 1000.0):
        raise ValueError(f"Live Link Face rate {value!r}: give rows per second (1 to 1000, e.g. 60) or 'source'")
    return fps


def add_llf_fps_argument(parser) -> None:
    """Add ``--llf-fps`` (default :data:`LLF_FPS`; ``source`` keeps the take's rate) to an argparse
    parser; ``args.llf_fps`` is then rows per second or ``None`` for the source rate."""
    import argparse

    def parse(text):
        try:
            return parse_llf_fps(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parser.add_argument("--llf-fps", type=parse, default=LLF_FPS, metavar="FPS|source", help=LLF_FPS_HELP)


def _on_grid(times: np.ndarray, fps: float) -> bool:
    """The rows already advance by one 1/fps step each (a repeated row allowed): a take recorded at
    that rate (the app's 59.94 or 60 fps) is written as it is rather than blended between rows."""
    steps = np.diff(times)
    steps = steps[steps > 1e-6]
    return bool(steps.size) and bool(np.all(np.abs(steps * fps - 1.0) < 0.02))


def resample_rows(times, values, fps: float | None, angle_columns=(), dropped=None) -> tuple[np.ndarray, np.ndarray]:
    """A take's rows at ``fps`` rows per second, values taken at the rows' true times.

    Parameters
    ----------
    times : (T,) source times, seconds, not decreasing (rows that do not advance are ignored).
    values : (T, C) source values, finite except on ``dropped`` rows.
    fps : output rows per second; ``None`` keeps the source rows (less the dropped ones).
    angle_columns : columns holding angles (radians), unwrapped before the interpolation so that a
        turn through ±π is not interpolated the long way round.
    dropped : (T,) bool, lost source frames to leave out (the ``drop`` policy): an output row is
        left out when the source frame on screen at its time is dropped; the values interpolate
        between the kept frames.

    Returns
    -------
    (times, values) of the output rows. The output starts at the first source time and covers the
    source's duration, its last frame included (``T`` frames at rate ``r`` last ``T / r`` s, so
    ``round(T·fps / r)`` rows at a constant rate ``r``); a value between two source frames is
    interpolated linearly, one after the last frame holds it. Source rows that already step by
    1/fps are returned unchanged.

    >>> t, v = resample_rows([0, 1 / 30, 2 / 30], [[0.0], [0.3], [0.6]], 60.0)
    >>> len(t), v[:, 0].round(3).tolist()
    (6, [0.0, 0.15, 0.3, 0.45, 0.6, 0.6])
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    values = np.asarray(values, dtype=np.float64).reshape(len(times), -1)
    dropped = np.zeros(len(times), dtype=bool) if dropped is None else np.asarray(dropped, dtype=bool)
    source_fps = _estimate_fps(times)
    if fps is None or not math.isfinite(source_fps) or _on_grid(times, fps):
        return times[~dropped], values[~dropped]
    advancing = np.ones(len(times), dtype=bool)
    advancing[1:] = times[1:] > np.maximum.accumulate(times)[:-1]
    times, values, dropped = times[advancing], values[advancing], dropped[advancing]
    n_out = max(1, int(round((times[-1] - times[0] + 1.0 / source_fps) * fps)))
    out_t = times[0] + np.arange(n_out) / fps
    kept_t, kept = times[~dropped], values[~dropped].copy()
    angles = list(angle_columns)
    if angles:
        kept[:, angles] = np.unwrap(kept[:, angles], axis=0)
    out = np.column_stack([np.interp(out_t, kept_t, kept[:, c]) for c in range(kept.shape[1])])
    if angles:
        a = out[:, angles]
        out[:, angles] = np.where(np.abs(a) > math.pi, (a + math.pi) % (2 * math.pi) - math.pi, a)
    if dropped.any():  # the source frame on screen at each output time (a hair early counts as on time)
        on_screen = np.searchsorted(times, out_t + 1e-6, side="right") - 1
        keep = ~dropped[on_screen]
        out_t, out = out_t[keep], out[keep]
    return out_t, out


def write_livelink_csv(path: str | os.PathLike, names, weights, times, head_ypr=None, eye_ypr=None, *,
                       head_convention: str = "livelink", lost: str = "hold", count_column: str = COUNT_COLUMN,
                       start_time: float | str = 0.0, fps: float | None = LLF_FPS) -> ShapeMapping:
    """Write a take exactly as the Live Link Face app does (63 columns, :data:`LIVELINK_COLUMNS`), atomically.

    Parameters
    ----------
    names, weights : the source's shape names (any scheme: a rig's ``browDown_L``, ARKit camelCase,
        Live Link PascalCase) and (T, N) weights. They are mapped onto the app's 52 channels with
        :func:`solver.names.map_shape_names`: a split pair (ICT ``browInnerUp_L/_R``, ``cheekPuff_L/_R``)
        is merged by the mean; channels no source drives (ICT has no ``tongueOut``) are written 0.
        Negative values are written 0 (Epic's ARKit code clamps there; the app never writes them).
    times : (T,) seconds. ``start_time`` (seconds, or a timecode string) is added; the timecode is
        ``HH:MM:SS:FF.mmm`` with FF at 60/s (:func:`format_timecode`), as the app writes even at 30 fps.
    head_ypr : (T, 3) head angles, radians, in ``head_convention``: ``"livelink"`` (as read from a
        take) or ``"facecap"`` (a solve's :func:`solver.geometry.rotations.rvec_to_ypr`, converted by
        :func:`head_ypr_to_livelink`). ``None`` → zeros, as the app writes with head rotation off.
    eye_ypr : (T, 6) ``LeftEyeYaw, LeftEyePitch, LeftEyeRoll, RightEyeYaw, RightEyePitch,
        RightEyeRoll`` in the app's convention; ``None`` → zeros (a solve without gaze;
        :func:`solver.tracking.gaze.livelink_eye_ypr` makes them from a solve's gaze).
    lost : how NaN cells (a solve's lost frames) are written, since the app never writes an empty
        cell. ``"hold"`` (default): every frame keeps its row (so positional readers stay in step
        with the video) and a lost value repeats the last tracked one (leading lost frames take the
        first tracked one): the face freezes instead of snapping to neutral. ``"interpolate"``:
        linear in time between tracked neighbours. ``"zero"``: 0 (neutral face, head frontal).
        ``"drop"``: lost frames (no finite weight) are left out, their timecodes skipped; any
        other NaN cell is held.
    count_column : ``"BlendshapeCount"`` (:data:`COUNT_COLUMN`, the current app, v1.4.2) or
        ``"BlendShapeCount"`` (older versions); its value is always 61, the number of value columns
        after it.
    fps : rows per second of the file (default :data:`LLF_FPS`, the app's 60, at which consumers
        play rows whatever the timecodes say); ``None`` writes the source rows at their own times.
        The rows are resampled at true times with :func:`resample_rows` (weights and head/eye
        angles linear between source frames, the take's duration kept; lost frames filled by
        ``lost`` first, or with ``"drop"`` the rows that fall on a lost frame left out).

    Returns the :class:`~solver.names.ShapeMapping` used (its ``unmapped_sources`` are shapes with no
    Live Link channel, its ``unmapped_targets`` the channels written as 0). Raises
    :class:`~solver.errors.FacecapError` if no name matches a Live Link channel or no frame is
    tracked, ``ValueError`` for arrays of the wrong shape.

    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "take.csv")
    >>> m = write_livelink_csv(p, ["jawOpen", "cheekPuff_L", "cheekPuff_R"], [[0.5, 0.2, 0.4]], [0.0])
    >>> t = read_livelink_csv(p)
    >>> len(t.names), float(t.weights[0, t.names.index("CheekPuff")].round(6)), m.unmapped_targets[:2]
    (52, 0.3, ['EyeBlinkLeft', 'EyeLookDownLeft'])
    """
    if head_convention not in ("livelink", "facecap"):
        raise ValueError(f"head_convention must be 'livelink' or 'facecap', not {head_convention!r}")
    if lost not in LOST_POLICIES:
        raise ValueError(f"lost must be one of {', '.join(LOST_POLICIES)}, not {lost!r}")
    if count_column.lower() not in _COUNT_COLUMNS:
        raise ValueError(f"count_column must be 'BlendShapeCount' or 'BlendshapeCount', not {count_column!r}")
    names, w, t = _take_arrays(names, weights, times)
    head = _angles(head_ypr, len(t), 3, "head_ypr")
    if head_convention == "facecap":
        head = head_ypr_to_livelink(head)
    eyes = _angles(eye_ypr, len(t), 6, "eye_ypr")
    start = parse_timecode(start_time) if isinstance(start_time, str) else float(start_time)

    mapping = map_shape_names(names, LIVELINK_SHAPES)
    if not mapping.matrix.any():
        raise FacecapError(f"none of the {len(names)} shape names ({', '.join(names[:4])}"
                           f"{', …' if len(names) > 4 else ''}) matches a Live Link Face channel "
                           "(ARKit names such as jawOpen, eyeBlinkLeft or eyeBlink_L)")
    used = mapping.matrix.any(axis=0)
    lost_cells = (~np.isfinite(w[:, used])).astype(np.float64) @ (mapping.matrix[:, used] != 0).T > 0
    shapes = np.where(lost_cells, np.nan, np.nan_to_num(w[:, used], nan=0.0) @ mapping.matrix[:, used].T)
    values = np.hstack([shapes, head, eyes])
    tracked = np.isfinite(w[:, used]).any(axis=1)
    if not tracked.any():
        raise FacecapError("no tracked frame to write: every frame's weights are NaN (lost)")
    if lost == "drop":
        values[tracked] = _fill_lost(values[tracked], t[tracked], "hold")  # other NaN cells are held
    else:
        values = _fill_lost(values, t, lost)
    t, values = resample_rows(t, values, fps, range(len(LIVELINK_SHAPES), values.shape[1]),
                              ~tracked if lost == "drop" else None)
    values[:, :len(LIVELINK_SHAPES)] = np.maximum(values[:, :len(LIVELINK_SHAPES)], 0.0)
    values = np.where((values < 0) & (values > -5e-11), 0.0, values) + 0.0  # never print "-0.0000000000"

    row_format = ",".join(["%.10f"] * values.shape[1])
    count = len(LIVELINK_COLUMNS) - 2
    lines = [",".join(["Timecode", count_column, *LIVELINK_COLUMNS[2:]])]
    lines += [f"{format_timecode(start + tk)},{count}," + row_format % tuple(row)
              for tk, row in zip(t.tolist(), values.tolist())]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return mapping
