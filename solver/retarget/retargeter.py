"""Retarget a solved take onto other rigs through shape mappings (names only: no geometry needed).

A take (weights ``(T, S)`` of source channels: a facecap solve under the rig's names, or a Live Link
Face CSV) is applied to a target rig described by a :class:`solver.retarget.mapping.Mapping`. Compiling the
mapping for the take's channel names (:class:`Retargeter`) turns every rule into arrays: one
matrix for targets merged by ``mean``/``sum``, a padded index table for ``max``, per-target gain,
offset and clamp vectors and one index set per curve, so applying it is a handful of NumPy
operations whatever the number of frames (``benchmarks/bench_retarget.py``: 10,000 frames × 52
channels onto three rigs in milliseconds).

Per target: ``value = clip(gain · curve(combine(channels)) + offset, *range)``. A lost frame (all
source channels NaN) stays NaN on every target; a NaN channel makes the targets it drives NaN.
Targets no channel drives get ``clip(gain · curve(0) + offset)`` (0 by default) and are listed in
the :class:`RetargetReport`, as are source channels no target uses. A mapping that drives no
target at all is an error, never an all-zero result.

>>> from solver.retarget.mapping import Mapping
>>> m = Mapping(targets=["browInnerUp", "jawOpen", "Smile"], rules={"jawOpen": {"gain": 2.0},
...     "Smile": {"sources": ["mouthSmileLeft", "mouthSmileRight"], "combine": "max"}})
>>> res = retarget([[0.2, 0.4, 0.3, 0.1, 0.5]], ["browInnerUp_L", "browInnerUp_R", "jawOpen",
...                 "mouthSmile_L", "mouthSmile_R"], m)
>>> res.names, res.weights.round(3).tolist()
(['browInnerUp', 'jawOpen', 'Smile'], [[0.3, 0.6, 0.5]])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import FacecapError
from .mapping import Mapping
from ..names import map_shape_names


def _ease(x):
    return x * x * (3.0 - 2.0 * x)


_CURVE_FUNCS = {"ease": _ease, "ease-in": lambda x: x * x, "ease-out": lambda x: x * (2.0 - x)}


def apply_curve(x: np.ndarray, curve: str | float) -> np.ndarray:
    """Response curve on 0..1 (input clipped there first, except ``linear``).

    >>> apply_curve(np.array([0.0, 0.25, 0.5, 1.0, 1.2]), "ease").tolist()
    [0.0, 0.15625, 0.5, 1.0, 1.0]
    """
    if curve == "linear":
        return x
    x = np.clip(x, 0.0, 1.0)
    return _CURVE_FUNCS[curve](x) if isinstance(curve, str) else x ** float(curve)


@dataclass
class RetargetReport:
    """What drove what: ``drivers[target]`` = source channels; undriven targets; unused sources;
    explicit rule sources the take does not have (``missing_sources[target]``)."""

    mapping: str
    drivers: dict[str, list[str]]
    undriven_targets: list[str]
    unused_sources: list[str]
    missing_sources: dict[str, list[str]] = field(default_factory=dict)
    #: source channels with no value in any row of the take (an empty column), and the targets
    #: each drives, which then have no value either
    empty_sources: dict[str, list[str]] = field(default_factory=dict)

    def lines(self, verbose: bool = False) -> list[str]:
        """Human-readable summary (one line per topic; ``verbose`` adds one line per target)."""
        n_driven = len(self.drivers) - len(self.undriven_targets)
        out = [f"mapping {self.mapping!r}: {n_driven} of {len(self.drivers)} target shapes driven"]
        if self.undriven_targets:
            out.append(f"target shapes no source drives (held at their offset, default 0): "
                       f"{', '.join(self.undriven_targets)}")
        if self.unused_sources:
            out.append(f"source channels no target uses: {', '.join(self.unused_sources)}")
        for target, names in self.missing_sources.items():
            out.append(f"rule sources of {target!r} not in the take: {', '.join(names)}")
        if self.empty_sources:
            driven = sorted({t for ts in self.empty_sources.values() for t in ts})
            out.append(f"warning: source channels with no value in any row: {', '.join(self.empty_sources)}; "
                       f"the target shapes they drive have none either ({_short(driven) or 'none'}: empty "
                       "cells, or with --format llf what --lost writes, 0 with nothing to hold)")
        if verbose:
            out += [f"  {t} ← {', '.join(s) if s else '(nothing)'}" for t, s in self.drivers.items()]
        return out


@dataclass
class RetargetResult:
    """Retargeted take: ``weights[t, i]`` is target shape ``names[i]``; ``report`` says what drove it."""

    names: list[str]
    weights: np.ndarray
    report: RetargetReport


class Retargeter:
    """A :class:`~solver.retarget.mapping.Mapping` compiled for one list of source channel names.

    ``targets`` overrides the mapping's own target list. Raises :class:`FacecapError` when there are
    no targets or when no source channel drives any target.
    """

    def __init__(self, mapping: Mapping, source_names, targets=None) -> None:
        if targets is not None:
            mapping = mapping.with_targets(targets)
        if not mapping.targets:
            raise FacecapError(f"mapping {mapping.name!r} lists no target shapes: give the target "
                               "rig's names (--target-names / --target-rig, or targets=…)")
        self.mapping = mapping
        self.source_names = [str(n) for n in source_names]
        self.target_names = list(mapping.targets)
        self._compile()

    def _compile(self) -> None:
        S, targets = len(self.source_names), self.target_names
        rules = [self.mapping.rule(t) for t in targets]
        wanted = list(dict.fromkeys(n for t, r in zip(targets, rules) for n in (r.sources or (t,))))
        found = map_shape_names(self.source_names, wanted).matrix != 0  # (len(wanted), S)
        row = {n: k for k, n in enumerate(wanted)}
        channels, missing = [], {}
        for t, r in zip(targets, rules):
            listed = r.sources or (t,)
            hit = np.flatnonzero(np.any([found[row[n]] for n in listed], axis=0))
            channels.append(hit)
            if r.sources and (lost := [n for n in listed if not found[row[n]].any()]):
                missing[t] = lost
        driven = np.array([len(c) > 0 for c in channels])
        if not driven.any():
            raise FacecapError(
                f"no source channel drives any target of mapping {self.mapping.name!r}: the take's "
                f"{S} channels ({_short(self.source_names)}) match none of its {len(targets)} target "
                f"shapes ({_short(targets)}); check the names, or give rules with explicit 'sources'")
        # mean/sum targets: one (N, S) matrix (zero rows for max and undriven targets); max: a
        # padded index table whose pad S points at a column of −inf.
        self._matrix = np.zeros((len(targets), S))
        for i, r in enumerate(rules):
            if driven[i] and r.combine != "max":
                self._matrix[i, channels[i]] = 1.0 / len(channels[i]) if r.combine == "mean" else 1.0
        self._uses = np.zeros((len(targets), S))
        for i, c in enumerate(channels):
            self._uses[i, c] = 1.0
        mx = [i for i, r in enumerate(rules) if driven[i] and r.combine == "max"]
        self._max = np.array(mx, dtype=np.intp)
        width = max((len(channels[i]) for i in mx), default=0)
        self._max_table = np.full((len(mx), width), S, dtype=np.intp)
        for k, i in enumerate(mx):
            self._max_table[k, :len(channels[i])] = channels[i]
        self.gain = np.array([r.gain for r in rules])
        self.offset = np.array([r.offset for r in rules])
        self.low = np.array([r.range[0] if r.range else -np.inf for r in rules])
        self.high = np.array([r.range[1] if r.range else np.inf for r in rules])
        curves: dict = {}
        for i, r in enumerate(rules):
            if r.curve != "linear":
                curves.setdefault(r.curve, []).append(i)
        self._curves = {c: np.array(idx, dtype=np.intp) for c, idx in curves.items()}
        used = np.zeros(S, dtype=bool)
        for c in channels:
            used[c] = True
        self.report = RetargetReport(
            mapping=self.mapping.name,
            drivers={t: [self.source_names[s] for s in c] for t, c in zip(targets, channels)},
            undriven_targets=[t for t, d in zip(targets, driven) if not d],
            unused_sources=[n for n, u in zip(self.source_names, used) if not u],
            missing_sources=missing)

    def apply(self, weights) -> np.ndarray:
        """(T, S) source weights → (T, N) target weights (a new array; the input is not modified)."""
        W = np.asarray(weights, dtype=np.float64)
        if W.ndim != 2 or W.shape[1] != len(self.source_names):
            raise ValueError(f"weights must be (T, {len(self.source_names)}), got {W.shape}")
        finite = np.isfinite(W)
        row_ok = finite.all(axis=1)
        out = (W if row_ok.all() else np.where(finite, W, 0.0)) @ self._matrix.T
        partial = np.flatnonzero(~row_ok & finite.any(axis=1))
        if partial.size:  # rare: a NaN channel makes the targets it drives NaN
            hit = (~finite[partial]).astype(np.float64) @ self._uses.T > 0
            out[partial] = np.where(hit, np.nan, out[partial])
        if self._max.size:
            padded = np.concatenate([W, np.full((W.shape[0], 1), -np.inf)], axis=1)
            out[:, self._max] = padded[:, self._max_table].max(axis=2)
        for curve, idx in self._curves.items():
            out[:, idx] = apply_curve(out[:, idx], curve)
        out *= self.gain
        out += self.offset
        np.clip(out, self.low, self.high, out=out)
        out[~(row_ok | finite.any(axis=1))] = np.nan  # a lost frame stays lost on every target
        return out


def _short(names, n: int = 5) -> str:
    return ", ".join(names[:n]) + (f", … ({len(names)} in all)" if len(names) > n else "")


def retarget(weights, source_names, mapping: Mapping, targets=None) -> RetargetResult:
    """Apply ``mapping`` to (T, S) ``weights`` named ``source_names``; see :class:`Retargeter`."""
    compiled = Retargeter(mapping, source_names, targets)
    out = compiled.apply(weights)
    W = np.asarray(weights, dtype=np.float64)
    if W.ndim == 2 and len(W):
        empty = [i for i in range(W.shape[1]) if not np.isfinite(W[:, i]).any()]
        compiled.report.empty_sources = {
            compiled.source_names[i]: [t for t, d in compiled.report.drivers.items() if compiled.source_names[i] in d]
            for i in empty}
    return RetargetResult(list(compiled.target_names), out, compiled.report)


def retarget_take(take, mapping: Mapping, targets=None) -> RetargetResult:
    """Retarget a :class:`solver.retarget.livelink.Take` (its names and weights).

    Parameters
    ----------
    take : Take
        The source channels and their weights (T, N_source).
    mapping : Mapping
        Source → target rules (:func:`solver.retarget.mapping.load_mapping`).
    targets : list of str, optional
        The target rig's shape names (default: the mapping's targets).

    Returns
    -------
    RetargetResult
        The target weights (T, N_target) and what was left unmapped.
    """
    return retarget(take.weights, take.names, mapping, targets)
