"""The procedural sample head rig (pure NumPy) and its saved Blender scene."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sample_scenes.sample_rig import make_sample_rig, mean_landmarks_3d, sample_animation
from solver.names import ARKIT_NAMES

ROOT = Path(__file__).resolve().parents[2]
BLEND = ROOT / "sample_scenes" / "sample_head.blend"

# iBUG index of each landmark's mirror image (left <-> right)
MIRROR = np.array(list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30]
                  + [35, 34, 33, 32, 31] + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
                  + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55] + [64, 63, 62, 61, 60, 67, 66, 65])


@pytest.fixture(scope="module")
def rig():
    return make_sample_rig()


def _lm_delta(rig, name):
    n68, d68 = rig.landmark_basis()
    return d68[rig.names.index(name)]


def test_rig_has_every_arkit_shape_and_68_distinct_landmark_vertices(rig):
    assert rig.names == ARKIT_NAMES
    assert rig.deltas.shape == (52, rig.n_vertices, 3)
    assert len(set(rig.landmark_vertices.tolist())) == 68
    # the landmark vertices sit at the stylised mean layout (grid snapping moves them < 0.25 cm)
    n68, _ = rig.landmark_basis()
    assert np.abs(n68 - mean_landmarks_3d()).max() < 0.25


def test_landmark_layout_is_a_plausible_face():
    lm = mean_landmarks_3d()
    width = lm[16, 0] - lm[0, 0]
    assert 12.0 < width < 15.5                         # ICT-like head, cm
    eyes_y, nose_y = lm[36:48, 1].mean(), lm[30, 1]
    mouth_y, chin_y, brow_y = lm[48:68, 1].mean(), lm[8, 1], lm[17:27, 1].mean()
    assert brow_y > eyes_y > nose_y > mouth_y > chin_y
    assert lm[30, 2] == lm[:, 2].max()                 # the nose tip sticks out furthest (+z)
    assert lm[0, 0] < 0 < lm[16, 0]                    # iBUG 0 is the subject's right (−x)
    assert lm[36, 0] < lm[39, 0] < 0 < lm[42, 0] < lm[45, 0]
    mirrored = lm[MIRROR] * [-1, 1, 1]
    np.testing.assert_allclose(mirrored, lm, atol=1e-6)  # left/right symmetric


def test_mesh_is_valid_with_an_open_mouth_slit(rig):
    fi, fo = rig.face_indices, rig.face_offsets
    assert (np.diff(fo) == 4).all() and fi.min() >= 0 and fi.max() < rig.n_vertices
    assert np.unique(fi).size == rig.n_vertices        # no loose vertices
    lmv = rig.landmark_vertices
    faces = fi.reshape(-1, 4)
    for upper, lower in ((61, 67), (62, 66), (63, 65)):  # inner lips never share a face
        share = np.isin(faces, [lmv[upper]]).any(1) & np.isin(faces, [lmv[lower]]).any(1)
        assert not share.any()


def test_shapes_move_the_right_landmarks(rig):
    jaw = _lm_delta(rig, "jawOpen")
    assert jaw[8, 1] < -2.0                             # chin drops
    assert jaw[66, 1] - jaw[62, 1] < -1.5               # mouth opens
    assert np.abs(jaw[17:48]).max() < 0.05              # brows and eyes stay
    blink = _lm_delta(rig, "eyeBlinkLeft")              # subject's left = +x = iBUG 42–47
    gap = rig.landmark_basis()[0][[43, 44], 1] - rig.landmark_basis()[0][[47, 46], 1]
    np.testing.assert_allclose(-blink[[43, 44], 1], gap, rtol=0.1)  # upper lid meets lower
    assert np.abs(blink[36:42]).max() < 0.02           # right eye untouched
    smile = _lm_delta(rig, "mouthSmileLeft")
    assert smile[54, 1] > 0.4 and smile[54, 0] > 0.3    # left corner up and out
    assert np.abs(smile[48]).max() < 0.1
    brow = _lm_delta(rig, "browInnerUp")
    assert brow[21, 1] > 0.6 and brow[22, 1] > 0.6 and brow[17, 1] < brow[21, 1]


def test_shapes_are_distinct_in_landmark_space(rig):
    _, d68 = rig.landmark_basis()
    flat = d68.reshape(len(rig.names), -1)
    norms = np.linalg.norm(flat, axis=1)
    assert (norms > 0.05).all(), [n for n, v in zip(rig.names, norms) if v <= 0.05]
    cos = (flat @ flat.T) / np.outer(norms, norms)
    np.fill_diagonal(cos, 0)
    i, j = np.unravel_index(np.argmax(cos), cos.shape)
    assert cos[i, j] < 0.99, (rig.names[i], rig.names[j])


def test_left_and_right_shapes_mirror_each_other(rig):
    _, d68 = rig.landmark_basis()
    for name in ("eyeBlinkLeft", "mouthSmileLeft", "browOuterUpLeft", "cheekSquintLeft"):
        left, right = d68[rig.names.index(name)], d68[rig.names.index(name.replace("Left", "Right"))]
        np.testing.assert_allclose(left[MIRROR] * [-1, 1, 1], right, atol=0.08)


def test_sample_animation_is_smooth_and_bounded():
    w = sample_animation(240, fps=30, seed=3)
    assert w.shape == (240, 52) and w.min() >= 0 and w.max() <= 1
    blink = w[:, ARKIT_NAMES.index("eyeBlinkLeft")]
    assert blink.max() > 0.9                            # at least one full blink in 8 s
    assert np.abs(np.diff(w, axis=0)).max() < 0.7       # no jumps
    assert not np.array_equal(w, sample_animation(240, fps=30, seed=4))


# ---------------------------------------------------------------------------------- Blender
def _load_head(bpy, path):
    with bpy.data.libraries.load(str(path)) as (src, dst):
        assert "SampleHead" in src.objects
        dst.objects = ["SampleHead"]
    return dst.objects[0]


def test_saved_blend_matches_the_generator(rig):
    bpy = pytest.importorskip("bpy")
    from facecap_addon import rig_io

    assert BLEND.exists(), "run: .venv/bin/python sample_scenes/make_sample_rig.py"
    assert BLEND.stat().st_size < 3e6
    obj = _load_head(bpy, BLEND)
    try:
        back = rig_io.rig_from_object(obj)
        assert back.names == rig.names
        np.testing.assert_array_equal(back.landmark_vertices, rig.landmark_vertices)
        np.testing.assert_allclose(back.neutral, rig.neutral, atol=1e-5)
        # if this fails, sample_rig.py changed: re-run sample_scenes/make_sample_rig.py
        np.testing.assert_allclose(back.deltas, rig.deltas, atol=1e-4)
        assert tuple(round(s, 6) for s in obj.scale) == (0.01, 0.01, 0.01)
    finally:
        mesh = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)


def test_make_sample_rig_script_writes_a_blend(tmp_path):
    pytest.importorskip("bpy")
    out = tmp_path / "head.blend"
    proc = subprocess.run([sys.executable, str(ROOT / "sample_scenes" / "make_sample_rig.py"),
                           "--out", str(out), "--step", "0.8"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.exists() and "52 shape keys" in proc.stdout
    assert not list(tmp_path.glob(".*.blend"))          # no temporary file left behind
