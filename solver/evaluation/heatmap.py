"""Per-vertex error heat maps as PNG (OpenCV + NumPy only; no Blender, no matplotlib).

The paper's heat maps read each vertex's error, scaled to 0..1, through a colour gradient from
green (0) to red (1). Here the gradient is green → yellow → red (:func:`error_colors`), one scale
``vmax`` (cm) is shared by every panel of a figure and shown on a colour bar labelled in cm, and
vertices outside the evaluated region are grey.

Rendering (:func:`render_mesh`) is an orthographic, z-buffered rasteriser with Gouraud shading:
per-vertex colours times a two-sided Lambert term, interpolated barycentrically; back faces of a
consistently wound mesh are culled; ``supersample`` renders larger and reduces with
``cv2.INTER_AREA`` (anti-aliasing). It is hand-written (vectorised NumPy: all triangles'
bounding-box pixels at once, depth test with ``np.maximum.at``) because OpenCV draws only flat 2D
polygons without a depth buffer and no other renderer is a dependency.

>>> import numpy as np
>>> error_colors(np.array([0.0, 0.5, 1.0, np.nan]), vmax=1.0).round(2).tolist()[0]
[0.2, 0.75, 0.1]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np


from ..geometry.meshes import vertex_normals

# Gradient anchors in BGR, 0..1: green at 0, yellow at 0.5, red at 1.
_GREEN, _YELLOW, _RED = np.array([0.20, 0.75, 0.10]), np.array([0.10, 0.90, 1.00]), np.array([0.10, 0.10, 0.85])
NOT_EVALUATED = np.array([0.78, 0.78, 0.78])   # grey for vertices outside the region
VIEWS = {"front": (0.0, 0.0), "three-quarter": (-35.0, 0.0)}   # (yaw, pitch) in degrees
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def gradient(t: np.ndarray) -> np.ndarray:
    """Colours (..., 3) BGR 0..1 for ``t`` in [0, 1] (clipped): green → yellow → red."""
    t = np.clip(np.asarray(t, np.float64), 0.0, 1.0)[..., None]
    low = _GREEN + (_YELLOW - _GREEN) * (2 * t)
    high = _YELLOW + (_RED - _YELLOW) * (2 * t - 1)
    return np.where(t < 0.5, low, high)


def error_colors(values: np.ndarray, vmax: float) -> np.ndarray:
    """Per-vertex colours (V, 3) BGR 0..1: ``values / vmax`` through :func:`gradient`, NaN grey."""
    v = np.asarray(values, np.float64)
    out = gradient(np.nan_to_num(v / max(float(vmax), 1e-12)))
    out[~np.isfinite(v)] = NOT_EVALUATED
    return out


def nice_vmax(values: np.ndarray, percentile: float = 99.0) -> float:
    """A round colour-scale maximum covering ``percentile`` % of the finite values."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    top = float(np.percentile(v, percentile)) if v.size else 1.0
    if top <= 0:
        return 1.0
    mag = 10 ** math.floor(math.log10(top))
    return float(next(m * mag for m in (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10) if m * mag >= top))


def view_matrix(view: str | tuple[float, float]) -> np.ndarray:
    """Rotation (3, 3) taking model space (+y up, +z towards the viewer) into the view."""
    yaw, pitch = VIEWS[view] if isinstance(view, str) else view
    a, b = math.radians(yaw), math.radians(pitch)
    Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    return Rx @ Ry


@dataclass
class Framing:
    """Orthographic framing: model point ``p`` (view space) → pixel ``(p − centre)·scale`` + half size."""

    centre: np.ndarray
    scale: float


def frame_points(points_view: np.ndarray, size: tuple[int, int], margin: float = 0.06) -> Framing:
    """The framing that fits ``points_view`` (P, 3; view space) into ``size`` = (width, height)."""
    lo, hi = points_view[:, :2].min(0), points_view[:, :2].max(0)
    extent = np.maximum(hi - lo, 1e-9)
    scale = float(min(size[0] / extent[0], size[1] / extent[1]) * (1 - 2 * margin))
    return Framing(np.r_[(lo + hi) / 2, 0.0], scale)


def _box(n: np.ndarray) -> np.ndarray:
    """Box sizes to group triangles by: exact up to 16 pixels, then the next power of two."""
    n = np.maximum(n, 1)
    return np.where(n <= 16, n, 1 << np.ceil(np.log2(n)).astype(np.int64)).astype(np.int64)


def rasterize(uv: np.ndarray, depth: np.ndarray, triangles: np.ndarray, colors: np.ndarray,
              width: int, height: int, background=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Z-buffered Gouraud fill: image (height, width, 3) float 0..1; nearer = larger ``depth``.

    ``uv`` (V, 2) pixel coordinates (pixel centres at integers), ``colors`` (V, 3). Barycentric
    coordinates, depth and colour are affine in the pixel position, so each triangle gets affine
    coefficients once; triangles are grouped by bounding-box size (powers of two) and each group
    is evaluated on its boxes by broadcasting.
    """
    tri = np.asarray(triangles, np.int64)
    p = np.asarray(uv, np.float64)[tri]                           # (F, 3, 2)
    lo = np.maximum(np.floor(p.min(1)).astype(np.int64), 0)
    hi = np.minimum(np.ceil(p.max(1)).astype(np.int64), [width - 1, height - 1])
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    keep = (hi >= lo).all(1) & (np.abs(area) > 1e-12)
    tri, p, lo, hi, e1, e2, area = tri[keep], p[keep], lo[keep], hi[keep], e1[keep], e2[keep], area[keep]
    img = np.empty((height * width, 3))
    img[:] = background
    if not len(tri):
        return img.reshape(height, width, 3)
    # b1 = a1·x + c1·y + d1, b2 likewise, relative to the box corner; b0 = 1 − b1 − b2
    a1, c1 = e2[:, 1] / area, -e2[:, 0] / area
    a2, c2 = -e1[:, 1] / area, e1[:, 0] / area
    rx, ry = lo[:, 0] - p[:, 0, 0], lo[:, 1] - p[:, 0, 1]
    d1, d2 = a1 * rx + c1 * ry, a2 * rx + c2 * ry
    a1, c1, d1, a2, c2, d2 = (c.astype(np.float32) for c in (a1, c1, d1, a2, c2, d2))
    size = np.stack([_box(hi[:, 0] - lo[:, 0] + 1), _box(hi[:, 1] - lo[:, 1] + 1)], 1)
    key = size[:, 0] * 65536 + size[:, 1]
    order = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.diff(key[order])) + 1
    big = int(size.max())
    oy_all, ox_all = np.divmod(np.arange(big * big, dtype=np.int64), big)
    pix_all, z_all, tri_all, b1_all, b2_all = [], [], [], [], []
    z0 = np.asarray(depth, np.float64)[tri]                         # (F, 3) corner depths
    for g in np.split(order, bounds):
        bw, bh = int(size[g[0], 0]), int(size[g[0], 1])
        sel = (ox_all < bw) & (oy_all < bh)
        oxi, oyi = ox_all[sel], oy_all[sel]
        ox, oy = oxi[None].astype(np.float32), oyi[None].astype(np.float32)
        b1 = a1[g, None] * ox + c1[g, None] * oy + d1[g, None]     # (G, bw·bh)
        b2 = a2[g, None] * ox + c2[g, None] * oy + d2[g, None]
        eps = np.float32(1e-6)
        inside = (b1 >= -eps) & (b2 >= -eps) & (b1 + b2 <= 1 + eps)
        if bw > 16 or bh > 16:   # power-of-two boxes reach past the bounding box (and the image)
            inside &= (ox <= (hi[g, 0] - lo[g, 0])[:, None]) & (oy <= (hi[g, 1] - lo[g, 1])[:, None])
        rows, cols = np.nonzero(inside)
        gi = g[rows]
        bb1, bb2 = b1[rows, cols], b2[rows, cols]
        z_all.append(z0[gi, 0] + bb1 * (z0[gi, 1] - z0[gi, 0]) + bb2 * (z0[gi, 2] - z0[gi, 0]))
        pix_all.append((lo[gi, 1] + oyi[cols]) * width + lo[gi, 0] + oxi[cols])
        tri_all.append(gi)
        b1_all.append(bb1)
        b2_all.append(bb2)
    pix, z = np.concatenate(pix_all), np.concatenate(z_all)
    zbuf = np.full(height * width, -np.inf)
    np.maximum.at(zbuf, pix, z)
    win = np.flatnonzero(z >= zbuf[pix])
    t = tri[np.concatenate(tri_all)[win]]
    b1, b2 = np.concatenate(b1_all)[win, None], np.concatenate(b2_all)[win, None]
    col = np.asarray(colors, np.float32)
    c0 = col[t[:, 0]]
    img[pix[win]] = c0 + b1 * (col[t[:, 1]] - c0) + b2 * (col[t[:, 2]] - c0)
    return img.reshape(height, width, 3)


def orientation(vertices: np.ndarray, triangles: np.ndarray) -> int:
    """+1 if the triangles are wound consistently with normals pointing outwards, −1 if
    consistently inwards, 0 if the winding is inconsistent (then nothing may be culled)."""
    t = np.asarray(triangles, np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    key = lo * (int(e.max()) + 1) + hi
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    balance = np.zeros(len(uniq), np.int64)
    np.add.at(balance, inv.ravel(), np.where(e[:, 0] < e[:, 1], 1, -1))
    if np.any(balance[counts == 2] != 0) or np.any(counts > 2):
        return 0                                        # an edge used twice in one direction
    v = np.asarray(vertices, np.float64)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    centre = v[np.unique(t)].mean(0)
    return 1 if np.einsum("ij,ij->", v[t].mean(1) - centre, n) >= 0 else -1


def render_mesh(vertices: np.ndarray, triangles: np.ndarray, colors: np.ndarray, view="front",
                size: tuple[int, int] = (320, 400), framing: Framing | None = None,
                supersample: int = 1, background=(1.0, 1.0, 1.0), cull: int | None = None,
                normals: np.ndarray | None = None) -> np.ndarray:
    """Shaded render (height, width, 3) uint8 BGR of a coloured mesh from ``view``.

    ``framing`` (from :func:`frame_points` in the same view) keeps panels comparable; default: fit
    the mesh. ``supersample`` > 1 renders that many times larger and reduces (anti-aliased edges;
    the cost grows with its square). ``cull``: the mesh's :func:`orientation` (computed if ``None``); back faces of a
    consistently wound mesh are skipped (they are hidden, or seen only through holes).
    ``normals``: model-space vertex normals, if already known.
    """
    R = view_matrix(view)
    v = np.asarray(vertices, np.float64) @ R.T
    triangles = np.asarray(triangles, np.int64)
    if cull is None:
        cull = orientation(vertices, triangles)
    if cull:
        t = triangles
        nz = ((v[t[:, 1], 0] - v[t[:, 0], 0]) * (v[t[:, 2], 1] - v[t[:, 0], 1])
              - (v[t[:, 1], 1] - v[t[:, 0], 1]) * (v[t[:, 2], 0] - v[t[:, 0], 0]))
        front = triangles[cull * nz > 0]
    else:
        front = triangles
    if framing is None:
        framing = frame_points(v[np.unique(triangles)], size)
    W, H = size[0] * supersample, size[1] * supersample
    s = framing.scale * supersample
    uv = np.column_stack([(v[:, 0] - framing.centre[0]) * s + (W - 1) / 2,
                          -(v[:, 1] - framing.centre[1]) * s + (H - 1) / 2])
    normals = vertex_normals(v, triangles) if normals is None else np.asarray(normals) @ R.T
    light = np.array([-0.35, 0.45, 1.0]) / np.linalg.norm([-0.35, 0.45, 1.0])
    shade = 0.3 + 0.7 * np.abs(normals @ light)                  # two-sided Lambert
    img = rasterize(uv, v[:, 2], front, np.asarray(colors, np.float64) * shade[:, None], W, H, background)
    img = cv2.resize(img.astype(np.float32), (size[0], size[1]), interpolation=cv2.INTER_AREA)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def colour_bar(height: int, vmax: float, width: int = 92, label: str = "error (cm)", ticks: int = 5) -> np.ndarray:
    """A vertical colour bar (height, width, 3) uint8 from 0 (bottom) to ``vmax`` cm (top)."""
    img = np.full((height, width, 3), 255, np.uint8)
    top, bottom, x0, x1 = 28, height - 30, 8, 28
    t = np.linspace(1, 0, bottom - top)[:, None]
    strip = (gradient(t) * 255).astype(np.uint8)                 # (h, 1, 3)
    img[top:bottom, x0:x1] = strip
    cv2.rectangle(img, (x0, top), (x1 - 1, bottom - 1), (80, 80, 80), 1)
    cv2.putText(img, label, (2, 16), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(ticks):
        y = int(round(bottom - 1 - k * (bottom - top - 1) / (ticks - 1)))
        cv2.line(img, (x1, y), (x1 + 4, y), (0, 0, 0), 1)
        cv2.putText(img, f"{vmax * k / (ticks - 1):.2f}", (x1 + 7, y + 4), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    gy = height - 16
    img[gy - 6:gy + 4, x0:x1] = (NOT_EVALUATED * 255).astype(np.uint8)
    cv2.putText(img, "not eval.", (x1 + 4, gy + 3), _FONT, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


@dataclass
class Panel:
    """One mesh to show: ``values`` (V,) per-vertex error in cm (NaN = not evaluated)."""

    vertices: np.ndarray
    triangles: np.ndarray
    values: np.ndarray
    title: str = ""
    subtitle: str = ""


def _text(img: np.ndarray, text: str, y: int, scale: float = 0.45) -> None:
    (w, _), _ = cv2.getTextSize(text, _FONT, scale, 1)
    cv2.putText(img, text, (max(2, (img.shape[1] - w) // 2), y), _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)


def heatmap_figure(rows: Sequence[Sequence[Panel]], vmax: float | None = None,
                   views: Sequence[str] = ("front", "three-quarter"), panel_size: tuple[int, int] = (260, 330),
                   row_labels: Sequence[str] | None = None, title: str = "", supersample: int = 1) -> np.ndarray:
    """A grid figure (uint8 BGR): one row per entry of ``rows``, each panel drawn in every view,
    one colour scale (``vmax`` cm, default :func:`nice_vmax` of all values) and a colour bar."""
    if not rows or not rows[0]:
        raise ValueError("heatmap_figure needs at least one panel")
    if vmax is None:
        vmax = nice_vmax(np.concatenate([np.ravel(p.values) for r in rows for p in r]))
    first = rows[0][0]
    region = np.isfinite(first.values)
    pts = first.vertices[region] if region.any() else first.vertices
    framings = {v: frame_points(np.asarray(pts, np.float64) @ view_matrix(v).T, panel_size) for v in views}
    head, foot, left = 22, 20, 26 if row_labels else 0
    cell_w, cell_h = panel_size[0], panel_size[1] + head + foot
    n_cols = max(len(r) for r in rows) * len(views)
    out = np.full((len(rows) * cell_h + (30 if title else 0), left + n_cols * cell_w + 96, 3), 255, np.uint8)
    y0 = 30 if title else 0
    topo: dict = {}
    if title:
        _text(out, title, 20, 0.55)
    for i, row in enumerate(rows):
        for j, panel in enumerate(row):
            colors = error_colors(panel.values, vmax)
            key = (id(panel.triangles), hash(np.isfinite(panel.values).tobytes()))
            if key not in topo:   # panels of one mesh share the visible triangles and winding
                tris = _visible_triangles(panel)
                topo[key] = (tris, orientation(panel.vertices, tris))
            tris, cull = topo[key]
            normals = vertex_normals(panel.vertices, tris)
            for k, view in enumerate(views):
                cell = np.full((cell_h, cell_w, 3), 255, np.uint8)
                cell[head:head + panel_size[1]] = render_mesh(panel.vertices, tris, colors, view, panel_size,
                                                              framings[view], supersample, cull=cull,
                                                              normals=normals)
                if k == 0 or len(views) == 1:
                    _text(cell, panel.title, 15)
                if k == len(views) - 1 or len(views) == 1:
                    _text(cell, panel.subtitle, cell_h - 6, 0.4)
                x = left + (j * len(views) + k) * cell_w
                out[y0 + i * cell_h:y0 + (i + 1) * cell_h, x:x + cell_w] = cell
        if row_labels:
            lab = np.full((22, cell_h, 3), 255, np.uint8)
            _text(lab, row_labels[i], 15, 0.45)
            out[y0 + i * cell_h:y0 + (i + 1) * cell_h, :22] = np.rot90(lab)
    bar = colour_bar(min(out.shape[0] - y0, 360), vmax)
    out[y0:y0 + bar.shape[0], -bar.shape[1] + 4:] = bar[:, :bar.shape[1] - 4]
    return out


def _visible_triangles(panel: Panel) -> np.ndarray:
    """Triangles of the mesh pieces (connected components) that hold evaluated vertices, so
    interior parts (eyeballs, teeth, mouth bag of a full head) do not hide the skin."""
    from .evaluate import _components

    tris = np.asarray(panel.triangles, np.int64)
    region = np.isfinite(panel.values)
    if not region.any() or not len(tris):
        return tris
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]]])
    lab = _components(len(panel.vertices), edges)
    keep = np.isin(lab[tris[:, 0]], np.unique(lab[region]))
    return tris[keep]


