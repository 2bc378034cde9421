"""Deformation transfer keeps meaning; mesh helpers against brute force; OBJ-set round trip."""

from __future__ import annotations

import numpy as np
import pytest

from solver.actor.deformation_transfer import DeformationTransfer, transfer_rig
from solver.geometry.meshes import SurfaceQuery, closest_on_triangles, connected_components, triangulate
from solver.rig import load_rig, write_obj_set
from solver.actor.scan_synthetic import smooth_field, synthetic_face_rig


def test_transfer_onto_unchanged_neutral_is_exact():
    rig, face = synthetic_face_rig()
    rig.vertex_regions = {"face": face}
    out = transfer_rig(rig, rig.neutral)
    assert np.abs(out.deltas - rig.deltas).max() < 1e-4      # float32 rig storage
    assert out.names == rig.names and out.regions == rig.regions
    assert np.array_equal(out.landmark_vertices, rig.landmark_vertices)
    assert np.array_equal(out.vertex_regions["face"], face)   # stored regions come along


def test_transfer_follows_a_similarity_of_the_target():
    """Onto a 1.1× copy turned 10° the deltas come out scaled 1.1× and (nearly) turned along
    (world-frame gradients: the rotation of the target is not applied to the deformation, so
    the error is the turn of the delta, ≈ 2 sin(5°) · |delta|)."""
    rig, _ = synthetic_face_rig()
    a = np.radians(10)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    scaled = transfer_rig(rig, 1.1 * rig.neutral)
    assert np.abs(scaled.deltas - 1.1 * rig.deltas).max() < 1e-4
    turned = transfer_rig(rig, 1.1 * rig.neutral @ R.T)
    want = 1.1 * rig.deltas @ R.T
    assert np.abs(turned.deltas - want).max() < 2 * np.sin(a / 2) * 1.1 * np.abs(rig.deltas).max() * 1.5


def test_component_translation_is_fixed_by_still_vertices():
    """A separate component that only translates in the source translates the same in the
    target; the still part of the main mesh stays still."""
    rig, _ = synthetic_face_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    labels = connected_components(tris, rig.n_vertices)
    eye = labels == labels[-1]
    delta = np.zeros(rig.neutral.shape)
    delta[eye] = [0.3, -0.2, 0.1]
    target = rig.neutral + smooth_field(rig.neutral, 0.3, 14.0, seed=4)
    out = DeformationTransfer(rig.neutral, target, tris).transfer(delta)
    assert np.abs(out[eye] - [0.3, -0.2, 0.1]).max() < 1e-6
    assert np.abs(out[~eye]).max() < 1e-6


def test_closest_point_matches_brute_force():
    rng = np.random.default_rng(0)
    rig, face = synthetic_face_rig()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    verts = rig.neutral.astype(np.float64)
    q = verts[rng.choice(len(verts), 300)] + rng.normal(scale=0.4, size=(300, 3))
    hit = SurfaceQuery(verts, tris).closest(q)
    # brute force over every triangle
    P = np.repeat(q, len(tris), axis=0)
    T = np.tile(tris, (len(q), 1))
    b = closest_on_triangles(P, verts[T[:, 0]], verts[T[:, 1]], verts[T[:, 2]])
    pts = np.einsum("ij,ijk->ik", b, verts[T])
    d = np.linalg.norm(pts - P, axis=1).reshape(len(q), len(tris)).min(axis=1)
    assert np.allclose(hit.distances, d, atol=1e-9)


def test_write_obj_set_round_trip(tmp_path):
    rig, _ = synthetic_face_rig()
    write_obj_set(rig, tmp_path / "actor")
    back = load_rig(tmp_path / "actor", rig.landmark_vertices, use_cache=False)
    assert sorted(back.names) == sorted(rig.names)
    assert np.abs(back.neutral - rig.neutral).max() < 1e-5
    k = back.names.index("jawOpen")
    assert np.abs(back.deltas[k] - rig.deltas[rig.names.index("jawOpen")]).max() < 1e-5
    assert np.array_equal(back.face_indices, rig.face_indices)


@pytest.mark.slow
def test_ict_transfer_onto_itself(ict_rig):
    """ICT shapes (jaw, blink, smile, a gaze shape that turns an eyeball) transferred onto the
    unchanged ICT neutral reproduce the source deltas
    (≈ exact: < 1e-3 cm, i.e. float32 round-off)."""
    sub = ict_rig.subset(["jawOpen", "eyeBlink_L", "mouthSmile_R", "eyeLookIn_L"])
    out = transfer_rig(sub, sub.neutral)
    assert np.abs(out.deltas - sub.deltas).max() < 1e-3
