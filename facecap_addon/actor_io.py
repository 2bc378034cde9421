"""An actor rig (:func:`solver.actor.calibration.fit_actor_from_landmarks`, :func:`solver.actor.scan.actor_from_scan`)
written back to Blender as a new object beside the rig it was fitted from.

:func:`create_actor_object` copies the rig object (object and mesh datablocks, so the shape keys,
materials, modifiers, vertex groups, UVs, parent, transform, FaceCap mapping, landmark vertices
and stored vertex regions come along) and then sets its coordinates from the actor rig:

* the Basis (and the mesh's own vertex coordinates) is the actor's neutral;
* each *mapped* shape key (one of ``key_names``, in the actor rig's order) is the actor's shape:
  its relative key's new coordinates + the actor's delta, so :func:`rig_io.rig_from_object` on
  the new object gives the actor rig back (same conventions: local coordinates, each delta
  relative to the key's own ``relative_key``);
* every other shape key keeps the original's offset from its relative key, applied on the new
  coordinates (a corrective or an extra shape the solver does not use still works on the actor).

Coordinates are the object's *local* ones on both sides: :func:`rig_io.rig_from_object` reads
local coordinates, so the actor rig is in the same units and axes, and the copy keeps the
original's object transform (e.g. scale 0.01 and +90° about X for a +Y-up centimetre rig); no
conversion happens here. The original object is not changed.
"""

from __future__ import annotations

from typing import Sequence

import bpy
import numpy as np

from . import rig_io
from .rig_io import REGION_PROP_PREFIX, RigError


def _key_coords(key: bpy.types.Key, n: int) -> dict[str, np.ndarray]:
    """Every key block's coordinates (float64, (n, 3)), read with ``foreach_get``."""
    out = {}
    for kb in key.key_blocks:
        co = np.empty(n * 3, dtype=np.float32)
        kb.points.foreach_get("co", co)
        out[kb.name] = co.reshape(n, 3).astype(np.float64)
    return out


def actor_shape_coords(key: bpy.types.Key, old: dict[str, np.ndarray], neutral: np.ndarray,
                       deltas: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """New coordinates of every key block: the reference key is ``neutral``; a key in ``deltas``
    is its relative key's new coordinates + that delta; any other keeps its offset from its
    relative key (relative keys are resolved first; a cycle falls back to the reference)."""
    ref = key.reference_key.name
    new = {ref: np.asarray(neutral, np.float64)}

    def resolve(name: str, seen: tuple = ()) -> np.ndarray:
        if name in new:
            return new[name]
        kb = key.key_blocks[name]
        rel = kb.relative_key.name if kb.relative_key is not None else ref
        if rel == name or rel in seen:
            rel = ref
        base = resolve(rel, seen + (name,))
        offset = deltas[name] if name in deltas else old[name] - old[rel]
        new[name] = base + offset
        return new[name]

    for kb in key.key_blocks:
        resolve(kb.name)
    return new


def _link_like(obj: bpy.types.Object, like: bpy.types.Object, scene: bpy.types.Scene) -> None:
    for coll in list(like.users_collection) or [scene.collection]:
        coll.objects.link(obj)


def _stop_animation(id_data) -> None:
    """The copy starts unanimated (the original's solved Action is the original's take);
    drivers are kept."""
    ad = getattr(id_data, "animation_data", None)
    if ad is not None and ad.action is not None:
        ad.action = None


def create_actor_object(context_or_scene, rig_obj: bpy.types.Object, actor_rig,
                        key_names: Sequence[str], name: str | None = None) -> bpy.types.Object:
    """A new object: ``rig_obj`` copied, with the actor's neutral and shapes (module docstring).

    ``actor_rig`` is the fitted :class:`solver.rig.Rig` (its shapes in the order of ``key_names``,
    the rig object's shape keys they came from, e.g. from :func:`scene_io.rig_for_object`).
    The copy is linked to the original's collections, named ``name`` or "<rig name> Actor"
    (Blender adds .001 … when taken), every shape key's value is 0, and any Action is unassigned
    (drivers kept). Returns the new object; ``rig_obj`` is left untouched.
    """
    scene = getattr(context_or_scene, "scene", context_or_scene)
    if rig_obj is None or rig_obj.type != "MESH" or rig_obj.data.shape_keys is None:
        raise RigError("the actor object copies a mesh rig with shape keys")
    key = rig_obj.data.shape_keys
    n = len(rig_obj.data.vertices)
    names = list(key_names)
    if actor_rig.neutral.shape != (n, 3):
        raise RigError(f"{rig_obj.name}: the actor rig has {len(actor_rig.neutral)} vertices, the mesh "
                       f"{n} (was the mesh edited during the fit?)")
    if len(names) != actor_rig.n_shapes:
        raise RigError(f"{len(names)} shape key names for the actor rig's {actor_rig.n_shapes} shapes")
    missing = [k for k in names if k not in key.key_blocks]
    if missing:
        raise RigError(f"{rig_obj.name} has no shape keys named {missing[:5]}")
    if key.reference_key.name in names:
        raise RigError(f"{rig_obj.name}: the reference key {key.reference_key.name!r} cannot be an expression")

    old = _key_coords(key, n)
    deltas = {k: actor_rig.deltas[j].astype(np.float64) for j, k in enumerate(names)}
    coords = actor_shape_coords(key, old, actor_rig.neutral, deltas)

    mesh = rig_obj.data.copy()                   # copies the Key too (a new datablock)
    obj = rig_obj.copy()
    obj.data = mesh
    obj.name = name or f"{rig_obj.name} Actor"
    mesh.name = obj.name
    _link_like(obj, rig_obj, scene)
    mesh.vertices.foreach_set("co", coords[key.reference_key.name].astype(np.float32).ravel())
    for kb in mesh.shape_keys.key_blocks:
        kb.points.foreach_set("co", coords[kb.name].astype(np.float32).ravel())
        kb.value = 0.0                           # a new-looking rig shows the actor's neutral
    mesh.update()
    _stop_animation(obj)
    _stop_animation(mesh.shape_keys)
    if actor_rig.landmark_vertices is not None:
        rig_io.set_landmark_vertices(obj, actor_rig.landmark_vertices)
    for region, idx in actor_rig.vertex_regions.items():
        obj[REGION_PROP_PREFIX + region] = [int(i) for i in idx]
    return obj
