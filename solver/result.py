"""The result of a take (:class:`TakeResult`: per-frame weights, pose and quality as plain arrays),
its writers (weights CSV, Live Link CSV, quality report) and its one-line warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FacecapError
from .geometry.camera import Camera
from .retarget.livelink import LLF_FPS
from .rig import Rig
from .settings import CaptureSettings


def _nan(shape) -> np.ndarray:
    return np.full(shape, np.nan)


@dataclass
class TakeResult:
    """Per-frame output of one take as plain arrays (NaN weights/pose on lost frames).

    Parameters
    ----------
    names : list of str
        The rig's shape names, the columns of ``weights``.
    frames, times : ndarray, shape (T,)
        Video frame indices and seconds.
    weights : ndarray, shape (T, N)
        Solved weights (NaN on lost frames).
    lost, recovered : ndarray of bool, shape (T,)
        No face / first frame after one.
    rvecs, tvecs, quaternions : ndarray
        Head pose per frame (see below).
    reprojection_error_px, reprojection_max_px, prior_energy, prior_log_density, landmark_confidence : ndarray, shape (T,)
        Quality per frame (see below).

    Notes
    -----
    ``frames`` (T,) video frame indices, ``times`` (T,) seconds, ``weights`` (T, N) in ``names``
    order, ``lost``/``recovered`` (T,) bool, ``rvecs``/``tvecs`` (T, 3) OpenCV camera-from-rig pose
    (rig units), ``quaternions`` (T, 4) wxyz; quality per frame: ``reprojection_error_px`` (mean)
    and ``reprojection_max_px``, ``prior_energy`` (px²), ``prior_log_density``,
    ``landmark_confidence`` (NaN where the landmark source gives none); ``landmarks`` (T, 68, 2)
    the raw input, ``projected`` (T, 68, 2) the solved face's landmarks; ``solve_seconds`` the
    time spent in the tracker. ``actor_rig``/``actor_report`` the performer's face learnt by actor
    calibration (:class:`~solver.actor.calibration.ActorFitReport`; None without). ``rejected`` (T,) marks frames whose landmarks could not be a face
    (:mod:`solver.landmarks.screening`; they count as lost, ``reject_reasons`` maps their frame index to
    why); ``warnings`` are one-line messages for the user (frames rejected, nothing solved, a
    poor fit) that the CLI and the batch print on stderr. ``gaze`` (T, 2, 2) each eye's yaw and
    pitch in the head's frame, radians (row 0 the performer's right eye; NaN where unknown; None
    when the take was solved without gaze; :mod:`solver.tracking.gaze`), ``gaze_offset`` (2, 2)
    the per-performer calibration subtracted. ``neutral_offsets`` (68, 3) the landmark offsets
    neutral calibration solved with and ``neutral_source`` where its rest came from ("marked
    frames", "every frame", "first second", a cluster; :mod:`solver.fitting.neutral`; None when it
    did not run), ``rest_frames`` the take's frame numbers it took as at rest (the marked ones, or
    those nearest the rest it found; empty for the rig's own neutral and for a rest taken from
    another take); ``head_rotation`` (3, 3) the rotation from the calibrated model's frame into the
    performer's head frame (:func:`~solver.fitting.neutral.rest_head_rotation`; None without
    calibration), which the gaze measures against; ``rest_open_level`` (2,) each eye's open aspect
    ratio at a rest taken from another take (``TakeSource.rest_take``; None: this take's own) and
    ``rest_take_frames`` that take's frame numbers at rest.
    """

    names: list[str]
    frames: np.ndarray
    times: np.ndarray
    weights: np.ndarray
    lost: np.ndarray
    recovered: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    quaternions: np.ndarray
    reprojection_error_px: np.ndarray
    reprojection_max_px: np.ndarray
    prior_energy: np.ndarray
    prior_log_density: np.ndarray
    landmark_confidence: np.ndarray
    camera: Camera | None = None
    landmarks: np.ndarray | None = None
    projected: np.ndarray | None = None
    solve_seconds: float = 0.0
    label: str = "take"
    settings: CaptureSettings | None = field(default=None, repr=False)
    rejected: np.ndarray | None = None
    reject_reasons: dict[int, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    actor_rig: Rig | None = field(default=None, repr=False)
    actor_report: object | None = field(default=None, repr=False)
    gaze: np.ndarray | None = None
    gaze_offset: np.ndarray | None = field(default=None, repr=False)
    neutral_offsets: np.ndarray | None = field(default=None, repr=False)
    neutral_source: str | None = None
    rest_frames: np.ndarray | None = None
    head_rotation: np.ndarray | None = field(default=None, repr=False)
    rest_open_level: np.ndarray | None = field(default=None, repr=False)
    rest_take_frames: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.frames.size)

    def rest_summary(self, first_frame: int = 0, frames: str = "frames") -> str | None:
        """Where neutral calibration's rest came from and, for a rest it found, the frames it took as
        at rest, for the user to check (``--neutral-frames`` reads the list back; ``first_frame`` 1
        and ``frames="clip frames"`` for the Solve panel's 1-based *Neutral Frames*); None when it
        did not run."""
        from .options import format_frame_list

        if self.neutral_source is None:
            return None
        if self.rest_take_frames is not None:
            if not len(self.rest_take_frames) or self.neutral_source.endswith("(marked frames)"):
                return self.neutral_source
            shown = format_frame_list(self.rest_take_frames + first_frame)
            return f"{self.neutral_source}, at rest in its {frames} {shown}"
        if self.rest_frames is None or not len(self.rest_frames) or self.neutral_source == "marked frames":
            return self.neutral_source
        return f"{self.neutral_source}, at rest in {frames} {format_frame_list(self.rest_frames + first_frame)}"

    def rest_mask(self) -> np.ndarray | None:
        """(T,) True on the frames neutral calibration took as the performer's rest
        (:attr:`rest_frames`); None when it found none."""
        if self.rest_frames is None or not len(self.rest_frames):
            return None
        return np.isin(self.frames, self.rest_frames)

    @property
    def n_lost(self) -> int:
        return int(self.lost.sum())

    @property
    def n_rejected(self) -> int:
        return 0 if self.rejected is None else int(self.rejected.sum())

    @property
    def mean_reprojection_px(self) -> float:
        """Mean reprojection error over the solved frames (NaN when none was solved)."""
        err = self.reprojection_error_px
        return float(np.nanmean(err)) if np.isfinite(err).any() else float("nan")

    @property
    def solve_fps(self) -> float:
        return self.n_frames / max(self.solve_seconds, 1e-9)

    def held_weights(self) -> np.ndarray:
        """Weights with each lost frame holding the last solved frame's (zeros before the first),
        as the tracker does while it has no face."""
        held = self.weights.copy()
        last = np.zeros(held.shape[1])
        for k in range(len(held)):
            if self.lost[k]:
                held[k] = last
            else:
                last = held[k]
        return held

    def head_ypr(self) -> np.ndarray:
        """(T, 3) head yaw, pitch, roll in radians (NaN on lost frames); see ``solver.geometry.rotations.rvec_to_ypr``.

        The performer's head, not the calibrated model's pose: turned by ``head_rotation`` when
        neutral calibration set one, so the head and the eyes (``gaze``, measured in the same head
        frame) give the world's gaze together. ``rvecs`` stay the model's pose, which overlays the
        footage."""
        from .geometry.rotations import matrix_to_ypr, rotation_matrix

        M = np.eye(3) if self.head_rotation is None else np.asarray(self.head_rotation, np.float64)
        out = _nan((self.n_frames, 3))
        for k in np.flatnonzero(~self.lost):
            out[k] = matrix_to_ypr(rotation_matrix(self.rvecs[k]) @ M.T)
        return out

    def _times_from_zero(self) -> np.ndarray:
        return self.times - self.times[0] if self.times[0] < 0 else self.times

    def write_weights_csv(self, path) -> None:
        """Write the weights in facecap's rig-named layout (``solver.retarget.livelink.write_weights_csv``:
        the rig's shape names, head yaw/pitch/roll, a ``frame`` column; lost frames empty; times
        shifted to start at 0 if the first is negative), atomically."""
        from .retarget.livelink import write_weights_csv

        write_weights_csv(path, self.names, self.weights, self._times_from_zero(), self.head_ypr(), self.frames)

    def write_livelink_csv(self, path, lost: str = "hold", fps: float | None = LLF_FPS):
        """Write a true Live Link Face CSV (the app's 63 columns; ``solver.retarget.livelink.write_livelink_csv``:
        shapes mapped to ARKit, head pose in the app's signs, lost frames as ``lost`` says, rows
        resampled to ``fps`` per second, 60 by default; ``None`` keeps the video's frames);
        returns the name mapping used (its ``unmapped_targets`` are written as 0)."""
        from .retarget.livelink import write_livelink_csv

        return write_livelink_csv(path, self.names, self.weights, self._times_from_zero(), self.head_ypr(),
                                  eye_ypr=self.livelink_eye_ypr(), head_convention="facecap", lost=lost,
                                  fps=fps)

    def livelink_eye_ypr(self) -> np.ndarray | None:
        """(T, 6) Live Link Face eye angles from :attr:`gaze` (None without gaze: written as 0)."""
        if self.gaze is None:
            return None
        from .tracking.gaze import livelink_eye_ypr

        return livelink_eye_ypr(self.gaze)

    def flagged_frames(self) -> np.ndarray:
        """Positions of solved frames whose reprojection error or pose jump is above the quality
        thresholds (:func:`solver.evaluation.quality.flag_frames`)."""
        from .evaluation.quality import flag_frames

        return flag_frames(self)

    def write_quality(self, weights_path, plot: bool = True) -> list[Path]:
        """The per-frame quality report beside a weights file: ``take.quality.csv`` and, with
        ``plot``, ``take.quality.png`` (:mod:`solver.evaluation.quality`); returns the paths written."""
        from .evaluation.quality import plot_quality, quality_path, write_quality_csv

        csv_path = quality_path(weights_path)
        out = [write_quality_csv(csv_path, self)]
        if plot:
            out.append(plot_quality(csv_path.with_suffix(".png"), self, title=f"{Path(self.label).name}: "
                                    f"{self.n_frames} frames, {self.n_lost} lost"))
        return out

    def write(self, path, format: str = "rig", llf_fps: float | None = LLF_FPS):
        """Write the weights as ``"rig"`` (:meth:`write_weights_csv`) or ``"llf"`` (:meth:`write_livelink_csv`
        at ``llf_fps`` rows per second)."""
        if format == "llf":
            return self.write_livelink_csv(path, fps=llf_fps)
        if format != "rig":
            raise FacecapError(f"unknown weights format {format!r}: choose 'rig' or 'llf'")
        return self.write_weights_csv(path)


#: A take whose mean reprojection error exceeds this (px) gets a "poor fit" warning.
POOR_FIT_PX = 25.0


def take_warnings(result: TakeResult) -> list[str]:
    """One-line warnings about a finished take: frames rejected, nothing solved, a poor fit."""
    out = []
    if result.n_rejected:
        frames = sorted(result.reject_reasons)
        shown = "; ".join(f"frame {f}: {result.reject_reasons[f]}" for f in frames[:3])
        out.append(f"{result.label}: {result.n_rejected} of {result.n_frames} frames rejected as implausible "
                   f"landmarks and treated as lost ({shown}{'; …' if len(frames) > 3 else ''})")
    if result.n_lost == result.n_frames:
        out.append(f"{result.label}: no frame was solved (no usable face in any of its {result.n_frames} "
                   "frames); the output holds no animation")
    elif result.mean_reprojection_px > POOR_FIT_PX:
        out.append(f"{result.label}: poor fit (mean reprojection error {result.mean_reprojection_px:.1f} px): "
                   "check the camera, the rig's landmark vertices and that the landmarks belong to this take")
    return out


class _Collector:
    """Per-frame rows of a take, turned into a :class:`TakeResult` at the end."""

    def __init__(self, n_shapes: int) -> None:
        self.n = n_shapes
        self.rows: dict[str, list] = {k: [] for k in (
            "frames", "times", "weights", "lost", "recovered", "rvecs", "tvecs", "quaternions",
            "err", "err_max", "energy", "logp", "landmarks", "projected", "rejected")}
        self.reasons: dict[int, str] = {}

    def add(self, frame: int, time: float, pts, r, reject: str | None = None) -> None:
        lost = bool(r.lost)
        row = self.rows
        row["rejected"].append(reject is not None)
        if reject is not None:
            self.reasons[int(frame)] = reject
        row["frames"].append(frame)
        row["times"].append(time)
        row["lost"].append(lost)
        row["recovered"].append(bool(getattr(r, "recovered", False)) and not lost)
        row["weights"].append(_nan(self.n) if lost else np.asarray(r.weights, float))
        row["rvecs"].append(_nan(3) if lost else np.asarray(r.rvec, float).ravel())
        row["tvecs"].append(_nan(3) if lost else np.asarray(r.tvec, float).ravel())
        row["quaternions"].append(_nan(4) if lost else np.asarray(r.quaternion, float).ravel())
        row["err"].append(np.nan if lost else float(r.reprojection_error_px))
        row["err_max"].append(np.nan if lost else float(r.reprojection_max_px))
        row["energy"].append(np.nan if lost else float(r.prior_energy))
        row["logp"].append(np.nan if lost else float(r.prior_log_density))
        row["landmarks"].append(_nan((68, 2)) if pts is None else np.asarray(pts, float))
        proj = r.landmarks_projected
        row["projected"].append(_nan((68, 2)) if lost or proj is None else np.asarray(proj, float))

    def result(self, names, camera, seconds: float, label: str, settings) -> TakeResult:
        r = self.rows
        return TakeResult(
            names=list(names), frames=np.array(r["frames"], np.int64),
            times=np.array(r["times"], np.float64), weights=np.array(r["weights"]),
            lost=np.array(r["lost"], bool), recovered=np.array(r["recovered"], bool),
            rvecs=np.array(r["rvecs"]), tvecs=np.array(r["tvecs"]), quaternions=np.array(r["quaternions"]),
            reprojection_error_px=np.array(r["err"]), reprojection_max_px=np.array(r["err_max"]),
            prior_energy=np.array(r["energy"]), prior_log_density=np.array(r["logp"]),
            landmark_confidence=_nan(len(r["frames"])), camera=camera,
            landmarks=np.array(r["landmarks"]), projected=np.array(r["projected"]),
            solve_seconds=seconds, label=label, settings=settings,
            rejected=np.array(r["rejected"], bool), reject_reasons=dict(self.reasons))
