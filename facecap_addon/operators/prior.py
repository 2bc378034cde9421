"""Prior stage: train the 3D spatial prior from captures or Actions, pack it into the .blend."""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, CollectionProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from solver.errors import FacecapError, InputFileError
from solver.prior.kde import KDEPrior
from solver.names import map_shape_names
from solver.prior.training import collect_training_weights, prior_summary

from .. import keyframes, scene_io
from ..bake import SOLVED_TAG
from ..compat import path_options
from .common import (PACKED_PRIOR_TEXT, abspath, invoke_with_file_browser, output_path,
                     poll_all, reports_errors, rig_object, settings, why_busy, why_no_prior_chosen,
                     why_no_prior_file, why_no_rig)


#: File types each prior source reads from a folder, and what to call them in a message.
INPUT_TYPES = {"LIVELINK": ((".csv",), "CSVs"), "MARKERS": ((".csv", ".c3d"), "marker files (CSV or C3D)")}


def split_inputs(text: str, source: str) -> list[str]:
    """The files of the Files field: paths separated by ';' (blend-relative '//' ones too); a
    folder stands for every file of the source's types in it and its sub-folders (sorted). A
    folder without any, or a missing file, is an error naming it."""
    suffixes, what = INPUT_TYPES[source]
    out = []
    for part in [p.strip() for p in text.split(";") if p.strip()]:
        path = abspath(part)
        if os.path.isdir(path):
            found = sorted(str(f) for f in Path(path).rglob("*") if f.suffix.lower() in suffixes and f.is_file())
            if not found:
                raise InputFileError(f"0 {what} found in {path} (its sub-folders searched too): choose "
                                     "the folder or the files of the captures in FaceCap ▸ Prior ▸ Files")
            out.extend(found)
        elif os.path.isfile(path):
            out.append(path)
        else:
            raise InputFileError(f"{path}: no such file or folder (FaceCap ▸ Prior ▸ Files)")
    return out


def _action_weights(rig_obj, solver_names: list[str]):
    """Weights (T, N) sampled at every frame of each shape-key Action in the file (except
    FaceCap's own solves), mapped to the rig's solver names."""
    chunks = []
    for action in bpy.data.actions:
        if action.get(SOLVED_TAG):
            continue                   # FaceCap's own solves would make the prior circular
        curves = keyframes.read_shape_key_curves(action)
        if not curves:
            continue
        names = sorted(curves)
        lo = min(c[0].min() for c in curves.values() if c[0].size)
        hi = max(c[0].max() for c in curves.values() if c[0].size)
        frames = np.arange(np.floor(lo), np.ceil(hi) + 1)
        w = keyframes.sample_curves(action, names, frames)
        auto = scene_io.auto_solver_names(names)
        m = map_shape_names([auto[n] for n in names], solver_names)
        if m.matrix.any():
            chunks.append(m.apply(w))
    return chunks


def gather_prior_data(source: str, inputs: str, rig_obj, rig, marker_map: str = "") -> np.ndarray:
    """Training weights (T, N) in ``rig``'s shape order from the chosen source (the file reading and
    marker solving are :mod:`solver.prior.training`'s; only the Actions are Blender's)."""
    if source == "LIVELINK":
        files = split_inputs(inputs, source)
        if not files:
            raise FacecapError("choose Live Link Face CSV files (or a folder of them) in FaceCap ▸ Prior ▸ Files")
        return collect_training_weights(rig, captures=files)
    if source == "ACTIONS":
        chunks = _action_weights(rig_obj, list(rig.names))
        if not chunks:
            raise FacecapError("no shape-key Actions in this file match the rig's shape keys")
        return collect_training_weights(rig, extra=chunks)
    if source == "MARKERS":
        files = split_inputs(inputs, source)
        if not files:
            raise FacecapError("choose marker capture files (CSV or C3D, or a folder of them) in "
                               "FaceCap ▸ Prior ▸ Files")
        return collect_training_weights(rig, markers=files, marker_map=abspath(marker_map) or None)
    raise FacecapError(f"unknown prior source {source!r}")


def summarise_prior(kde) -> tuple[str, int, int]:
    """(summary line, clusters, frames) of a trained prior, for the Prior panel."""
    return prior_summary(kde), int(sum(kde.n_clusters_.values())), int(kde.n_frames_)


class FACECAP_OT_train_prior(ExportHelper, bpy.types.Operator):
    """Train the 3D spatial prior for the rig from capture data"""

    bl_idname = "facecap.train_prior"
    bl_label = "Train Prior"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filepath: StringProperty(name="Save As", subtype="FILE_PATH", options=path_options({"SKIP_SAVE"}),
                             description="Where to write the prior .npz (default: the Prior path, or "
                                         "beside the .blend)")
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"},
                                description="Files the file browser lists")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy, why_no_rig)

    def invoke(self, context, event):
        name = f"facecap_prior_{bpy.path.clean_name(rig_object(context).name)}.npz"
        return invoke_with_file_browser(self, context, settings(context).prior_path, name)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        obj = rig_object(context)
        path = output_path(self, context, s.prior_path,                     # before the work
                           f"facecap_prior_{bpy.path.clean_name(obj.name)}.npz")
        rig, _keys = scene_io.rig_for_object(obj)
        data = gather_prior_data(s.prior_source, s.prior_inputs, obj, rig, s.marker_map_path)
        kde = KDEPrior().fit(data, list(rig.names), list(rig.regions))
        kde.save(path)
        s.prior_path = bpy.path.relpath(path) if bpy.data.filepath else path
        s.prior_summary, s.prior_clusters, s.prior_frames = summarise_prior(kde)
        self.report({"INFO"}, f"prior: {s.prior_summary} → {path}")


def packed_prior_path() -> str:
    """Unpack the prior stored in the .blend (see :class:`FACECAP_OT_pack_prior`) to a temporary
    file and return its path ("" when none is packed)."""
    import base64
    import hashlib
    import tempfile

    text = bpy.data.texts.get(PACKED_PRIOR_TEXT)
    if text is None:
        return ""
    data = base64.b64decode(text.as_string())
    path = Path(tempfile.gettempdir()) / f"facecap_prior_{hashlib.sha1(data).hexdigest()[:12]}.npz"
    if not path.exists():
        from solver.fileio import atomic_write_bytes

        atomic_write_bytes(path, data)
    return str(path)


def prior_file(settings) -> str:
    """The prior to use: the chosen file if it exists, else the copy packed in the .blend."""
    path = abspath(settings.prior_path)
    if path and os.path.isfile(path):
        return path
    packed = packed_prior_path()
    if packed:
        return packed
    if path:
        raise InputFileError(f"{path}: prior file not found (and no prior is packed in this .blend)")
    return ""


class FACECAP_OT_pack_prior(bpy.types.Operator):
    """Keep a copy of the prior inside the .blend (used when the prior file is not found)"""

    bl_idname = "facecap.pack_prior"
    bl_label = "Pack Prior into .blend"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_prior_file)

    @reports_errors
    def execute(self, context):
        import base64

        s = settings(context)
        path = abspath(s.prior_path)
        if not path or not os.path.isfile(path):
            raise InputFileError(
                f"{path or 'no prior chosen'}: choose or train a prior file first")
        text = bpy.data.texts.get(PACKED_PRIOR_TEXT) or bpy.data.texts.new(PACKED_PRIOR_TEXT)
        text.from_string(base64.b64encode(Path(path).read_bytes()).decode("ascii"))
        text.use_fake_user = True
        self.report({"INFO"}, f"prior packed into the .blend ({os.path.getsize(path) // 1024} KiB)")


class FACECAP_OT_prior_info(bpy.types.Operator):
    """Read the chosen prior file and show how many clusters and frames it holds"""

    bl_idname = "facecap.prior_info"
    bl_label = "Prior Info"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_no_prior_chosen)

    @reports_errors
    def execute(self, context):
        s = settings(context)
        path = prior_file(s)
        if not path:
            raise FacecapError("no prior chosen: choose a prior file in FaceCap ▸ Prior (or Train Prior)")
        kde = KDEPrior.load(path)
        s.prior_summary, s.prior_clusters, s.prior_frames = summarise_prior(kde)



class FACECAP_OT_choose_prior_inputs(ImportHelper, bpy.types.Operator):
    """Choose the capture files (several at once) or a folder of them (its sub-folders too) to
    train the prior from"""

    bl_idname = "facecap.choose_prior_inputs"
    bl_label = "Choose Capture Files"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options=path_options({"HIDDEN", "SKIP_SAVE"}),
                             description="The file the file browser points at")
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"},
                              description="The files chosen in the file browser")
    directory: StringProperty(subtype="DIR_PATH", options=path_options({"HIDDEN", "SKIP_SAVE"}),
                              description="The folder shown in the file browser")
    filter_glob: StringProperty(default="*.csv;*.c3d", options={"HIDDEN"},
                                description="Files the file browser lists")
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"},
                                description="List folders in the file browser")

    @classmethod
    def poll(cls, context):
        return poll_all(cls, context, why_busy)

    @reports_errors
    def execute(self, context):
        folder = abspath(self.directory) or os.path.dirname(abspath(self.filepath))
        if not folder:
            raise FacecapError("choose capture files or a folder in the file browser")
        names = [f.name for f in self.files if f.name]
        paths = [os.path.join(folder, n) for n in names] or [folder]   # none selected: the folder
        keep = (lambda p: bpy.path.relpath(p)) if bpy.data.filepath else (lambda p: p)
        settings(context).prior_inputs = ";".join(keep(p) for p in paths)
        self.report({"INFO"}, f"{len(paths)} files chosen" if names else f"the folder {folder} (with its sub-folders)")


CLASSES = (FACECAP_OT_train_prior, FACECAP_OT_pack_prior, FACECAP_OT_prior_info, FACECAP_OT_choose_prior_inputs)
