"""Scene properties → :class:`solver.settings.CaptureSettings`, through the one option table
(:data:`solver.options.OPTIONS`): every option is a property of ``scene.facecap`` with the
field's name (made by :mod:`.properties`), read back here."""

from __future__ import annotations

import numpy as np

from solver.options import OPTIONS, check_settings, field_type
from solver.settings import CaptureSettings


def _from_float32(value: float) -> float:
    """The decimal a Blender float (single precision) property was set to: 0.05 comes back from
    Blender as 0.0500000007…; its shortest float32 repr gives the user's 0.05, so a panel setting
    solves exactly as the same value typed on the command line."""
    return float(str(np.float32(value)))


def capture_settings(props, fps: float | None = None) -> CaptureSettings:
    """The capture settings the scene's FaceCap properties describe (``fps``: the take's rate)."""
    values = {}
    for opt in OPTIONS:
        value = getattr(props, opt.field)
        if opt.none_value is not None and value == opt.none_value:
            value = None
        elif field_type(opt.field) is float:
            value = _from_float32(value)
        values[opt.field] = value
    if fps:
        values["fps"] = float(fps)
    return check_settings(CaptureSettings(**values))   # the same ranges as the command line
