"""What every FaceCap operator shares: one-line error reports, the step-job runner, and lookups of
the scene's rig, clip and paths.

Every operator turns bad input into ``self.report({'ERROR'}, message)`` + ``{'CANCELLED'}`` (never a
traceback in the user's face). Long work (detection, solve) is a step generator from
:mod:`solver.session` wrapped in a :class:`StepJob`: ``execute()`` (scripts, background mode) runs it
to the end, ``invoke()`` runs it from a modal timer with a progress bar, and Esc cancels. Blender data
is only written in :meth:`StepJob.finish`, after the last step, so a cancelled job leaves nothing.
"""

from __future__ import annotations

import functools
import os
import time
import traceback
from pathlib import Path

import bpy

from solver.errors import FacecapError, InputFileError
from solver.take import open_video_checked
from solver.progress import Progress

from .. import scene_io
from ..rig_io import RigError


def is_user_error(exc: BaseException) -> bool:
    """Errors whose message is meant for the user: facecap's own and the file system's."""
    return isinstance(exc, (FacecapError, OSError))


def fail(op, exc: BaseException) -> set:
    """Report ``exc`` on ``op`` as one line; internal errors also go to the console."""
    if is_user_error(exc):
        op.report({"ERROR"}, str(exc))
    else:
        traceback.print_exc()
        op.report({"ERROR"}, f"FaceCap internal error: {type(exc).__name__}: {exc}")
    return {"CANCELLED"}


def reports_errors(execute):
    """Wrap an operator's ``execute``: an error is reported as one line and cancels (never raises).

    The wrapped method returns nothing on success (→ ``{'FINISHED'}``) or its own result set.
    """
    @functools.wraps(execute)
    def wrapper(self, context):
        try:
            result = execute(self, context)
        except Exception as exc:          # noqa: BLE001 — an operator reports, it must not raise
            return fail(self, exc)
        return {"FINISHED"} if result is None else result
    return wrapper


def settings(context):
    return context.scene.facecap


def abspath(path: str) -> str:
    return bpy.path.abspath(path) if path else ""


def rig_object(context) -> bpy.types.Object:
    """The face rig: the chosen Face Rig, else the active mesh when it has shape keys; a
    :class:`RigError` saying what to pick otherwise (never another type of object)."""
    reason = why_no_rig(context)
    if reason:
        raise RigError(reason[0].lower() + reason[1:])
    return rig_candidate(context)


def _chosen_clip(context):
    """The panel's clip, else the clip editor's (``None`` when neither)."""
    found = settings(context).clip
    return found if found is not None else getattr(getattr(context, "space_data", None), "clip", None)


def clip(context) -> bpy.types.MovieClip:
    found = _chosen_clip(context)
    if found is None:
        raise FacecapError("no video loaded: use FaceCap ▸ Video ▸ Load Video first")
    return found


def checked_reader(movie_clip):
    path = scene_io.clip_path(movie_clip)
    if not os.path.isfile(path):
        raise InputFileError(f"{path}: video file not found")
    return open_video_checked(path)


def default_path(context, name: str) -> str:
    if bpy.data.filepath:
        return str(Path(bpy.data.filepath).with_name(name))
    raise FacecapError(f"save the .blend first (or choose a file path) so FaceCap knows where to write {name}")


def scene_inputs() -> list[str]:
    """Every file the open .blend reads: itself, its movie clips, images, sounds and libraries
    (an operator's output may replace none of them, e.g. a CSV over the clip's video)."""
    paths = [bpy.data.filepath]
    for coll in (bpy.data.movieclips, bpy.data.images, bpy.data.sounds, bpy.data.libraries):
        for block in coll:
            path = getattr(block, "filepath", "")
            if path:
                paths.append(bpy.path.abspath(path, library=getattr(block, "library", None)))
    return [p for p in paths if p]


def check_operator_output(path: str, what: str = "file", suffixes=None) -> str:
    """``path`` checked with the command line's rules (:func:`solver.fileio.check_output_path`:
    not an input of the scene by any spelling or link, not a folder, not read-only, a folder that
    accepts a file) before any work."""
    from solver.fileio import check_output_path

    check_output_path(path, scene_inputs(), what, suffixes)
    return path


def output_path(op, context, chosen: str, name: str) -> str:
    """Where an operator writes its file: its own file path, else the scene's, else beside the
    saved .blend — decided (and checked: writable, replacing none of the scene's files) before any
    work starts."""
    path = abspath(op.filepath) or abspath(chosen) or default_path(context, name)
    folder = Path(path).resolve().parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise FacecapError(f"{folder}: the folder does not exist or is not writable: choose another file")
    return check_operator_output(path)


def invoke_with_file_browser(op, context, chosen: str, name: str) -> set:
    """``invoke`` of an operator (an ``ExportHelper``) that writes a file: ask where, in the file
    browser offering ``name``, when it has nowhere to go yet (no path chosen and an unsaved .blend),
    else run at once."""
    from bpy_extras.io_utils import ExportHelper

    if abspath(op.filepath) or abspath(chosen) or bpy.data.filepath:
        return op.execute(context)
    op.filepath = name
    return ExportHelper.invoke(op, context, None)


# ======================================================================== step jobs
class StepJob:
    """A step generator plus what to do with its result; shared by execute and modal."""

    def __init__(self, gen, finish, label: str) -> None:
        self.gen, self._finish, self.label = gen, finish, label
        self.done, self.result, self.progress = False, None, Progress(0, 0)

    def advance(self, budget_s: float = 0.05) -> bool:
        """Run steps for about ``budget_s`` seconds; True when the generator has finished."""
        t_end = time.perf_counter() + budget_s
        while not self.done:
            try:
                self.progress = next(self.gen)
            except StopIteration as stop:
                self.done, self.result = True, stop.value
            if time.perf_counter() >= t_end:
                break
        return self.done

    def run(self):
        while not self.advance(1e9):
            pass
        return self.finish()

    def finish(self):
        return self._finish(self.result)

    def cancel(self) -> None:
        """Stop the generator; nothing has been written to Blender yet."""
        self.gen.close()
        self.done = True


class StepOperator:
    """Mix-in: ``make_job(context) -> StepJob``; execute runs it, invoke steps it modally."""

    _timer = None
    _job: StepJob | None = None

    def make_job(self, context) -> StepJob:  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, context):
        try:
            job = self.make_job(context)
            job.run()
        except Exception as exc:          # noqa: BLE001 - reported, never raised at the user
            return fail(self, exc)
        finally:
            settings(context).running = False
        return {"FINISHED"}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._job = self.make_job(context)
        except Exception as exc:          # noqa: BLE001
            return fail(self, exc)
        s = settings(context)
        s.running, s.progress, s.status = True, 0.0, f"{self._job.label}… (Esc to cancel)"
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        s = settings(context)
        if event.type == "ESC":
            self._job.cancel()
            self._end(context)
            s.status = f"{self._job.label} cancelled: nothing was changed"
            self.report({"WARNING"}, s.status)
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            done = self._job.advance(0.1)
        except Exception as exc:          # noqa: BLE001
            self._end(context)
            s.status = ""
            return fail(self, exc)
        p = self._job.progress
        s.progress = p.fraction
        s.status = f"{self._job.label}: {p.done}/{p.total or '?'} {p.message} (Esc to cancel)"
        context.window_manager.progress_update(int(p.fraction * 1000))
        if context.workspace is not None:
            context.workspace.status_text_set(s.status)
        for area in context.screen.areas if context.screen else ():
            area.tag_redraw()
        if not done:
            return {"RUNNING_MODAL"}
        self._end(context)
        try:
            self._job.finish()
        except Exception as exc:          # noqa: BLE001
            return fail(self, exc)
        return {"FINISHED"}

    def _end(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        settings(context).running = False


# ======================================================================== readiness (poll)
# Each returns "" when the step's input is there, else what to do, naming real buttons. They run
# on every redraw, so they only look at cheap properties (never read the mesh or the video).
def why_no_clip(context) -> str:
    return "" if _chosen_clip(context) is not None else "Load a video first: FaceCap ▸ Video ▸ Load Video"


def rig_candidate(context):
    """The chosen Face Rig (whatever it is), else the active object if it is a rig: only a mesh
    with shape keys is taken unasked (not the default Cube)."""
    from .. import rig_io

    obj = settings(context).rig_object
    if obj is None and rig_io.shape_key_names(context.active_object):
        obj = context.active_object
    return obj


def why_no_rig(context) -> str:
    """"" when there is a face rig (a mesh with shape keys), else what to pick."""
    from .. import rig_io

    obj = rig_candidate(context)
    if obj is None:
        return "Pick the face rig first: FaceCap ▸ Rig ▸ Face Rig (a mesh with shape keys), or Import OBJ Set"
    if obj.type != "MESH":
        return (f"{obj.name} is not a mesh (its type: {obj.type.lower()}): pick the face rig (a mesh with "
                "shape keys) in FaceCap ▸ Rig ▸ Face Rig")
    if not rig_io.shape_key_names(obj):
        return (f"{obj.name} has no shape keys: pick the face rig (a mesh with expression shape keys) in "
                "FaceCap ▸ Rig ▸ Face Rig, or Import OBJ Set")
    return ""


def why_no_landmark_vertices(context) -> str:
    from .. import rig_io

    reason = why_no_rig(context)
    if reason:
        return reason
    obj = rig_candidate(context)
    lmv = rig_io.get_landmark_vertices(obj)
    if lmv is None or (lmv < 0).any():
        done = 0 if lmv is None else int((lmv >= 0).sum())
        return (f"{obj.name}: {done}/68 landmark vertices assigned: FaceCap ▸ Rig ▸ Load Landmark Vertices, "
                "or Assign Selected Vertex in Edit Mode")
    return ""


def why_busy(context) -> str:
    return "A FaceCap job is running (Esc cancels it)" if settings(context).running else ""


def poll_all(cls, context, *checks) -> bool:
    """``poll`` helper: True when every check returns ""; else the first reason is shown."""
    for check in checks:
        reason = check(context)
        if reason:
            cls.poll_message_set(reason)
            return False
    return True


def why_no_tracks(context) -> str:
    reason = why_no_clip(context)
    if reason:
        return reason
    movie = clip(context)
    if scene_io.landmark_tracks(movie) is None:
        return "The clip has no FaceCap landmark tracks: Detect Landmarks (or Load Landmark File) first"
    return ""


def why_no_calibration_clip(context) -> str:
    return "" if settings(context).calib_clip is not None else \
        "Choose the Checkerboard Clip first (FaceCap ▸ Camera)"


def why_no_prior_file(context) -> str:
    path = abspath(settings(context).prior_path)
    return "" if path and os.path.isfile(path) else "Choose or train a prior file first (FaceCap ▸ Prior)"


def why_no_prior_chosen(context) -> str:
    if settings(context).prior_path or bpy.data.texts.get(PACKED_PRIOR_TEXT) is not None:
        return ""
    return "No prior chosen: choose a prior file or Train Prior (FaceCap ▸ Prior)"


#: Name of the text datablock that keeps a packed prior inside the .blend.
PACKED_PRIOR_TEXT = "FaceCap Prior (packed)"


def make_active(obj, view_layer) -> None:
    """``obj`` the only selected object and the active one (when the view layer shows it)."""
    try:
        obj.select_set(True)        # (this also brings the view layer's lazy object list up to date)
    except RuntimeError:            # not in this view layer, e.g. in an excluded collection
        return
    for o in view_layer.objects:
        if o != obj:
            o.select_set(False)
    view_layer.objects.active = obj
