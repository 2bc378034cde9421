"""Render a textured face scan (OBJ + UV texture) to a photo with exact 2D landmarks.

The benchmark with the real detector in the loop (``benchmarks/bench_real.py``) needs faces the
detectors have never seen; a textured 3D scan (e.g. menpo3d's ``james``) rendered frontally is one.
The render reuses the project's z-buffer rasteriser (:func:`solver.evaluation.heatmap.rasterize`):
every triangle corner becomes its own vertex whose "colour" is its texture coordinate, so the
rasteriser interpolates (u, v) per pixel and the texture is then sampled with ``cv2.remap``
(bilinear). Shading is a soft two-sided Lambert term; the projection is orthographic (a face at a
few metres through a long lens), so the 3D landmarks project with the same matrix as the mesh.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import FacecapError, InputFileError
from ..geometry.meshes import vertex_normals
from .heatmap import rasterize


@dataclass
class TexturedMesh:
    """A mesh with per-corner texture coordinates: ``faces`` and ``face_uvs`` index ``vertices`` and
    ``uvs`` (OBJ ``v`` and ``vt``, 0-based); ``uvs`` in [0, 1] with v up (OBJ convention)."""

    vertices: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    face_uvs: np.ndarray


def read_textured_obj(path: str | os.PathLike) -> TexturedMesh:
    """Vertices, texture coordinates and (fan-triangulated) faces of an OBJ with ``f v/vt`` corners."""
    verts, uvs, faces, fuv = [], [], [], []
    try:
        lines = open(path, encoding="utf-8", errors="replace").read().splitlines()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the OBJ ({exc})") from None
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vt":
            uvs.append([float(x) for x in parts[1:3]])
        elif parts[0] == "f":
            corners = [c.split("/") for c in parts[1:]]
            if any(len(c) < 2 or not c[1] for c in corners):
                raise FacecapError(f"{path}: a face has no texture coordinates (needs 'f v/vt …')")
            vi = [int(c[0]) - 1 for c in corners]
            ti = [int(c[1]) - 1 for c in corners]
            for k in range(1, len(corners) - 1):
                faces.append([vi[0], vi[k], vi[k + 1]])
                fuv.append([ti[0], ti[k], ti[k + 1]])
    if not faces:
        raise FacecapError(f"{path}: the OBJ has no faces")
    mesh = TexturedMesh(np.array(verts, np.float64), np.array(uvs, np.float64),
                        np.array(faces, np.int64), np.array(fuv, np.int64))
    if mesh.faces.max() >= len(mesh.vertices) or mesh.face_uvs.max() >= len(mesh.uvs):
        raise FacecapError(f"{path}: a face refers to a vertex or texture coordinate that does not exist")
    return mesh


def rotation_ypr(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Rotation (3, 3) about y (yaw), then x (pitch), then z (roll), radians (model: y up, z out)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return Rz @ Rx @ Ry


def project(points: np.ndarray, R: np.ndarray, scale: float, centre: np.ndarray,
            size: tuple[int, int], focal: float | None = None) -> np.ndarray:
    """Image coordinates (N, 2) of model points (y up) rotated by ``R`` about ``centre`` and scaled
    by ``scale`` pixels per unit at ``centre``, which lands in the image centre.

    ``focal`` None: orthographic. Otherwise a pinhole of that focal length (pixels) looking along −z
    from ``focal / scale`` units in front of ``centre``, so points nearer the camera come out larger.
    """
    p = (np.asarray(points, np.float64) - centre) @ R.T
    k = scale if focal is None else focal / (focal / scale - p[:, 2])
    return np.c_[p[:, 0] * k + (size[0] - 1) / 2, -p[:, 1] * k + (size[1] - 1) / 2]


def render_textured(mesh: TexturedMesh, texture: np.ndarray, R: np.ndarray, scale: float,
                    centre: np.ndarray, size: tuple[int, int] = (640, 480),
                    background: tuple[int, int, int] = (90, 100, 110), ambient: float = 0.55,
                    supersample: int = 2, focal: float | None = None) -> np.ndarray:
    """BGR uint8 image (height, width, 3) of the textured mesh seen along −z after rotation ``R``.

    ``texture`` BGR image; ``scale``/``centre``/``focal`` as in :func:`project`. Pixels the mesh
    does not cover get ``background``. Rendering at ``supersample``× and reducing anti-aliases the
    edges. Texture coordinates are interpolated linearly in the image (not perspective-correct: the
    scan's triangles are a few pixels across).
    """
    tex = np.asarray(texture)
    if tex.ndim != 3 or tex.shape[2] != 3:
        raise FacecapError(f"the texture must be a BGR image (H, W, 3), got {tex.shape}")
    W, H = size[0] * supersample, size[1] * supersample
    v = (mesh.vertices - centre) @ R.T
    uv_px = project(mesh.vertices, R, scale * supersample, centre, (W, H),
                    None if focal is None else focal * supersample)
    n = vertex_normals(v, mesh.faces)
    light = np.array([-0.3, 0.4, 1.0]) / np.linalg.norm([-0.3, 0.4, 1.0])
    shade = ambient + (1 - ambient) * np.abs(n @ light)
    corners = mesh.faces.reshape(-1)                       # one vertex per triangle corner
    attrs = np.c_[mesh.uvs[mesh.face_uvs.reshape(-1)], shade[corners]]
    tri = np.arange(len(corners)).reshape(-1, 3)
    img = rasterize(uv_px[corners], v[corners, 2], tri, attrs, W, H, background=(-1.0, -1.0, 0.0))
    covered = img[..., 0] >= 0
    th, tw = tex.shape[:2]
    mapx = (img[..., 0] * (tw - 1)).astype(np.float32)
    mapy = ((1.0 - img[..., 1]) * (th - 1)).astype(np.float32)   # OBJ v is up, image rows go down
    colour = cv2.remap(tex, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = np.empty((H, W, 3), np.float32)
    out[:] = background
    out[covered] = colour[covered].astype(np.float32) * img[covered, 2:3]
    out = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def scan_view(landmarks3d: np.ndarray, size: tuple[int, int] = (640, 480), iod: float = 110.0,
              yaw: float = 0.0, pitch: float = 0.0) -> tuple[np.ndarray, float, np.ndarray]:
    """``(R (3, 3), scale px/unit, centre (3,))`` for :func:`project` that frame a scan like a webcam
    shot: first turned so its outer eye corners (iBUG 36, 45) are level in depth (scans are rarely
    captured square to the camera), then by ``yaw``/``pitch``; the eye midpoint at (0.5, 0.42) of
    the frame and the outer eye corners ``iod`` pixels apart."""
    L = np.asarray(landmarks3d, np.float64)
    if L.shape != (68, 3):
        raise FacecapError(f"the scan needs 68 3D landmarks, got {L.shape}")
    e = L[45] - L[36]
    level = rotation_ypr(np.arctan2(e[2], e[0]))            # removes the scan's own yaw
    R = rotation_ypr(yaw, pitch) @ level
    eyes = 0.5 * (L[36] + L[45])
    iod_units = np.linalg.norm((e @ R.T)[:2])                # the eye corners' distance in the image plane
    scale = iod / iod_units
    # put the eye midpoint at (0.5, 0.42) of the frame: shift the rotation centre accordingly
    offset = np.array([0.0, (0.5 - 0.42) * size[1] / scale, 0.0])
    return R, scale, eyes - R.T @ offset


def scan_photo(mesh: TexturedMesh, texture: np.ndarray, landmarks3d: np.ndarray,
               size: tuple[int, int] = (640, 480), iod: float = 110.0, yaw: float = 0.0,
               pitch: float = 0.0, background: tuple[int, int, int] = (90, 100, 110)
               ) -> tuple[np.ndarray, np.ndarray]:
    """A photo of the scan framed by :func:`scan_view`, and its 68 landmarks (68, 2)."""
    R, scale, centre = scan_view(landmarks3d, size, iod, yaw, pitch)
    img = render_textured(mesh, texture, R, scale, centre, size, background)
    return img, project(landmarks3d, R, scale, centre, size)
