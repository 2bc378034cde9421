"""Every Blender-version difference facecap depends on, in one place (4.2 LTS … 5.x).

Each function takes the Blender version as a tuple (default: the running Blender's,
``bpy.app.version``) so that both sides of every branch can be tested on any one Blender.

* Animation: 4.4 introduced *layered* Actions (Action → slots; layers → strips → channelbags →
  F-curves) and 5.0 removed the legacy ``Action.fcurves``. On 4.2–4.3 only the legacy path exists.
  Channelbag ``fcurves.new`` takes ``data_path`` and ``index`` only on 4.4–4.5 (``group_name`` came
  in 5.0), so F-curves are put into groups through ``channelbag.groups`` on every layered version.
* Copying an F-curve inside a channelbag (``fcurves.new_from_fcurve``) exists from 5.0 on; it lets a
  bake of many channels on the same frames copy one finished curve instead of adding and typing
  every key again (:func:`copy_fcurve`; ``benchmarks/bench_retarget_blender.py``).
* Which data-block type an Action animates: ``ActionSlot.target_id_type`` on layered versions,
  ``Action.id_root`` on legacy ones (:func:`action_id_types`).
* Mesh polygons: ``MeshPolygon.loop_total`` is derived from ``loop_start`` and read-only.
* File-path properties: from 4.5 on a ``FILE_PATH``/``DIR_PATH`` string property must say it takes
  blend-relative ``//`` paths (``options={'PATH_SUPPORTS_BLEND_RELATIVE'}``), else Blender warns
  and shows the path as invalid; 4.2–4.4 have no such option (every path property takes them).
* GPU: the ``POINT_UNIFORM_COLOR`` shader (with a ``size`` uniform) exists from 4.3 on; 4.2 draws
  points with ``UNIFORM_COLOR`` and the GL point size.
"""

from __future__ import annotations

from typing import Iterator

#: First Blender with layered Actions (slots, channelbags).
LAYERED_ACTIONS = (4, 4, 0)
#: First Blender whose channelbags can copy an F-curve (``fcurves.new_from_fcurve``).
COPY_FCURVE = (5, 0, 0)
#: First Blender with the point shader that takes a size uniform.
POINT_SHADER = (4, 3, 0)
#: First Blender whose path properties must opt in to blend-relative ``//`` paths.
BLEND_RELATIVE_OPTION = (4, 5, 0)


def running_version() -> tuple[int, int, int]:
    import bpy

    return tuple(bpy.app.version)


def _v(version) -> tuple[int, ...]:
    return tuple(version) if version is not None else running_version()


def layered_actions(version=None) -> bool:
    """True where Actions are layered (slots, channelbags): Blender 4.4 and newer."""
    return _v(version) >= LAYERED_ACTIONS


def fcurve_container(action, id_type: str, slot_name: str, version=None):
    """``(container with .fcurves, slot or None)`` for writing F-curves into a new ``action``.

    Layered: a slot for ``id_type`` named ``slot_name`` plus layer → keyframe strip → channelbag.
    Legacy: the action itself (``Action.fcurves``), no slot.
    """
    if not layered_actions(version):
        return action, None
    slot = action.slots.new(id_type=id_type, name=slot_name or action.name)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True), slot


def new_fcurve(container, data_path: str, index: int = 0, group: str = "", version=None):
    """A new F-curve in ``container`` (from :func:`fcurve_container`), in the F-curve group ``group``."""
    if not layered_actions(version):
        return container.fcurves.new(data_path, index=index, action_group=group)
    fc = container.fcurves.new(data_path, index=index)
    if group:
        fc.group = container.groups.get(group) or container.groups.new(group)
    return fc


def copy_fcurve(container, source, data_path: str, group: str = "", version=None):
    """A copy of F-curve ``source`` (keys, interpolation, handles) under ``data_path`` in ``container``,
    or ``None`` where Blender cannot copy one (before 5.0, and on legacy Actions): then write the
    curve with :func:`new_fcurve`."""
    if _v(version) < COPY_FCURVE or not layered_actions(version):
        return None
    fc = container.fcurves.new_from_fcurve(source, data_path=data_path)
    if group:
        fc.group = container.groups.get(group) or container.groups.new(group)
    return fc


def action_id_types(action, version=None) -> set[str]:
    """The data-block types (``"KEY"``, ``"OBJECT"``, …) ``action`` animates (empty when unknown)."""
    if layered_actions(version):
        return {slot.target_id_type for slot in action.slots if slot.target_id_type != "UNSPECIFIED"}
    root = getattr(action, "id_root", "")
    return {root} if root else set()


def iter_fcurves(action, id_data=None, version=None) -> Iterator:
    """Every F-curve of ``action`` (on layered versions restricted to ``id_data``'s assigned slot
    when given)."""
    if not layered_actions(version):
        yield from action.fcurves
        return
    slots = list(action.slots)
    ad = getattr(id_data, "animation_data", None) if id_data is not None else None
    if ad and ad.action == action and ad.action_slot is not None:
        slots = [ad.action_slot]
    for layer in action.layers:
        for strip in layer.strips:
            for slot in slots:
                cb = strip.channelbag(slot)
                if cb is not None:
                    yield from cb.fcurves


def assign_slot(anim_data, slot, version=None) -> None:
    """Select the Action slot ``slot`` on ``anim_data`` (layered versions; nothing on legacy ones)."""
    if slot is not None and layered_actions(version):
        anim_data.action_slot = slot


def point_shader(version=None) -> tuple[str, bool]:
    """``(builtin shader name, whether it takes a 'size' uniform)`` for drawing points."""
    if _v(version) >= POINT_SHADER:
        return "POINT_UNIFORM_COLOR", True
    return "UNIFORM_COLOR", False


def path_options(options=(), version=None) -> set[str]:
    """``options`` of a ``FILE_PATH``/``DIR_PATH`` StringProperty that takes blend-relative ``//``
    paths on every version (FaceCap stores paths relative to the saved .blend; they are resolved
    with ``bpy.path.abspath`` where they are used)."""
    out = set(options)
    if _v(version) >= BLEND_RELATIVE_OPTION:
        out.add("PATH_SUPPORTS_BLEND_RELATIVE")
    return out
