"""Per-frame quality report of a solved take: a ``*.quality.csv`` sidecar, a PNG plot, flagged frames.

``result`` is any object with the per-take arrays of a solve (duck-typed): ``names`` (N),
``frames`` (T,), ``times`` (T,) s, ``weights`` (T, N) with NaN rows on lost frames, ``lost`` (T,)
bool, ``recovered`` (T,) bool (tracking re-acquired on this frame), ``rvecs`` / ``tvecs`` (T, 3)
model → camera, ``reprojection_error_px`` / ``reprojection_max_px`` (T,), ``prior_energy`` (T,),
``prior_log_density`` (T,), ``landmark_confidence`` (T,) (NaN when the detector gives none).

Pose jumps are measured between consecutive *solved* frames: the rotation angle of
``R_k · R_prevᵀ`` in degrees and ``‖t_k − t_prev‖`` (rig units, cm for ICT: the motion of the rig's
origin in the camera frame). A frame is **flagged** when it was solved and its mean reprojection
error or either pose jump is above its threshold.

Default thresholds (:data:`REPROJECTION_THRESHOLD_PX`, :data:`JUMP_THRESHOLD`) come from
``benchmarks/bench_evaluate.py --quality``: on the closed loop of ``python -m solver bench`` (σ = 2 px
+ 2 % outliers, facecap default prior, 3,809 frames) the mean reprojection error was at most 4.8 px
(median 2.6) and the pose jumps at most 1.1° and 0.45 cm per frame. 6 px sits 25 % above that
noise-only maximum; 5° and 2 cm per frame leave room for real head motion faster than the
benchmark's, so a flag marks a frame that landmark noise alone does not explain.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import cv2
import numpy as np

from ..fileio import atomic_write_text

REPROJECTION_THRESHOLD_PX = 6.0
JUMP_THRESHOLD = (5.0, 2.0)          # degrees, cm per frame
COLUMNS = ["frame", "time", "lost", "recovered", "reprojection_mean_px", "reprojection_max_px",
           "prior_energy", "prior_log_likelihood", "landmark_confidence", "pose_jump_deg",
           "pose_jump_cm", "flagged"]


def quality_path(weights_path: str | os.PathLike) -> Path:
    """The sidecar path of a weights file: ``take.csv`` → ``take.quality.csv``."""
    p = Path(weights_path)
    return p.with_name((p.name[: -len(p.suffix)] if p.suffix else p.name) + ".quality.csv")


def _arr(result, name: str, T: int, fill=np.nan) -> np.ndarray:
    value = getattr(result, name, None)
    if value is None:
        return np.full(T, fill)
    out = np.asarray(value, np.float64).reshape(T, *np.shape(value)[1:])
    return out


def pose_jumps(result) -> tuple[np.ndarray, np.ndarray]:
    """(degrees (T,), translation (T,)) from the previous solved frame; NaN on lost frames and on
    the first solved frame."""
    from scipy.spatial.transform import Rotation

    lost = np.asarray(result.lost, bool)
    r = np.asarray(result.rvecs, np.float64)
    t = np.asarray(result.tvecs, np.float64)
    ok = np.flatnonzero(~lost & np.isfinite(r).all(1) & np.isfinite(t).all(1))
    deg = np.full(len(lost), np.nan)
    cm = np.full(len(lost), np.nan)
    if len(ok) > 1:
        cur, prev = ok[1:], ok[:-1]
        rel = Rotation.from_rotvec(r[cur]) * Rotation.from_rotvec(r[prev]).inv()
        deg[cur] = np.degrees(rel.magnitude())
        cm[cur] = np.linalg.norm(t[cur] - t[prev], axis=1)
    return deg, cm


def _flags(result, reprojection_threshold_px: float, jump_threshold: tuple[float, float]) -> np.ndarray:
    T = len(result.lost)
    lost = np.asarray(result.lost, bool)
    reproj = _arr(result, "reprojection_error_px", T)
    deg, cm = pose_jumps(result)
    with np.errstate(invalid="ignore"):
        over = (reproj > reprojection_threshold_px) | (deg > jump_threshold[0]) | (cm > jump_threshold[1])
    return over & ~lost


def flag_frames(result, reprojection_threshold_px: float = REPROJECTION_THRESHOLD_PX,
                jump_threshold: tuple[float, float] = JUMP_THRESHOLD) -> np.ndarray:
    """Positions (into the result's arrays) of solved frames whose mean reprojection error or pose
    jump (degrees, cm) is above the threshold."""
    return np.flatnonzero(_flags(result, reprojection_threshold_px, jump_threshold))


def quality_table(result, reprojection_threshold_px: float = REPROJECTION_THRESHOLD_PX,
                  jump_threshold: tuple[float, float] = JUMP_THRESHOLD) -> dict[str, np.ndarray]:
    """The sidecar's columns as arrays (``COLUMNS`` order)."""
    T = len(result.lost)
    deg, cm = pose_jumps(result)
    return {
        "frame": np.asarray(result.frames), "time": _arr(result, "times", T),
        "lost": np.asarray(result.lost, bool), "recovered": np.asarray(getattr(result, "recovered", np.zeros(T)), bool),
        "reprojection_mean_px": _arr(result, "reprojection_error_px", T),
        "reprojection_max_px": _arr(result, "reprojection_max_px", T),
        "prior_energy": _arr(result, "prior_energy", T),
        "prior_log_likelihood": _arr(result, "prior_log_density", T),
        "landmark_confidence": _arr(result, "landmark_confidence", T),
        "pose_jump_deg": deg, "pose_jump_cm": cm,
        "flagged": _flags(result, reprojection_threshold_px, jump_threshold),
    }


def _cell(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    f = float(v)
    return "" if not math.isfinite(f) else f"{f:.6g}"


def write_quality_csv(path: str | os.PathLike, result, reprojection_threshold_px: float = REPROJECTION_THRESHOLD_PX,
                      jump_threshold: tuple[float, float] = JUMP_THRESHOLD) -> Path:
    """Write the per-frame quality sidecar atomically (NaN → empty cell, booleans as 0/1)."""
    table = quality_table(result, reprojection_threshold_px, jump_threshold)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for k in range(len(table["frame"])):
        w.writerow([_cell(table[c][k]) for c in COLUMNS])
    path = Path(path)
    atomic_write_text(path, buf.getvalue())
    return path


# ================================================================ plot
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_PALETTE = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140),
            (194, 119, 227), (127, 127, 127)]   # BGR


def most_active(result, n: int = 6) -> list[int]:
    """Indices of the ``n`` shapes with the highest mean weight over the solved frames."""
    W = np.asarray(result.weights, np.float64)
    mean = np.nanmean(np.where(np.isfinite(W), W, np.nan), axis=0) if np.isfinite(W).any() else np.zeros(W.shape[1])
    return [int(i) for i in np.argsort(-np.nan_to_num(mean, nan=-1.0))[:n]]


def _nice_step(span: float, target: int = 6) -> float:
    raw = span / max(target, 1)
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    return next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)


class _Axes:
    """A plot area inside an image: data (x, y) → pixels, with labelled ticks."""

    def __init__(self, img, box, xlim, ylim):
        self.img, (self.x0, self.y0, self.x1, self.y1) = img, box
        self.xlim, self.ylim = xlim, ylim

    def px(self, x, y):
        (a, b), (c, d) = self.xlim, self.ylim
        u = self.x0 + (np.asarray(x, np.float64) - a) / max(b - a, 1e-12) * (self.x1 - self.x0)
        v = self.y1 - (np.asarray(y, np.float64) - c) / max(d - c, 1e-12) * (self.y1 - self.y0)
        return u, v

    def frame(self, xlabel: str, ylabel: str, xticks: bool = True) -> None:
        img = self.img
        cv2.rectangle(img, (self.x0, self.y0), (self.x1, self.y1), (0, 0, 0), 1)
        for value in np.arange(0, self.ylim[1] + 1e-9, _nice_step(self.ylim[1] - self.ylim[0], 4)):
            _, v = self.px(self.xlim[0], value)
            cv2.line(img, (self.x0 - 4, int(v)), (self.x0, int(v)), (0, 0, 0), 1)
            cv2.putText(img, f"{value:g}", (self.x0 - 44, int(v) + 4), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        if xticks:
            step = _nice_step(self.xlim[1] - self.xlim[0], 8)
            for value in np.arange(math.ceil(self.xlim[0] / step) * step, self.xlim[1] + 1e-9, step):
                u, _ = self.px(value, self.ylim[0])
                cv2.line(img, (int(u), self.y1), (int(u), self.y1 + 4), (0, 0, 0), 1)
                cv2.putText(img, f"{value:g}", (int(u) - 10, self.y1 + 18), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.putText(img, xlabel, ((self.x0 + self.x1) // 2 - 30, self.y1 + 36), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        lab = np.full((20, self.y1 - self.y0, 3), 255, np.uint8)
        cv2.putText(lab, ylabel, (4, 14), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        img[self.y0:self.y1, self.x0 - 66:self.x0 - 46] = np.rot90(lab)

    def shade(self, x, mask, colour=(225, 225, 225)) -> None:
        """Shade the spans of ``x`` where ``mask`` is true."""
        m = np.r_[False, np.asarray(mask, bool), False]
        starts, ends = np.flatnonzero(np.diff(m.astype(int)) == 1), np.flatnonzero(np.diff(m.astype(int)) == -1) - 1
        dx = np.median(np.diff(x)) if len(x) > 1 else 1.0
        for a, b in zip(starts, ends):
            u0, _ = self.px(x[a] - dx / 2, 0)
            u1, _ = self.px(x[b] + dx / 2, 0)
            cv2.rectangle(self.img, (int(max(u0, self.x0)), self.y0 + 1), (int(min(u1, self.x1)), self.y1 - 1), colour, -1)

    def curve(self, x, y, colour, thickness: int = 1) -> None:
        u, v = self.px(x, np.clip(y, *self.ylim))
        ok = np.isfinite(u) & np.isfinite(v)
        breaks = np.flatnonzero(np.diff(ok.astype(int)) != 0) + 1
        for seg in np.split(np.arange(len(u)), breaks):
            if len(seg) and ok[seg[0]]:
                pts = np.column_stack([u[seg], v[seg]]).round().astype(np.int32)
                cv2.polylines(self.img, [pts], False, colour, thickness, cv2.LINE_AA)


def plot_quality(path: str | os.PathLike, result, n_shapes: int = 6,
                 reprojection_threshold_px: float = REPROJECTION_THRESHOLD_PX,
                 jump_threshold: tuple[float, float] = JUMP_THRESHOLD, size: tuple[int, int] = (1200, 640),
                 title: str = "") -> Path:
    """PNG: weight curves of the ``n_shapes`` most active shapes and the reprojection error over
    time, lost frames shaded, flagged frames marked red, the threshold as a dashed line."""
    from .figures import write_png

    W_img, H_img = size
    img = np.full((H_img, W_img, 3), 255, np.uint8)
    T = len(result.lost)
    times = _arr(result, "times", T)
    x = times if np.isfinite(times).all() and T > 1 and np.ptp(times) > 0 else np.asarray(result.frames, np.float64)
    xlabel = "time (s)" if x is times else "frame"
    xlim = (float(x.min()), float(x.max()) if T > 1 and x.max() > x.min() else float(x.min()) + 1)
    lost = np.asarray(result.lost, bool)
    left, right, mid = 80, W_img - 170, int(H_img * 0.55)
    if title:
        cv2.putText(img, title, (left, 20), _FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    top = _Axes(img, (left, 30, right, mid - 20), xlim, (0.0, 1.0))
    reproj = _arr(result, "reprojection_error_px", T)
    finite = reproj[np.isfinite(reproj)]
    ymax = max(1.5 * reprojection_threshold_px, float(np.percentile(finite, 99.5)) * 1.1 if finite.size else 0.0)
    bottom = _Axes(img, (left, mid + 10, right, H_img - 50), xlim, (0.0, ymax))
    for ax in (top, bottom):
        ax.shade(x, lost)
    W = np.asarray(result.weights, np.float64)
    for k, i in enumerate(most_active(result, n_shapes)):
        colour = _PALETTE[k % len(_PALETTE)]
        top.curve(x, W[:, i], colour, 2)
        y = 40 + 20 * k
        cv2.line(img, (right + 12, y), (right + 32, y), colour, 2)
        cv2.putText(img, str(result.names[i])[:20], (right + 38, y + 4), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    bottom.curve(x, reproj, (60, 60, 60), 1)
    _, ty = bottom.px(xlim[0], reprojection_threshold_px)
    for u in range(left, right, 12):   # dashed threshold line
        cv2.line(img, (u, int(ty)), (min(u + 6, right), int(ty)), (0, 0, 200), 1)
    cv2.putText(img, f"threshold {reprojection_threshold_px:g} px", (right + 12, int(ty) + 4), _FONT, 0.42,
                (0, 0, 200), 1, cv2.LINE_AA)
    flagged = flag_frames(result, reprojection_threshold_px, jump_threshold)
    for k in flagged:
        u, v = bottom.px(x[k], min(reproj[k], ymax) if np.isfinite(reproj[k]) else ymax)
        cv2.circle(img, (int(u), int(v)), 3, (0, 0, 220), -1, cv2.LINE_AA)
    cv2.rectangle(img, (right + 12, H_img - 92), (right + 28, H_img - 80), (225, 225, 225), -1)
    cv2.putText(img, f"lost ({int(lost.sum())})", (right + 34, H_img - 81), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.circle(img, (right + 20, H_img - 66), 3, (0, 0, 220), -1, cv2.LINE_AA)
    cv2.putText(img, f"flagged ({len(flagged)})", (right + 34, H_img - 62), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    top.frame(xlabel, "weight", xticks=False)
    bottom.frame(xlabel, "reprojection (px)")
    return write_png(path, img)
