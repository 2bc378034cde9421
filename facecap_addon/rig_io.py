"""Blender meshes ↔ :class:`solver.rig.Rig`.

* :func:`rig_from_object` reads a mesh with shape keys into a Rig with ``foreach_get`` (one call
  per shape key, no Python loop over vertices), in the object's *local* coordinates.
* :func:`object_from_rig` / :func:`import_obj_set` build a new mesh object with one shape key per
  expression from arrays (``foreach_set``), e.g. from an OBJ set on disk.
* The 68 landmark vertices (iBUG order) live on the object as the custom property
  ``facecap_landmark_vertices`` (an int array; -1 = not assigned yet), so they travel with the .blend.
"""

from __future__ import annotations

import math
from typing import Sequence

import bpy
import numpy as np

from solver.errors import FacecapError
from solver.rig import Rig, load_rig

LANDMARK_PROP = "facecap_landmark_vertices"
REGION_PROP_PREFIX = "facecap_region_"      # + region name: stored vertex regions (e.g. ICT's face mask)
N_LANDMARKS = 68


class RigError(FacecapError):
    """The object cannot be used as a face rig; the message says why and what to do."""


# ---------------------------------------------------------------------------- landmark vertices
def get_landmark_vertices(obj: bpy.types.Object) -> np.ndarray | None:
    """The object's 68 landmark vertex indices (-1 where unassigned), or None if never set."""
    raw = obj.get(LANDMARK_PROP)
    if raw is None:
        return None
    arr = np.array(list(raw), dtype=np.int64)
    if arr.shape != (N_LANDMARKS,):
        return None
    return arr


def set_landmark_vertices(obj: bpy.types.Object, indices) -> None:
    """Store 68 vertex indices (iBUG order; -1 = unassigned) on the object."""
    arr = np.asarray(indices, dtype=np.int64).ravel()
    if arr.shape != (N_LANDMARKS,):
        raise RigError(f"expected {N_LANDMARKS} landmark vertex indices, got {arr.size}")
    obj[LANDMARK_PROP] = [int(i) for i in arr]


def require_landmark_vertices(obj: bpy.types.Object) -> np.ndarray:
    """The 68 landmark vertices, or :class:`RigError` saying how to assign them."""
    lmv = get_landmark_vertices(obj)
    if lmv is None:
        raise RigError(f"{obj.name}: the 68 landmark vertices are not assigned: in FaceCap ▸ Rig use "
                       "Load Landmark Vertices (a JSON list), or pick them one by one in Edit Mode "
                       "with Assign Selected Vertex")
    missing = np.flatnonzero(lmv < 0)
    if missing.size:
        raise RigError(f"{obj.name}: landmark vertices {missing[:8].tolist()}"
                       f"{'…' if missing.size > 8 else ''} ({missing.size} of 68) are not assigned yet")
    n_verts = len(obj.data.vertices)
    bad = lmv[lmv >= n_verts]
    if bad.size:
        raise RigError(f"{obj.name}: landmark vertex indices {bad[:5].tolist()} exceed the mesh's "
                       f"{n_verts} vertices (was the mesh edited? re-assign them)")
    return lmv


# ------------------------------------------------------------------------------ reading rigs
def shape_key_names(obj: bpy.types.Object) -> list[str]:
    """Names of the object's non-reference shape keys (empty if it has none)."""
    if obj is None or obj.type != "MESH" or obj.data.shape_keys is None:
        return []
    key = obj.data.shape_keys
    return [kb.name for kb in key.key_blocks if kb != key.reference_key]


def _points(kb: bpy.types.ShapeKey, n: int) -> np.ndarray:
    co = np.empty(n * 3, dtype=np.float32)
    kb.points.foreach_get("co", co)
    return co.reshape(n, 3)


def mesh_faces(mesh: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(face_indices, face_offsets)`` of a mesh's polygons."""
    n_loops, n_polys = len(mesh.loops), len(mesh.polygons)
    idx = np.empty(n_loops, dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", idx)
    starts = np.empty(n_polys, dtype=np.int32)
    totals = np.empty(n_polys, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    mesh.polygons.foreach_get("loop_total", totals)
    order = np.argsort(starts, kind="stable")
    indices = np.concatenate([idx[s:s + t] for s, t in zip(starts[order], totals[order])]) \
        if n_polys else np.zeros(0, np.int32)
    offsets = np.concatenate([[0], np.cumsum(totals[order])]).astype(np.int32)
    return indices.astype(np.int32), offsets


def rig_from_object(obj: bpy.types.Object, shape_names: Sequence[str] | None = None,
                    solver_names: Sequence[str] | None = None, landmark_vertices=None,
                    require_landmarks: bool = True, with_faces: bool = True):
    """A :class:`solver.rig.Rig` from a mesh object's shape keys (local coordinates).

    ``shape_names`` selects and orders the shape keys (default: all but the reference key);
    ``solver_names`` renames them for the solver (e.g. to ARKit names so a prior trained on
    ARKit data matches). Each delta is relative to the shape key's own ``relative_key``.
    """
    if obj is None:
        raise RigError("no rig object chosen: pick a mesh with shape keys")
    if obj.type != "MESH":
        raise RigError(f"{obj.name} is a {obj.type.lower()}, not a mesh: pick a mesh with shape keys")
    key = obj.data.shape_keys
    all_names = shape_key_names(obj)
    if key is None or not all_names:
        raise RigError(f"{obj.name} has no shape keys: add expression shape keys (or import an "
                       "OBJ set with FaceCap ▸ Rig ▸ Import OBJ Set)")
    names = list(all_names if shape_names is None else shape_names)
    missing = [n for n in names if n not in key.key_blocks]
    if missing:
        raise RigError(f"{obj.name} has no shape keys named {missing[:5]}")
    if not names:
        raise RigError(f"{obj.name}: no shape keys are enabled for solving")
    n = len(obj.data.vertices)
    ref = key.reference_key
    base = _points(ref, n)
    cache = {ref.name: base}
    deltas = np.empty((len(names), n, 3), dtype=np.float32)
    for j, name in enumerate(names):
        kb = key.key_blocks[name]
        rel = kb.relative_key if kb.relative_key is not None else ref
        if rel.name not in cache:
            cache[rel.name] = _points(rel, n)
        deltas[j] = _points(kb, n) - cache[rel.name]
    if landmark_vertices is None and require_landmarks:
        landmark_vertices = require_landmark_vertices(obj)
    elif landmark_vertices is None:
        lmv = get_landmark_vertices(obj)
        landmark_vertices = lmv if lmv is not None and (lmv >= 0).all() else None
    fi, fo = mesh_faces(obj.data) if with_faces else (np.zeros(0, np.int32), np.zeros(1, np.int32))
    return Rig(base, deltas, list(solver_names or names), landmark_vertices, None, fi, fo,
               stored_vertex_regions(obj))


def stored_vertex_regions(obj: bpy.types.Object) -> dict[str, np.ndarray]:
    """Vertex regions kept on the object (``facecap_region_<name>`` int-array properties)."""
    n = len(obj.data.vertices)
    out = {}
    for key in obj.keys():
        if key.startswith(REGION_PROP_PREFIX):
            idx = np.array(list(obj[key]), dtype=np.int64)
            if idx.size and idx.min() >= 0 and idx.max() < n:    # dropped if the mesh was edited
                out[key[len(REGION_PROP_PREFIX):]] = idx
    return out


# ------------------------------------------------------------------------------ building rigs
def mesh_from_arrays(name: str, vertices: np.ndarray, face_indices: np.ndarray,
                     face_offsets: np.ndarray) -> bpy.types.Mesh:
    """A mesh datablock from vertex and polygon arrays (bulk ``foreach_set``)."""
    mesh = bpy.data.meshes.new(name)
    verts = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    fi = np.asarray(face_indices, dtype=np.int32)
    fo = np.asarray(face_offsets, dtype=np.int32)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    if fi.size:
        mesh.loops.add(fi.size)
        mesh.loops.foreach_set("vertex_index", fi)
        mesh.polygons.add(len(fo) - 1)
        mesh.polygons.foreach_set("loop_start", fo[:-1])   # loop_total follows (read-only since 4.0)
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    return mesh


def object_from_rig(rig, name: str = "Face", collection: bpy.types.Collection | None = None,
                    up_axis: str = "Y", scale: float = 1.0) -> bpy.types.Object:
    """A new mesh object with a Basis plus one shape key (value 0) per rig shape.

    Vertex coordinates stay exactly the rig's (so :func:`rig_from_object` gives the rig back);
    ``up_axis="Y"`` rotates the *object* +90° about X so a +Y-up rig stands upright in Blender's
    Z-up world, and ``scale`` sets the object scale (0.01 for a centimetre rig).
    """
    mesh = mesh_from_arrays(name, rig.neutral, rig.face_indices, rig.face_offsets)
    if rig.face_indices.size and len(mesh.vertices) != rig.n_vertices:
        raise RigError(f"{name}: mesh validation changed the vertex count; the OBJ topology is broken")
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    if up_axis.upper() == "Y":
        obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    obj.scale = (scale, scale, scale)
    obj.shape_key_add(name="Basis", from_mix=False)
    n = rig.n_vertices
    for j, shape in enumerate(rig.names):
        kb = obj.shape_key_add(name=shape, from_mix=False)
        kb.points.foreach_set("co", (rig.neutral + rig.deltas[j]).astype(np.float32).reshape(n * 3))
        kb.value = 0.0                      # 5.0 starts new keys at 1.0
        kb.slider_min, kb.slider_max = 0.0, 1.0
    obj.data.shape_keys.use_relative = True
    if rig.landmark_vertices is not None:
        set_landmark_vertices(obj, rig.landmark_vertices)
    for region, idx in rig.vertex_regions.items():
        obj[REGION_PROP_PREFIX + region] = [int(i) for i in idx]
    return obj


def import_obj_set(folder, landmark_vertices=None, name: str | None = None,
                   up_axis: str = "Y", scale: float = 0.01) -> bpy.types.Object:
    """Build a mesh object with shape keys from an OBJ-set folder (via ``solver.rig.load_rig``).

    Without ``landmark_vertices`` the folder's own landmark file is used when it has one
    (``solver.rig.find_landmark_file``: ICT-FaceKit's ``vertex_indices.json``)."""
    from pathlib import Path

    from solver.rig import find_landmark_file

    rig = load_rig(folder, landmark_vertices or find_landmark_file(folder))
    return object_from_rig(rig, name or Path(folder).name, up_axis=up_axis, scale=scale)
