"""FaceCap: markerless face capture from a video onto a shape-key rig (Blender 4.2 LTS … 5.x).

The add-on is a thin layer over the ``solver`` package: it converts Blender data (shape keys,
Movie Clip tracks, scene frame rate) to arrays, calls the solver and writes keyframes back.

Modules: ``operators/`` (one module per workflow stage, as the panels: video, rig, landmarks,
camera, prior, solve, livelink, retarget; all ``facecap.*``), ``panels`` (+ ``panels_retarget``),
``properties`` (``scene.facecap``, ``object.facecap``; the capture options come from
``solver.options``), ``settings`` (properties → ``solver.settings.CaptureSettings``), ``rig_io``
(meshes ↔ ``solver.rig.Rig``), ``scene_io`` (clips, tracks, cameras, shape mapping), ``bake`` and
``keyframes`` (results → Actions), ``livelink_io`` (Live Link Face CSV ↔ Actions, Actions → takes),
``retarget_io`` (mapping rows ↔ ``solver.retarget.mapping.Mapping``, takes onto other rigs through
``solver.retarget.retargeter``), ``compat`` (every Blender-version difference), ``overlay``. Every take is solved by ``solver.session.CaptureSession``.
Headless batch: ``facecap_addon/batch.py`` (see its docstring).
"""

# Installed extension: the solver is vendored as _vendor/solver beside this file
# (tools/PACKAGING_NOTES.md). Only _vendor goes on sys.path, so `import solver` finds that copy and
# nothing else of this folder becomes a top-level module (`import settings` stays an ImportError in
# every other script). In a development checkout there is no _vendor: the repo's solver/ is used.
import os as _os
import sys as _sys

_VENDOR = _os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "_vendor")
if _os.path.isdir(_os.path.join(_VENDOR, "solver")) and _VENDOR not in _sys.path:
    _sys.path.insert(0, _VENDOR)

# Harmless for extensions (the manifest wins); lets the folder also install as a legacy add-on.
bl_info = {
    "name": "FaceCap",
    "author": "facecap contributors",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D View ▸ Sidebar ▸ FaceCap; Movie Clip Editor ▸ Sidebar ▸ FaceCap",
    "description": "Markerless face capture from video onto shape-key rigs",
    "category": "Animation",
}

_MODULES = ("preferences", "properties", "operators", "panels", "overlay")


def _modules():
    import importlib

    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


_registered = False


def _unregister_at_exit() -> None:
    # bpy as a Python module dies at interpreter exit while Operator or Panel classes are still
    # registered (4.2: segfault, 4.5: hang): exit-time C++ destructors call into a finalised
    # Python. In Blender itself add-ons are unregistered before Python ends: nothing left to do.
    if _registered:
        unregister()


def register() -> None:
    global _registered
    import atexit

    for mod in _modules():
        mod.register()
    _registered = True
    atexit.register(_unregister_at_exit)


def unregister() -> None:
    """Remove everything :func:`register` added; safe to call again (Blender's exit disables the
    add-on after the atexit handler above has already unregistered it) or after a partial register."""
    global _registered
    import atexit

    atexit.unregister(_unregister_at_exit)
    for mod in reversed(_modules()):
        mod.unregister()          # each module's unregister skips what is already removed
    _registered = False
