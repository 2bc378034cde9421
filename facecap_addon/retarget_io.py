"""Retargeting in Blender: a take onto other rigs through their mappings (the solver does the maths).

A rig's mapping rows (``obj.facecap.mapping``: shape key → solver name, plus a retarget rule per
row: sources, gain, offset, curve, combine, clamp) are a :class:`solver.retarget.mapping.Mapping` whose
targets are the rig's shape keys (:func:`mapping_from_object`); the clamp range is the shape key's
slider range. :func:`apply_mapping` writes a Mapping (a JSON file or a built-in preset) back onto
the rows. :func:`retarget_onto` compiles every target's mapping first (so one bad mapping changes
nothing), then writes one new Action per target (never over an existing one unless asked) with
:func:`.keyframes.bake_shape_keys`; the source is only read. No landmark vertices are needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from solver.errors import FacecapError
from solver.retarget.mapping import Mapping
from solver.names import map_shape_names
from solver.retarget.retargeter import Retargeter, RetargetReport

from . import keyframes, livelink_io, rig_io, scene_io
from .rig_io import RigError

CURVES = {"LINEAR": "linear", "EASE": "ease", "EASE_IN": "ease-in", "EASE_OUT": "ease-out"}
COMBINES = {"MEAN": "mean", "MAX": "max", "SUM": "sum"}
MAPPING_PROP = "facecap_mapping"             # on a retargeted Action: the mapping that made it
SLIDER_LIMIT = 10.0                          # Blender's bound on shape-key slider ranges


def _short(names, n: int = 6) -> str:
    return ", ".join(names[:n]) + (f" … ({len(names)} in all)" if len(names) > n else "")


def _num(x: float) -> float:
    """A float32 property value as the decimal the user typed (1.2, not 1.2000000476837158)."""
    return float(f"{x:.7g}")


def split_sources(text: str) -> list[str]:
    """Comma-separated source names (shape key names may contain spaces)."""
    return [s.strip() for s in text.split(",") if s.strip()]


def mapping_rows(obj) -> list:
    """The object's mapping rows, refreshed (automatic names) when they do not match its shape keys."""
    keys = rig_io.shape_key_names(obj)
    if not keys:
        raise RigError(f"{obj.name} has no shape keys: a retarget target needs shape keys")
    if {m.key_name for m in obj.facecap.mapping} != set(keys):
        scene_io.refresh_mapping(obj)
    return list(obj.facecap.mapping)


def row_rule(row, kb) -> dict:
    """One mapping row (and its shape key's slider range) as a :class:`solver.retarget.mapping.Rule` dict."""
    rule: dict = {}
    sources = split_sources(row.sources)
    solver = row.solver_name.strip() or row.key_name
    if sources:
        rule["sources"] = sources
    elif solver != row.key_name:
        rule["sources"] = [solver]
    if row.gain != 1.0:
        rule["gain"] = _num(row.gain)
    if row.offset != 0.0:
        rule["offset"] = _num(row.offset)
    curve = _num(row.power) if row.curve == "POWER" else CURVES[row.curve]
    if curve != "linear":
        rule["curve"] = curve
    if row.combine != "MEAN":
        rule["combine"] = COMBINES[row.combine]
    rule["range"] = [_num(kb.slider_min), _num(kb.slider_max)] if row.clamp else None
    return rule


def mapping_from_object(obj, name: str | None = None) -> Mapping:
    """The rig's retarget mapping: targets = its included shape keys, one rule per row."""
    rows = [m for m in mapping_rows(obj) if m.include]
    if not rows:
        raise RigError(f"{obj.name}: every shape key is switched off in its mapping (FaceCap ▸ Rig)")
    kbs = obj.data.shape_keys.key_blocks
    return Mapping(targets=[m.key_name for m in rows],
                   rules={m.key_name: row_rule(m, kbs[m.key_name]) for m in rows},
                   name=name or obj.name)


def _match_targets(mapping: Mapping, keys: list[str]) -> dict[str, str]:
    """Shape key → the mapping target that describes it: the same name, else the same shape by
    :func:`solver.names.shape_key` (``eyeBlinkLeft`` describes ``eyeBlink_L``)."""
    if mapping.targets is None:
        return {k: k for k in keys}
    exact = set(mapping.targets)
    by_name = map_shape_names(mapping.targets, keys).matrix
    out = {}
    for i, k in enumerate(keys):
        if k in exact:
            out[k] = k
        elif (hits := np.flatnonzero(by_name[i])).size:
            out[k] = mapping.targets[hits[0]]
    return out


def _set_slider_range(kb, lo: float, hi: float) -> None:
    if not (-SLIDER_LIMIT <= lo < hi <= SLIDER_LIMIT):
        raise FacecapError(f"shape key {kb.name!r}: range [{lo:g}, {hi:g}] is outside Blender's slider "
                           f"limits [-{SLIDER_LIMIT:g}, {SLIDER_LIMIT:g}]")
    kb.slider_min = min(lo, kb.slider_min)   # widen first so min < max holds at every step
    kb.slider_max = hi
    kb.slider_min = lo


def apply_mapping(obj, mapping: Mapping, only_listed: bool = False) -> tuple[list[str], list[str]]:
    """Write ``mapping``'s rules onto the object's rows; returns ``(matched keys, unmatched keys)``.

    A rule's explicit ``range`` becomes the shape key's slider range (a preset's implicit [0, 1]
    leaves the sliders alone). ``only_listed``: rows the mapping does not list are switched off and
    the listed ones on (the mapping decides which keys are retargeted).
    """
    rows = mapping_rows(obj)
    kbs = obj.data.shape_keys.key_blocks
    match = _match_targets(mapping, [m.key_name for m in rows])
    for row in rows:
        target = match.get(row.key_name)
        if target is None:
            if only_listed:
                row.include = False
            continue
        rule = mapping.rule(target)
        explicit = {**mapping.defaults, **mapping.rules.get(target, {})}
        solver = row.solver_name.strip() or row.key_name
        row.sources = "" if rule.sources in (None, (solver,)) else ", ".join(rule.sources)
        row.gain, row.offset = rule.gain, rule.offset
        row.combine = rule.combine.upper()
        if isinstance(rule.curve, str):
            row.curve = {v: k for k, v in CURVES.items()}[rule.curve]
        else:
            row.curve, row.power = "POWER", rule.curve
        row.clamp = rule.range is not None
        if rule.range is not None and "range" in explicit:
            _set_slider_range(kbs[row.key_name], *rule.range)
        if only_listed:
            row.include = True
    matched = [m.key_name for m in rows if m.key_name in match]
    return matched, [m.key_name for m in rows if m.key_name not in match]


# ----------------------------------------------------------------------------- retarget
@dataclass
class RetargetOutcome:
    """One target of :func:`retarget_onto`: its new Action and what drove what."""

    obj: bpy.types.Object
    action: bpy.types.Action
    keyed: list[str]
    report: RetargetReport

    def summary(self) -> str:
        r = self.report
        n = len(r.drivers)
        text = f"{self.obj.name} ← '{self.action.name}': {n - len(r.undriven_targets)}/{n} shape keys driven"
        if r.undriven_targets:
            text += f"; nothing drives {_short(r.undriven_targets)}"
        missing = sorted({s for names in r.missing_sources.values() for s in names})
        if missing:
            text += f"; sources not in the take: {_short(missing)}"
        return text


def compile_target(take, obj) -> tuple[Retargeter, Mapping]:
    """The target's mapping compiled for the take's channel names (raises when nothing matches)."""
    mapping = mapping_from_object(obj)
    try:
        return Retargeter(mapping, take.names), mapping
    except FacecapError as exc:
        raise FacecapError(f"{obj.name}: {exc}") from None


def retarget_onto(take, objs, action_name: str | None = None, replace: bool = False,
                  interpolation: str = "LINEAR") -> list[RetargetOutcome]:
    """Retarget a :class:`.livelink_io.KeyedTake` onto each mesh in ``objs`` (new Action each).

    Keys sit on the take's frames; the take's head/eye channels and timing are copied, so a target's
    Action exports as the same Live Link Face take (:func:`.livelink_io.export_livelink_csv`).
    Shape keys nothing drives are not keyed unless their rule holds them away from 0 (an offset);
    they are listed in each outcome's report and in ``obj.facecap.retarget_report``.
    ``action_name`` may contain ``{take}`` and ``{target}`` (default ``{take}_{target}``).
    """
    plans = [(obj, *compile_target(take, obj)) for obj in objs]   # every target checked first
    out = []
    for obj, compiled, mapping in plans:
        values = compiled.apply(take.weights)
        undriven = set(compiled.report.undriven_targets)
        cols = [i for i, t in enumerate(compiled.target_names)
                if t not in undriven or np.nanmax(np.abs(values[:, i]), initial=0.0) > 0]
        names = [compiled.target_names[i] for i in cols]
        name = (action_name or "{take}_{target}").format(take=take.label, target=obj.name)
        action = keyframes.bake_shape_keys(obj.data.shape_keys, names, values[:, cols], take.frames, name,
                                           replace=replace, interpolation=interpolation,
                                           channels=take.channels)
        livelink_io.tag_action(action, take)
        action[MAPPING_PROP] = mapping.name
        outcome = RetargetOutcome(obj, action, names, compiled.report)
        obj.facecap.retarget_report = outcome.summary()
        out.append(outcome)
    return out
