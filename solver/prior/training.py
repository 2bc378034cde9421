"""Training data for the 3D prior: accurate captures turned into the rig's weights.

Shared by ``python -m solver train-prior`` and the add-on's *Train Prior* operator (which adds
weights sampled from shape-key Actions in the .blend as ``extra`` chunks):

* Live Link Face CSV takes (ARKit TrueDepth weights): channels mapped onto the rig's shapes by name
  (:func:`solver.names.map_shape_names`), clipped to the rig's box [0, 1], rows with a missing
  value dropped;
* optical marker captures: solved into the rig's weights with the paper's bounded L1/Tikhonov 3D fit
  (:mod:`solver.prior.markers`); without a marker map, markers with iBUG equivalents (AnimFace names) place
  the others on the rig's face region.
"""

from __future__ import annotations

import os
import warnings
from typing import Callable, Iterable

import numpy as np

from ..errors import FacecapError, FacecapWarning, InputFileError

#: Fewer usable frames than this cannot train a prior (the KDE and covariance need a spread).
MIN_TRAINING_FRAMES = 10
#: Training data that move fewer than this fraction of the rig's shapes get a warning.
FEW_SHAPES_FRACTION = 0.5
#: Largest magnitude of a training weight (marker fits and captures give 0..1; ``extra`` is checked).
MAX_TRAINING_WEIGHT = 1e3

Log = Callable[[str], None]


def _quiet(_msg: str) -> None:
    pass


def capture_weights(rig, path, log: Log = _quiet) -> np.ndarray:
    """Weights (T, N) in the rig's shape order from one Live Link Face CSV take."""
    from ..retarget.livelink import read_livelink_csv
    from ..names import map_shape_names

    take = read_livelink_csv(path)
    mapping = map_shape_names(take.names, rig.names)
    if not mapping.matrix.any():
        raise InputFileError(f"{path}: none of its {len(take.names)} columns ({', '.join(take.names[:4])} …) "
                             f"matches a shape of the rig ({', '.join(rig.names[:4])} …); check that the "
                             "file is a capture of these shapes, or fix the rig's shape names")
    W = mapping.apply(np.nan_to_num(take.weights))
    W = np.clip(W[np.isfinite(take.weights).all(1)], 0.0, 1.0)
    msg = f"  {path}: {len(W)} frames, {take.fps:g} fps"
    if mapping.unmapped_sources:
        msg += f"; channels not in the rig (ignored): {', '.join(mapping.unmapped_sources)}"
    if mapping.unmapped_targets:
        msg += f"; rig shapes no channel drives (held at 0): {', '.join(mapping.unmapped_targets)}"
    log(msg)
    return W


def marker_weights(rig, path, marker_map: dict[str, int] | None = None, beta: float = 1e-3,
                   eps: float = 1e-6, log: Log = _quiet) -> np.ndarray:
    """Weights (T, N) from one marker capture (CSV or C3D); frames the fit could not solve dropped."""
    from .markers import ANIMFACE_TO_IBUG, marker_map_from_landmarks, read_markers, solve_marker_weights

    traj = read_markers(path)
    if marker_map is None:
        marker_map = marker_map_from_landmarks(rig, traj, ANIMFACE_TO_IBUG, rig.vertex_region("face"))
    res = solve_marker_weights(rig, traj, marker_map, beta=beta, eps=eps)
    ok = np.isfinite(res.weights).all(1)
    unused = [n for n in traj.names if n not in marker_map]
    log(f"  {path}: {int(ok.sum())} of {traj.n_frames} frames solved from {len(res.marker_names)} "
        f"markers (median fit residual {np.nanmedian(res.rms):.3f} rig units)"
        + (f"; markers not in the map: {', '.join(unused)}" if unused else ""))
    return np.asarray(res.weights)[ok]


def collect_training_weights(rig, captures: Iterable = (), markers: Iterable = (), marker_map=None,
                             beta: float = 1e-3, eps: float = 1e-6, extra: Iterable[np.ndarray] = (),
                             log: Log = _quiet) -> np.ndarray:
    """Training weights (T, N) for ``rig`` from Live Link Face CSVs, marker files and ``extra``
    chunks already in the rig's shape order; ``marker_map`` is a JSON path or a dict (None: derived)."""
    from .markers import load_marker_map

    parts = [capture_weights(rig, p, log) for p in captures]
    if isinstance(marker_map, (str, os.PathLike)):
        marker_map = load_marker_map(marker_map, rig.n_vertices)
    parts += [marker_weights(rig, p, marker_map or None, beta, eps, log) for p in markers]
    parts += [np.asarray(c, dtype=np.float64) for c in extra]
    if not parts:
        raise FacecapError("no training data: give Live Link Face CSV takes and/or marker captures")
    data = np.vstack(parts)
    data = data[np.isfinite(data).all(axis=1)]
    if len(data) < MIN_TRAINING_FRAMES:
        raise FacecapError(f"only {len(data)} usable training frames: give more capture data "
                           f"(at least {MIN_TRAINING_FRAMES})")
    if not (np.abs(data) <= MAX_TRAINING_WEIGHT).all():
        raise FacecapError(f"training weights beyond ±{MAX_TRAINING_WEIGHT:g}: the extra data are not "
                           "blendshape weights (about 0..1)")
    driven = np.ptp(data, axis=0) > 1e-6
    if driven.sum() < FEW_SHAPES_FRACTION * data.shape[1]:
        idle = [n for n, d in zip(rig.names, driven) if not d]
        warnings.warn(FacecapWarning(
            f"the training data move only {int(driven.sum())} of the rig's {data.shape[1]} shapes; the prior "
            f"will hold the others ({', '.join(idle[:5])}{' …' if len(idle) > 5 else ''}) near their constant "
            "value: give captures of those shapes, or check that the capture's channel names match the rig's"),
            stacklevel=2)
    return data


def prior_summary(kde) -> str:
    """One line on a trained prior: frames and clusters per face region."""
    clusters = dict(getattr(kde, "n_clusters_", {}) or {})
    total = sum(clusters.values())
    parts = ", ".join(f"{r} {n}" for r, n in clusters.items())
    return f"{int(getattr(kde, 'n_frames_', 0))} frames → {total} clusters ({parts})"
