"""Drive any rig: the solved weights as ARKit-named custom properties of a control object.

A solve can also key its weights on an Empty, "FaceCap Controls", as custom properties named by
ARKit (``controls["jawOpen"]``; a rig's own names are mapped through :mod:`solver.names`, so an
ICT ``eyeBlink_L`` becomes ``eyeBlinkLeft``; shapes with no ARKit match keep their own name) plus
the head pose as Live Link Face's ``HeadYaw/HeadPitch/HeadRoll``. Anything that drivers can
drive reads them: bones of a Rigify or Faceit face, other meshes' shape keys, materials.
:func:`add_drivers_by_name` adds such a driver on every shape key of another mesh whose name
maps to a control property (one click in the Solve panel: *Add Drivers by Name*).

The drivers are of type Averaged Value with one variable, not Python expressions, so they run
with Blender's "Auto Run Python Scripts" off.
"""

from __future__ import annotations

from typing import Sequence

import bpy
import numpy as np

from solver.names import ARKIT_NAMES, map_shape_names, shape_key

from . import compat, keyframes

CONTROLS_NAME = "FaceCap Controls"
CONTROLS_GROUP = "FaceCap Controls"


def control_names(names: Sequence[str]) -> tuple[list[str], np.ndarray]:
    """``(property names, matrix)``: each solver shape name mapped to ARKit (several rig shapes
    onto one ARKit channel are averaged), unmapped names kept as they are; ``props = W @ matrix.T``.

    >>> control_names(["eyeBlink_L", "eyeBlink_R", "myCustom"])[0]
    ['eyeBlinkLeft', 'eyeBlinkRight', 'myCustom']
    """
    names = list(names)
    mapping = map_shape_names(names, ARKIT_NAMES)
    # ARKit channels each driven by exactly the rig shapes that reduce to the same key: a mean
    # over them (map_shape_names' single-target rows are already means).
    rows = [(ARKIT_NAMES[i], mapping.matrix[i]) for i in range(len(ARKIT_NAMES)) if mapping.matrix[i].any()]
    extra = [n for n in names if n in mapping.unmapped_sources]
    out_names = [n for n, _ in rows] + extra
    matrix = np.zeros((len(out_names), len(names)))
    for k, (_n, row) in enumerate(rows):
        matrix[k] = row
    for k, n in enumerate(extra, start=len(rows)):
        matrix[k, names.index(n)] = 1.0
    return out_names, matrix


def controls_object(scene: bpy.types.Scene, name: str = CONTROLS_NAME) -> bpy.types.Object:
    """The control Empty called ``name`` (made and linked to the scene when missing)."""
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != "EMPTY":
        obj = bpy.data.objects.new(name, None)
        obj.empty_display_type = "SPHERE"
        obj.empty_display_size = 0.05
    if scene.objects.get(obj.name) is None:
        scene.collection.objects.link(obj)
    return obj


def bake_controls(scene, names: Sequence[str], weights, frames, action_name: str, channels: dict | None = None,
                  replace: bool = False, interpolation: str = "LINEAR", tolerance: float = 0.0,
                  object_name: str = CONTROLS_NAME) -> tuple[bpy.types.Object, bpy.types.Action]:
    """Key the weights (T, N) of solver ``names`` as control properties at scene ``frames`` into a
    new Action ``action_name`` on the control object; ``channels`` (head angles) too."""
    from .livelink_io import SOLVED_TAG

    obj = controls_object(scene, object_name)
    props, matrix = control_names(names)
    from .livelink_io import map_weights

    values = map_weights(np.asarray(weights, dtype=np.float64), matrix)
    for name in props:
        if name not in obj.keys():
            obj[name] = 0.0
        ui = obj.id_properties_ui(name)
        ui.update(min=0.0, max=1.0, soft_min=0.0, soft_max=1.0,
                  description=f"Solved weight of {name} (FaceCap); drivers read it")
    action = keyframes.new_action(action_name, replace=replace)
    container, slot = compat.fcurve_container(action, "OBJECT", action_name)
    keyframes.write_columns(container, obj, props, values, frames, channels, interpolation,
                            tolerance=tolerance, shape_keys=False)
    action[SOLVED_TAG] = True             # prior training from Actions skips it
    keyframes.assign_action(obj, action, slot)
    return obj, action


def _control_lookup(controls: bpy.types.Object) -> dict[tuple[str, str], str]:
    """``{(base, side): property}`` of the control object's numeric custom properties."""
    out = {}
    for name in controls.keys():
        if isinstance(controls[name], (int, float)):
            out.setdefault(shape_key(name), name)
    return out


def property_for_shape_key(name: str, lookup: dict) -> str | None:
    """The control property a shape key called ``name`` follows: the same ARKit channel, or for a
    split shape (``browInnerUp_L``) the single-sided channel (``browInnerUp``)."""
    base, side = shape_key(name)
    return lookup.get((base, side)) or (lookup.get((base, "")) if side else None)


def add_drivers_by_name(target: bpy.types.Object, controls: bpy.types.Object,
                        replace: bool = True) -> tuple[list[str], list[str]]:
    """A driver on every shape key of ``target`` whose name maps to a property of ``controls``.

    Returns ``(driven shape keys, shape keys left alone)``. A shape key that already has a driver
    is left alone unless ``replace``; the Basis (reference key) is never driven.
    """
    key = target.data.shape_keys if target.type == "MESH" and target.data.shape_keys else None
    if key is None:
        return [], []
    lookup = _control_lookup(controls)
    driven, skipped = [], []
    existing = {d.data_path for d in key.animation_data.drivers} if key.animation_data else set()
    for kb in key.key_blocks:
        if kb == key.reference_key:
            continue
        prop = property_for_shape_key(kb.name, lookup)
        path = keyframes.shape_key_path(kb.name)
        if prop is None or (path in existing and not replace):
            skipped.append(kb.name)
            continue
        if path in existing:
            kb.driver_remove("value")
        fc = kb.driver_add("value")
        for mod in list(fc.modifiers):       # Blender adds an identity Generator: not needed
            fc.modifiers.remove(mod)
        drv = fc.driver
        drv.type = "AVERAGE"
        var = drv.variables[0] if len(drv.variables) else drv.variables.new()
        var.name = "weight"
        var.type = "SINGLE_PROP"
        var.targets[0].id_type = "OBJECT"
        var.targets[0].id = controls
        var.targets[0].data_path = keyframes.property_path(prop)
        driven.append(kb.name)
    return driven, skipped
