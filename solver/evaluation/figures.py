"""Every picture facecap draws, in one place (OpenCV + NumPy; no Blender, no matplotlib).

* :func:`write_png` — the one PNG writer (atomic, optional downscale);
* :func:`draw_landmarks`, :func:`face_tile`, :func:`contact_sheet` — the 68 points over frames
  (``python -m solver landmarks --overlay``);
* :func:`render_overlay`, :func:`write_solve_sheet` — a solve drawn over its video: the rig's mesh
  projected with the solved weights, pose and camera, detected (green) and solved (red) landmarks
  (``python -m solver solve --overlay``, the demo, the add-on's *Contact Sheet*);
* the error heat maps are :mod:`solver.evaluation.heatmap`, the quality plot :mod:`solver.evaluation.quality`.

>>> import numpy as np
>>> tiles = [face_tile(np.zeros((90, 120, 3), np.uint8), None, "lost", size=32)] * 4
>>> contact_sheet(tiles, columns=3).shape
(64, 96, 3)
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from ..errors import FacecapError
from ..fileio import atomic_write_bytes
from ..geometry.meshes import components_holding, polygon_edges, triangulate
from ..landmarks.video import open_video

# Landmark groups drawn in the overlay: (first, last, closed, BGR colour)
GROUPS = [(0, 16, False, (255, 200, 0)), (17, 21, False, (0, 200, 255)), (22, 26, False, (0, 200, 255)),
          (27, 30, False, (0, 255, 0)), (31, 35, False, (0, 255, 0)), (36, 41, True, (255, 0, 255)),
          (42, 47, True, (255, 0, 255)), (48, 59, True, (0, 0, 255)), (60, 67, True, (0, 128, 255))]


def write_png(path: str | os.PathLike, image: np.ndarray, max_width: int | None = None,
              compression: int = 3) -> Path:
    """Write ``image`` as PNG atomically (temp file + rename), downscaled to ``max_width`` if given.
    ``compression`` 0–9 (9: smallest file, several times slower to encode)."""
    path = Path(path)
    if max_width and image.shape[1] > max_width:
        h = int(round(image.shape[0] * max_width / image.shape[1]))
        image = cv2.resize(image, (max_width, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise FacecapError(f"{path}: could not encode the PNG")
    atomic_write_bytes(path, buf.tobytes())
    return path


# ----------------------------------------------------------------------------- landmarks
def draw_landmarks(image: np.ndarray, points: np.ndarray | None, label: str = "") -> np.ndarray:
    """A copy of ``image`` (BGR) with the 68 points and their contours drawn (anti-aliased, sub-pixel)."""
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    scale = max(out.shape[:2]) / 640.0
    if points is not None:
        shift = 4  # cv2 sub-pixel drawing: coordinates in 1/16 px
        q = np.round(np.asarray(points) * (1 << shift)).astype(np.int32)  # integer = pixel centre, as ours
        thick = max(1, int(round(scale)))
        for a, b, closed, colour in GROUPS:
            cv2.polylines(out, [q[a:b + 1]], closed, colour, thick, cv2.LINE_AA, shift)
        r = max(2, int(round(2 * scale)))
        for x, y in q:
            cv2.circle(out, (int(x), int(y)), r << shift, (255, 255, 255), -1, cv2.LINE_AA, shift)
    if label:
        fs = 0.5 * max(1.0, scale)
        cv2.putText(out, label, (6, int(20 * max(1.0, scale))), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0),
                    3, cv2.LINE_AA)
        cv2.putText(out, label, (6, int(20 * max(1.0, scale))), cv2.FONT_HERSHEY_SIMPLEX, fs,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return out


def face_tile(image: np.ndarray, points: np.ndarray | None, label: str, size: int = 256) -> np.ndarray:
    """A ``size``×``size`` tile: the face region with its points drawn (the whole frame when lost)."""
    if points is None:
        h, w = image.shape[:2]
        s = size / max(h, w)
        small = cv2.resize(image, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
        tile = np.zeros((size, size, 3), np.uint8)
        y0, x0 = (size - small.shape[0]) // 2, (size - small.shape[1]) // 2
        tile[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small if small.ndim == 3 else small[..., None]
        return draw_landmarks(tile, None, label + " lost")
    c = 0.5 * (points.min(0) + points.max(0))
    half = 0.65 * float((points.max(0) - points.min(0)).max())
    s = size / (2 * half)
    # affine crop (keeps sub-pixel accuracy of the drawn points; borders outside the frame are black)
    M = np.array([[s, 0, size / 2 - s * c[0]], [0, s, size / 2 - s * c[1]]])
    tile = cv2.warpAffine(image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), M,
                          (size, size), flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    tp = (np.asarray(points) @ M[:, :2].T) + M[:, 2]  # warpAffine maps pixel centres by M too
    return draw_landmarks(tile, tp, label)


def contact_sheet(tiles: list[np.ndarray], columns: int = 3) -> np.ndarray:
    """Tiles (equal size) in a grid."""
    if not tiles:
        raise FacecapError("no frames to draw")
    h, w = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    cols = min(columns, len(tiles))
    sheet = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = t
    return sheet


# ----------------------------------------------------------------------------- a solve over its video
def mesh_edges(rig) -> np.ndarray:
    """Unique (E, 2) vertex pairs of the rig's polygons."""
    if rig.face_indices.size == 0:
        return np.zeros((0, 2), np.int64)
    return np.unique(np.sort(polygon_edges(rig.face_indices, rig.face_offsets), axis=1), axis=0)


def front_facing_edges(rig, verts_cam: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Edges of polygons that face the camera (drops the back of the head, mouth bag, …)."""
    fi, fo = rig.face_indices, rig.face_offsets
    a, b, c = verts_cam[fi[fo[:-1]]], verts_cam[fi[fo[:-1] + 1]], verts_cam[fi[fo[:-1] + 2]]
    normal = np.cross(b - a, c - a)
    facing = (normal * a).sum(1) < 0                 # camera at the origin looking down +z
    keep = np.zeros(rig.n_vertices, bool)
    keep[fi[np.repeat(facing, np.diff(fo))]] = True
    return edges[keep[edges[:, 0]] & keep[edges[:, 1]]]


def outline_edges(rig, verts_cam: np.ndarray) -> np.ndarray:
    """The mesh's feature lines as seen from the camera: its silhouette (edges between a polygon
    facing the camera and one facing away) and the open borders of the facing part (eyes, mouth,
    the face mask's rim). Hidden lines are not removed (no depth test)."""
    fi, fo = rig.face_indices, rig.face_offsets
    if fi.size == 0:
        return np.zeros((0, 2), np.int64)
    a, b, c = verts_cam[fi[fo[:-1]]], verts_cam[fi[fo[:-1] + 1]], verts_cam[fi[fo[:-1] + 2]]
    facing = (np.cross(b - a, c - a) * a).sum(1) < 0       # camera at the origin looking down +z
    directed = polygon_edges(fi, fo)
    edge_facing = np.repeat(facing, np.diff(fo))
    edges, inverse = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    front = np.bincount(inverse, weights=edge_facing, minlength=len(edges))
    total = np.bincount(inverse, minlength=len(edges))
    silhouette = (front > 0) & (front < total)
    border = (total == 1) & (front == 1)
    return face_part(rig, edges[silhouette | border])


def face_part(rig, edges: np.ndarray) -> np.ndarray:
    """The ``edges`` of the mesh part(s) that hold the landmark vertices (the face's skin). Without
    hidden-line removal the other parts — eyeballs, teeth, the mouth socket of a rig like ICT-FaceKit —
    would draw their borders through the face; a rig without landmark vertices keeps every edge."""
    lv = rig.landmark_vertices
    if lv is None or len(edges) == 0:
        return edges
    keep = components_holding(triangulate(rig.face_indices, rig.face_offsets), rig.n_vertices, lv)
    return edges[keep[edges[:, 0]] & keep[edges[:, 1]]]


def _polyline(img, points: np.ndarray, closed: bool, colour, thickness: int = 1) -> None:
    q = np.round(np.asarray(points, np.float64) * 4).astype(np.int32)   # 2 fractional bits
    cv2.polylines(img, [q], closed, colour, thickness, cv2.LINE_AA, 2)


def landmark_contours(img, points: np.ndarray, colour, thickness: int = 1) -> None:
    """The 68 points as the face's feature lines (jaw, brows, nose, eyes, lips: :data:`GROUPS`)."""
    for first, last, closed, _ in GROUPS:
        _polyline(img, points[first:last + 1], closed, colour, thickness)


#: How :func:`render_overlay` draws the solved mesh.
MESH_STYLES = ("outline", "wireframe", "none")


def render_overlay(image, rig, weights, rvec, tvec, camera, detected=None, edges=None, caption="",
                   mesh: str = "outline"):
    """The solved face drawn over a frame: with ``mesh="outline"`` (default) the mesh's silhouette
    and open borders (:func:`outline_edges`, cyan) and the solved landmark contours (red lines:
    jaw, brows, eyes, nose, lips), so the face stays visible; ``"wireframe"`` every facing edge,
    faint. Detected landmarks are green dots (their contours faint green)."""
    if mesh not in MESH_STYLES:
        raise ValueError(f"mesh must be one of {MESH_STYLES}, got {mesh!r}")
    img = image.copy()
    if detected is not None and np.isfinite(detected).all():
        layer = img.copy()
        landmark_contours(layer, detected, (0, 255, 0))
        img = cv2.addWeighted(layer, 0.5, img, 0.5, 0)
    if rvec is not None and np.isfinite(rvec).all() and np.isfinite(weights).all():
        verts = rig.shape(weights)
        R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
        cam = verts @ R.T + np.asarray(tvec, np.float64)
        uv, _ = cv2.projectPoints(verts, np.asarray(rvec, np.float64), np.asarray(tvec, np.float64),
                                  camera.K, np.asarray(getattr(camera, "dist", np.zeros(5)), np.float64))
        uv = uv.reshape(-1, 2)
        if mesh == "wireframe":
            edges = mesh_edges(rig) if edges is None else edges
            layer = img.copy()
            lines = np.round(uv[front_facing_edges(rig, cam, edges)] * 4).astype(np.int32)
            cv2.polylines(layer, list(lines), False, (255, 220, 0), 1, cv2.LINE_AA, 2)
            img = cv2.addWeighted(layer, 0.4, img, 0.6, 0)
        elif mesh == "outline":
            lines = np.round(uv[outline_edges(rig, cam)] * 4).astype(np.int32)
            cv2.polylines(img, list(lines), False, (255, 220, 0), 1, cv2.LINE_AA, 2)
        solved = uv[rig.landmark_vertices]
        landmark_contours(img, solved, (0, 0, 255))
        for p in solved:
            cv2.circle(img, tuple(np.round(p).astype(int)), 1, (0, 0, 255), -1, cv2.LINE_AA)
    if detected is not None and np.isfinite(detected).all():
        for p in detected:
            cv2.circle(img, tuple(np.round(p).astype(int)), 2, (0, 255, 0), -1, cv2.LINE_AA)
    if caption:
        cv2.rectangle(img, (0, 0), (img.shape[1], 22), (0, 0, 0), -1)
        cv2.putText(img, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def face_crop(result, shape) -> tuple[int, int, int]:
    """One square crop (x0, y0, side) around the face over the whole take (median landmark box)."""
    h, w = shape[:2]
    lm = result.landmarks
    if lm is None or not np.isfinite(lm).any():
        side = min(h, w)
        return (w - side) // 2, (h - side) // 2, side
    lo, hi = np.nanmedian(np.nanmin(lm, axis=1), axis=0), np.nanmedian(np.nanmax(lm, axis=1), axis=0)
    centre = 0.5 * (lo + hi) - [0.0, 0.08 * (hi - lo)[1]]
    side = int(min(min(h, w), max(64, 1.9 * (hi - lo).max())))
    x0 = int(np.clip(round(centre[0] - side / 2), 0, w - side))
    y0 = int(np.clip(round(centre[1] - side / 2), 0, h - side))
    return x0, y0, side


def cell_caption(frame: int, lost: bool, err: float, names, solved: np.ndarray,
                 truth: np.ndarray | None = None, n_top: int = 3) -> list[str]:
    """A contact-sheet cell's caption lines: frame, reprojection, the strongest solved shapes and,
    when the truth is known, the true weight beside each (``jawOpen .52 (true .55)``).

    >>> cell_caption(7, False, 1.23, ["jawOpen", "eyeBlinkLeft"], np.array([0.5, 0.1]), np.array([0.55, 0.0]))
    ['#7  1.2px', 'jawOpen .50 (true .55)  eyeBlinkLeft .10 (true .00)']
    """
    if lost:
        return [f"#{frame}  LOST"]
    order = np.argsort(-np.nan_to_num(np.asarray(solved, np.float64), nan=-1.0), kind="stable")[:n_top]

    def w(x: float) -> str:
        return f"{x:.2f}".replace("0.", ".", 1) if 0 <= x < 1 else f"{x:.2f}"
    parts = [f"{names[k]} {w(solved[k])}" + (f" (true {w(truth[k])})" if truth is not None else "")
             for k in order]
    if truth is None:
        return [f"#{frame}  {err:.1f}px  " + "  ".join(parts)]
    return [f"#{frame}  {err:.1f}px", "  ".join(parts)]


def write_solve_sheet(path: Path, video: Path, rig, result, weights, n_cells: int = 12,
                      columns: int = 4, cell_width: int = 360, title: str = "",
                      truth: np.ndarray | None = None, mesh: str = "outline") -> list[int]:
    """A contact sheet of a solve: :func:`render_overlay` on evenly spaced frames of ``video``, cropped
    to the face, tiled into one PNG (atomically); returns the frame indices drawn. ``truth``
    (T, N) true weights in the result's shape order, when known: printed beside the solved ones."""
    n = result.n_frames
    picks = np.unique(np.linspace(0, n - 1, min(n_cells, n)).round().astype(int))
    wanted = {int(result.frames[i]): i for i in picks}
    edges = mesh_edges(rig) if mesh == "wireframe" else None
    cells, crop = [], None
    for frame in open_video(video).frames():
        i = wanted.get(frame.index)
        if i is None:
            continue
        lost = bool(result.lost[i])
        lines = cell_caption(frame.index, lost, result.reprojection_error_px[i], result.names, weights[i],
                             None if truth is None else truth[i], n_top=2)
        det = result.landmarks[i] if result.landmarks is not None else None
        img = render_overlay(frame.image, rig, weights[i], None if lost else result.rvecs[i],
                             None if lost else result.tvecs[i], result.camera, det, edges, mesh=mesh)
        if crop is None:
            crop = face_crop(result, img.shape)
        x0, y0, side = crop
        img = img[y0:y0 + side, x0:x0 + side]
        cell = cv2.resize(img, (cell_width, cell_width), interpolation=cv2.INTER_AREA)
        cv2.rectangle(cell, (0, 0), (cell_width, 6 + 14 * len(lines)), (0, 0, 0), -1)
        for k, line in enumerate(lines):
            cv2.putText(cell, line, (5, 14 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (255, 255, 255), 1,
                        cv2.LINE_AA)
        cells.append(cell)
        if len(cells) == len(picks):
            break
    if not cells:
        raise FacecapError(f"{video}: no frames could be read back for the contact sheet")
    h, w = cells[0].shape[:2]
    rows = -(-len(cells) // columns)
    sheet = np.full((rows * h + 30, columns * w, 3), 24, np.uint8)
    for k, cell in enumerate(cells):
        r, c = divmod(k, columns)
        sheet[30 + r * h:30 + (r + 1) * h, c * w:(c + 1) * w] = cell[:h, :w]
    cv2.putText(sheet, title, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    write_png(path, sheet)
    return sorted(wanted)
