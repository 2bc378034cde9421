"""Shared helpers for the add-on tests (no tests here): a small generated rig with 68 landmark
vertices and ARKit-named shape keys, exact synthetic landmarks, and a short generated video."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SHAPES = ["jawOpen", "eyeBlink_L", "eyeBlink_R", "mouthSmileLeft", "browInnerUp"]
W, H, FPS = 160, 120, 30.0


def make_rig(n_vertices: int = 90, seed: int = 0):
    """A face-sized (cm) curved point cloud; the first 68 vertices are the landmarks."""
    from solver.rig import Rig

    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, size=(n_vertices, 2))
    neutral = np.c_[7 * u[:, 0], 9 * u[:, 1], 3 * np.cos(1.5 * u[:, 0]) * np.cos(u[:, 1])]
    deltas = rng.normal(size=(len(SHAPES), n_vertices, 3)) * 0.8
    faces = np.array([0, 1, 2, 2, 3, 4, 5, 6, 7], np.int32)
    return Rig(neutral, deltas, SHAPES, np.arange(68), face_indices=faces,
               face_offsets=np.array([0, 3, 6, 9], np.int32))


def make_landmarks(rig, n_frames: int = 10, seed: int = 1):
    """``(true weights (T, N), points (T, 68, 2), camera)``: the rig projected with a moving head."""
    import cv2

    from solver.geometry.camera import Camera

    rng = np.random.default_rng(seed)
    cam = Camera.guess(W, H)
    w = np.clip(0.4 + 0.3 * np.sin(np.arange(n_frames)[:, None] / 3.0 + np.arange(rig.n_shapes))
                + rng.normal(0, 0.02, (n_frames, rig.n_shapes)), 0, 1)
    pts = np.empty((n_frames, 68, 2))
    for i in range(n_frames):
        x = rig.shape(w[i])[rig.landmark_vertices]
        img, _ = cv2.projectPoints(x, np.array([0.05, 0.1 * np.sin(i / 4), 0.0]),
                                   np.array([0.0, 0.0, 60.0]), cam.K, None)
        pts[i] = img.reshape(68, 2)
    return w, pts, cam


def make_video(path, n_frames: int = 10, fps: float = FPS) -> Path:
    """A short generated MP4 (a moving gradient; no face needed when landmarks come from tracks)."""
    import cv2

    path = Path(path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H))
    x = np.linspace(0, 255, W, dtype=np.float32)[None, :]
    for i in range(n_frames):
        img = np.repeat(((x + 10 * i) % 256).astype(np.uint8)[..., None], 3, axis=2)
        writer.write(np.repeat(img, H, axis=0))
    writer.release()
    return path


@pytest.fixture(scope="module", autouse=True)
def addon():
    """Register the add-on in an empty factory scene for the importing test module."""
    import bpy

    import facecap_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    facecap_addon.register()
    yield
    facecap_addon.unregister()
