"""Shape mappings for retargeting: which source channels drive each target shape, and how.

A :class:`Mapping` describes one *target* rig: its shape names (``targets``, optional: they can be
given when the mapping is applied) and, per target shape, a rule

* ``sources`` — source channel names (any naming scheme; default: the target's own name),
  matched with :func:`solver.names.shape_key`, so ``eyeBlink_L``, ``eyeBlinkLeft`` and
  ``EyeBlinkLeft`` are the same channel, a single source drives both halves of a split target
  (ARKit ``browInnerUp`` → ICT ``browInnerUp_L`` and ``_R``) and a split source pair drives a single
  target (ICT ``cheekPuff_L/_R`` → ARKit ``cheekPuff``);
* ``combine`` — how the channels found for one target are merged: ``mean`` (default), ``max``, ``sum``;
* ``curve`` — response shaping of the merged value: ``linear`` (default), ``ease`` (smoothstep
  3x²−2x³), ``ease-in`` (x²), ``ease-out`` (1−(1−x)²) or a number p > 0 (xᵖ); curves other than
  linear are defined on 0..1 and clip their input there first;
* ``gain``, ``offset`` and ``range`` (the target's slider range, default [0, 1]; ``null`` = no clamp):
  ``value = clip(gain · curve(x) + offset, *range)``.

``defaults`` holds the rule fields shared by every target; ``rules`` overrides them per target.
The JSON form (``Mapping.save``/``Mapping.load``) is versioned::

    {"format": "facecap-shape-mapping", "version": 1, "name": "toon",
     "targets": ["BrowsUp", "jawOpen"],
     "defaults": {"range": [0, 1]},
     "rules": {"BrowsUp": {"sources": ["browInnerUp", "browOuterUpLeft"], "combine": "max"},
               "jawOpen": {"gain": 1.2, "curve": "ease"}}}

Built-in presets (``solver/data/mapping_*.json``, :func:`load_mapping` by name): ``arkit52`` (ARKit's
52 camelCase names), ``livelinkface`` (the Live Link Face app's 52 PascalCase columns, in its
order) and ``ict-facekit`` (ICT-FaceKit's 53 shapes: ``_L/_R``, split ``browInnerUp``/``cheekPuff``,
no ``tongueOut``).

>>> m = Mapping(targets=["jawOpen", "Smile"], rules={"Smile": {"sources": ["mouthSmileLeft",
...     "mouthSmileRight"], "gain": 2.0}})
>>> r = m.rule("Smile"); (r.sources, r.gain, r.range, r.combine)
(('mouthSmileLeft', 'mouthSmileRight'), 2.0, (0.0, 1.0), 'mean')
>>> Mapping.from_dict(m.to_dict()) == m
True
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_json

MAPPING_FORMAT = "facecap-shape-mapping"
MAPPING_VERSION = 1
CURVES = ("linear", "ease", "ease-in", "ease-out")
COMBINE_MODES = ("mean", "max", "sum")
DATA_DIR = Path(__file__).resolve().parent.parent / "data"
PRESETS = {"arkit52": "mapping_arkit52.json", "livelinkface": "mapping_livelinkface.json",
           "ict-facekit": "mapping_ict_facekit.json"}
PRESET_ALIASES = {"arkit": "arkit52", "llf": "livelinkface", "live-link-face": "livelinkface",
                  "ict": "ict-facekit", "ict_facekit": "ict-facekit"}
_TOP_KEYS = ("format", "version", "name", "description", "targets", "defaults", "rules")
_RULE_DEFAULTS = {"sources": None, "gain": 1.0, "offset": 0.0, "range": (0.0, 1.0),
                  "curve": "linear", "combine": "mean"}


class MappingError(InputFileError):
    """A shape mapping (JSON file or in-memory) is malformed or names unknown shapes."""


@dataclass(frozen=True)
class Rule:
    """The resolved rule of one target shape (see the module docstring for each field)."""

    sources: tuple[str, ...] | None = None
    gain: float = 1.0
    offset: float = 0.0
    range: tuple[float, float] | None = (0.0, 1.0)
    curve: str | float = "linear"
    combine: str = "mean"


def _unknown(kind: str, bad, known, where: str) -> MappingError:
    hints = [f"{b!r} (did you mean {', '.join(map(repr, close))}?)" if (close := difflib.get_close_matches(
        b, list(known), n=2)) else repr(b) for b in bad]
    return MappingError(f"{where}unknown {kind} {', '.join(hints)}; known: {', '.join(map(str, known))}")


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MappingError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _check_rule(fields: dict, where: str, allow_sources: bool = True) -> dict:
    """Validate a (partial) rule dict; returns it normalised (floats, tuples)."""
    if not isinstance(fields, dict):
        raise MappingError(f"{where}: expected an object of rule fields, got {type(fields).__name__}")
    keys = [k for k in _RULE_DEFAULTS if allow_sources or k != "sources"]
    if bad := [k for k in fields if k not in keys]:
        raise _unknown("rule field", bad, keys, f"{where}: ")
    out = {}
    for key, value in fields.items():
        at = f"{where}.{key}"
        if key == "sources":
            if value is not None and (not isinstance(value, (list, tuple)) or not value
                                      or not all(isinstance(s, str) and s.strip() for s in value)):
                raise MappingError(f"{at}: expected a non-empty list of source shape names, got {value!r}")
            out[key] = None if value is None else tuple(s.strip() for s in value)
        elif key in ("gain", "offset"):
            out[key] = _number(value, at)
        elif key == "range":
            if value is not None:
                if not isinstance(value, (list, tuple)) or len(value) != 2:
                    raise MappingError(f"{at}: expected [min, max] or null, got {value!r}")
                lo, hi = _number(value[0], at), _number(value[1], at)
                if not lo < hi:
                    raise MappingError(f"{at}: min {lo:g} must be below max {hi:g}")
                value = (lo, hi)
            out[key] = value
        elif key == "curve":
            if isinstance(value, str):
                if value not in CURVES:
                    raise _unknown("curve", [value], [*CURVES, "<power p > 0>"], f"{at}: ")
            elif _number(value, at) <= 0:
                raise MappingError(f"{at}: a power curve needs p > 0, got {value!r}")
            else:
                value = float(value)
            out[key] = value
        elif key == "combine":
            if value not in COMBINE_MODES:
                raise _unknown("combine mode", [value], COMBINE_MODES, f"{at}: ")
            out[key] = value
    return out


def _check_targets(targets, where: str) -> list[str] | None:
    if targets is None:
        return None
    if not isinstance(targets, (list, tuple)) or not all(isinstance(t, str) and t.strip() for t in targets):
        raise MappingError(f"{where}targets: expected a list of shape names")
    targets = [t.strip() for t in targets]
    if dupes := sorted({t for t in targets if targets.count(t) > 1}):
        raise MappingError(f"{where}targets: {', '.join(dupes)} listed more than once")
    if not targets:
        raise MappingError(f"{where}targets: the list is empty")
    return targets


@dataclass
class Mapping:
    """One target rig's shape mapping: ``targets`` (or ``None``), shared ``defaults`` and per-target
    ``rules`` (partial rule dicts). Validated on construction; raises :class:`MappingError`."""

    targets: list[str] | None = None
    rules: dict[str, dict] = field(default_factory=dict)
    defaults: dict = field(default_factory=dict)
    name: str = "custom"
    description: str = ""

    def __post_init__(self) -> None:
        where = f"mapping {self.name!r}: "
        self.targets = _check_targets(self.targets, where)
        self.defaults = _check_rule(dict(self.defaults), f"{where}defaults", allow_sources=False)
        if not isinstance(self.rules, dict):
            raise MappingError(f"{where}rules: expected an object (target name → rule)")
        self.rules = {str(t): _check_rule(dict(r), f"{where}rules.{t}") for t, r in self.rules.items()}
        if self.targets is not None and (bad := [t for t in self.rules if t not in self.targets]):
            raise _unknown("target shape(s) in rules", bad, self.targets, where)

    def rule(self, target: str) -> Rule:
        """The resolved rule of ``target``: built-in defaults < ``defaults`` < ``rules[target]``."""
        return Rule(**{**_RULE_DEFAULTS, **self.defaults, **self.rules.get(target, {})})

    def with_targets(self, targets) -> "Mapping":
        """A copy for another list of target shapes (rules must name only those)."""
        return Mapping(list(targets), copy.deepcopy(self.rules), dict(self.defaults), self.name, self.description)

    def set_rule(self, target: str, **fields) -> "Mapping":
        """Override rule fields of ``target`` (validated); returns ``self``."""
        if self.targets is not None and target not in self.targets:
            raise _unknown("target shape", [target], self.targets, f"mapping {self.name!r}: ")
        self.rules[target] = {**self.rules.get(target, {}),
                              **_check_rule(fields, f"mapping {self.name!r}: rules.{target}")}
        return self

    # ---- JSON ---------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        def plain(rule: dict) -> dict:
            return {k: list(v) if isinstance(v, tuple) else v for k, v in rule.items()}
        out = {"format": MAPPING_FORMAT, "version": MAPPING_VERSION, "name": self.name}
        if self.description:
            out["description"] = self.description
        out["targets"] = self.targets
        out["defaults"] = plain(self.defaults)
        out["rules"] = {t: plain(r) for t, r in self.rules.items()}
        return out

    @classmethod
    def from_dict(cls, data, where: str = "") -> "Mapping":
        """Build from the JSON form; ``where`` (e.g. a file name) prefixes error messages."""
        where = f"{where}: " if where else ""
        if not isinstance(data, dict):
            raise MappingError(f"{where}a shape mapping must be a JSON object, got {type(data).__name__}")
        if data.get("format") != MAPPING_FORMAT:
            raise MappingError(f"{where}not a facecap shape mapping (needs \"format\": \"{MAPPING_FORMAT}\", "
                               f"got {data.get('format')!r}); start from a preset in solver/data/mapping_*.json")
        version = data.get("version")
        if isinstance(version, bool) or not isinstance(version, int):
            raise MappingError(f"{where}\"version\" must be an integer, got {version!r}")
        if version > MAPPING_VERSION:
            raise MappingError(f"{where}mapping version {version} was written by a newer facecap "
                               f"(this one reads version {MAPPING_VERSION}); update facecap")
        if version < 1:
            raise MappingError(f"{where}unknown mapping version {version}")
        if bad := [k for k in data if k not in _TOP_KEYS]:
            raise _unknown("key", bad, _TOP_KEYS, where)
        name = data.get("name", "custom")
        if not isinstance(name, str):
            raise MappingError(f"{where}\"name\" must be a string")
        try:
            return cls(targets=data.get("targets"), rules=data.get("rules") or {},
                       defaults=data.get("defaults") or {}, name=name,
                       description=str(data.get("description", "")))
        except MappingError as exc:
            raise MappingError(f"{where}{exc}") from None

    def save(self, path: str | os.PathLike) -> None:
        """Write the JSON form atomically."""
        from ..fileio import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Mapping":
        return cls.from_dict(read_input_json(path, "shape mapping JSON"), where=str(path))


def preset_names() -> list[str]:
    """Names of the built-in presets (aliases: arkit, llf, ict)."""
    return list(PRESETS)


def load_mapping(name_or_path: str | os.PathLike) -> Mapping:
    """A preset by name (``arkit52``, ``livelinkface``, ``ict-facekit`` or an alias), else a JSON file.

    >>> len(load_mapping("ict").targets), load_mapping("llf").targets[:2]
    (53, ['EyeBlinkLeft', 'EyeLookDownLeft'])
    """
    text = str(name_or_path)
    key = PRESET_ALIASES.get(text.lower(), text.lower())
    if key in PRESETS and not Path(text).is_file():
        return Mapping.load(DATA_DIR / PRESETS[key])
    path = Path(text)
    if path.suffix.lower() != ".json" and not path.exists():
        raise FacecapError(f"unknown mapping preset {text!r}; presets: {', '.join(preset_names())} "
                           "(aliases arkit, llf, ict), or give a mapping .json file")
    return Mapping.load(path)
