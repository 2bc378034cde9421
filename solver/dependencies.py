"""What facecap's optional parts need, and whether this Python has it: one row per dependency with
its version, licence and what to do when it is missing. The Blender add-on's preferences show this
table; nothing here imports the heavy packages (only their metadata is read).

>>> rows = dependency_report()
>>> [r.name for r in rows][:3]
['numpy', 'scipy', 'opencv-python-headless']
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from dataclasses import dataclass


@dataclass
class Dependency:
    """One row: ``found`` and ``version`` ("" when missing), its ``licence``, what it is ``for``,
    and ``fix``: what to do when it is missing."""

    name: str
    found: bool
    version: str
    licence: str
    purpose: str
    fix: str


def _version(dist: str, module: str) -> tuple[bool, str]:
    if importlib.util.find_spec(module) is None:
        return False, ""
    try:
        return True, importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return True, "?"


def _model_row(name: str, locate, licence: str, purpose: str, fix: str) -> Dependency:
    from .errors import FacecapError

    try:
        path = locate()
    except FacecapError:
        return Dependency(name, False, "", licence, purpose, fix)
    return Dependency(name, True, str(path), licence, purpose, fix)


def dependency_report() -> list[Dependency]:
    """The rows, in the order a user needs them: solver, default landmark source, dlib."""
    from .landmarks.detectors import PREDICTOR_FILE, dlib_model_path
    from .landmarks.mediapipe_source import find_task_model, has_legacy_face_mesh

    reinstall = "reinstall the FaceCap extension (its zip bundles it for this Blender)"
    rows = []
    for dist, module, licence, purpose in (
            ("numpy", "numpy", "BSD-3-Clause", "arrays (Blender's own)"),
            ("scipy", "scipy", "BSD-3-Clause", "the solver"),
            ("opencv-python-headless", "cv2", "Apache-2.0", "video, PnP, calibration"),
            ("mediapipe", "mediapipe", "Apache-2.0", "landmarks: the default MediaPipe source")):
        found, version = _version(dist, module)
        rows.append(Dependency(dist, found, version, licence, purpose, reinstall))
    mp_found = rows[-1].found
    if mp_found and not has_legacy_face_mesh():
        rows.append(_model_row("MediaPipe face landmarker model", find_task_model, "Apache-2.0",
                               "landmarks: the MediaPipe source's model", reinstall))
    found, version = _version("dlib-bin", "dlib")
    rows.append(Dependency("dlib-bin", found, version, "BSL-1.0", "landmarks: the dlib source",
                           reinstall + " (or choose the MediaPipe source)"))
    rows.append(_model_row(
        "dlib 68-point model", lambda: dlib_model_path(PREDICTOR_FILE),
        "iBUG 300-W: NON-COMMERCIAL use only", "landmarks: the dlib source's model",
        "choose your shape_predictor_68_face_landmarks.dat in these preferences, or install an extension "
        "built --with-dlib-model (or use the MediaPipe source)"))
    return rows
