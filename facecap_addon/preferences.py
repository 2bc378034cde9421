"""The add-on's preferences (Edit ▸ Preferences ▸ Add-ons ▸ FaceCap): each dependency's status
(found, version, licence, what to do when missing) and the dlib 68-point model file a user has
(the dlib source's model is licensed for non-commercial use only, so it is an explicit choice)."""

from __future__ import annotations

import os

import bpy
from bpy.props import StringProperty

from .compat import path_options
from .registration import classes_factory
from solver.dependencies import dependency_report
from solver.landmarks.detectors import DLIB_MODEL_ENV

ADDON_ID = __package__          # "facecap_addon" in a checkout, "bl_ext.<repo>.facecap" when installed


def _apply_dlib_model(self=None, _context=None) -> None:
    """Hand the chosen model file to the solver (it reads $FACECAP_DLIB_MODEL)."""
    prefs = self if self is not None else addon_preferences()
    path = bpy.path.abspath(prefs.dlib_model) if prefs is not None and prefs.dlib_model else ""
    if path:
        os.environ[DLIB_MODEL_ENV] = path
    else:
        os.environ.pop(DLIB_MODEL_ENV, None)


class FACECAP_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    dlib_model: StringProperty(
        name="dlib 68-Point Model", subtype="FILE_PATH", options=path_options(), update=_apply_dlib_model,
        description="Your shape_predictor_68_face_landmarks.dat for the dlib landmark source (trained on "
                    "iBUG 300-W: licensed for NON-COMMERCIAL use only); empty: the bundled one, if any")

    def draw(self, context):
        layout = self.layout
        layout.label(text="Landmark sources: MediaPipe (default, Apache-2.0) needs nothing more; dlib "
                          "needs its 68-point model (non-commercial licence).")
        layout.prop(self, "dlib_model")
        box = layout.box()
        for dep in dependency_report():
            row = box.row()
            row.label(text=dep.name, icon="CHECKMARK" if dep.found else "ERROR")
            row.label(text=(dep.version[-48:] if dep.found else "missing"))
            row.label(text=dep.licence)
            if not dep.found:
                sub = box.row()
                sub.alert = True
                sub.label(text=f"    {dep.purpose}: {dep.fix}")


def addon_preferences():
    """The add-on's preferences, or None when it was registered without Blender's add-on system
    (tests and the batch register the package directly)."""
    addon = bpy.context.preferences.addons.get(ADDON_ID) if bpy.context.preferences else None
    return addon.preferences if addon is not None else None


CLASSES = (FACECAP_AP_preferences,)


_register_classes, unregister = classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    _apply_dlib_model()
