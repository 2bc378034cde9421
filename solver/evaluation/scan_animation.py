"""A textured face scan moved in 3D by a rig's expressions and head rotation, rendered to video.

The other faces of ``benchmarks/bench_real.py`` are photos (or a frontal render) warped in 2D by the
rig's projected landmark motion: their skin never changes its shading, the head only turns in the
image plane, and the mouth opens by stretching the lips. Here the scan itself is animated:

1. **The rig laid onto the scan** (:func:`scan_expressions`): a similarity from the rig's 68
   landmark vertices onto the scan's 68 3D landmarks, then a thin-plate spline through the
   landmarks' residuals, puts the rig's skin (the connected part of its mesh that holds the
   landmark vertices: face, head and neck, not eyeballs or teeth) onto the scan.
2. **Each scan vertex moves as the rig's skin next to it**: the inverse-distance mean of the
   expression deltas of its :data:`NEIGHBOURS` nearest placed rig vertices (a KD-tree), carried into
   the scan's frame by the similarity. (Taking a mouth vertex's neighbours only from its own side
   of the lip line changed 5 of the james scan's 6,393 vertices and no rendered pixel worth
   seeing, so the plain nearest neighbours are kept.)
3. **Rendered** (:func:`render_scan_frames`) with the project's textured rasteriser
   (:func:`solver.evaluation.render_scan.render_textured`: per-pixel texture, Lambert shading from
   the moved surface's normals) under a per-frame head rotation about a point behind the eyes; the
   true landmarks are the scan's landmarks moved by the rig's landmark-vertex deltas, projected with
   the same matrix. An opening mouth gets a dark interior and shutting eyes get lids, as the 2D
   warp's do (:func:`~solver.evaluation.synth_video.darken_open_mouth`,
   :func:`~solver.evaluation.synth_video.shade_closed_eyelids`): a closed-mouth, open-eyed scan has
   neither.

Hand-written because no library carries blendshapes onto a differently meshed surface; the fit is
a similarity (:func:`solver.geometry.align.umeyama`) and SciPy's ``RBFInterpolator`` and
``cKDTree``. The projection is a pinhole of a given focal length (``bench_real.py``'s
``james_3d``: 640 px) or orthographic, like :func:`~solver.evaluation.render_scan.scan_photo`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..errors import FacecapError
from ..geometry.align import umeyama
from .render_scan import TexturedMesh, project, render_textured, rotation_ypr, scan_view

#: Rig vertices whose deltas each scan vertex averages.
NEIGHBOURS = 4
#: The head turns about a point this far behind the eye midpoint (inter-ocular distances).
PIVOT_DEPTH = 1.0


@dataclass
class ScanExpressions:
    """A scan with per-vertex expression deltas: ``deltas`` (N, V, 3) and ``landmark_deltas``
    (N, 68, 3) in the scan's units, in the order of the rig's ``names``."""

    mesh: TexturedMesh
    landmarks: np.ndarray
    deltas: np.ndarray
    landmark_deltas: np.ndarray
    names: list[str]

    def shape(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3), landmarks (68, 3)) of the scan at ``weights`` (N,)."""
        w = np.asarray(weights, np.float64)
        return (self.mesh.vertices + np.tensordot(w, self.deltas, axes=1),
                self.landmarks + np.tensordot(w, self.landmark_deltas, axes=1))


def skin_vertices(rig) -> np.ndarray:
    """Indices of the rig's vertices in the connected part of its mesh that holds its landmark
    vertices (the skin: face, head, neck; not separate eyeballs, teeth or mouth socket)."""
    from ..geometry.meshes import components_holding, triangulate

    tris = triangulate(rig.face_indices, rig.face_offsets)
    return np.flatnonzero(components_holding(tris, rig.n_vertices, rig.landmark_vertices))


def scan_expressions(mesh: TexturedMesh, landmarks3d: np.ndarray, rig,
                     neighbours: int = NEIGHBOURS) -> ScanExpressions:
    """The rig's expressions carried onto the scan (module docstring, steps 1–2).

    ``landmarks3d`` (68, 3): the scan's iBUG landmarks in its own units; ``rig`` needs landmark
    vertices. Returns the scan with per-vertex deltas for every shape of the rig.
    """
    from scipy.interpolate import RBFInterpolator
    from scipy.spatial import cKDTree

    if rig.landmark_vertices is None:
        raise FacecapError("the rig has no landmark vertices: pass its 68 landmark vertex indices")
    L = np.asarray(landmarks3d, np.float64)
    if L.shape != (68, 3) or not np.isfinite(L).all():
        raise FacecapError(f"the scan needs 68 finite 3D landmarks, got shape {L.shape}")
    lm = np.asarray(rig.landmark_vertices)
    rig_lm = rig.neutral[lm].astype(np.float64)
    s, R, t = umeyama(rig_lm, L)
    skin = skin_vertices(rig)
    placed_lm = s * rig_lm @ R.T + t
    spline = RBFInterpolator(placed_lm, L - placed_lm, kernel="thin_plate_spline")
    placed = s * rig.neutral[skin].astype(np.float64) @ R.T + t
    placed = placed + spline(placed)
    D = s * np.einsum("nvc,dc->nvd", rig.deltas[:, skin].astype(np.float64), R)   # s·R·δ per vertex

    V = mesh.vertices
    iod = float(np.linalg.norm(L[45] - L[36]))
    dist, idx = cKDTree(placed).query(V, k=neighbours)
    w = 1.0 / np.maximum(dist, 1e-9 * iod)
    w /= w.sum(1, keepdims=True)
    deltas = np.einsum("vk,nvkc->nvc", w, D[:, idx]).astype(np.float32)
    landmark_deltas = s * np.einsum("nvc,dc->nvd", rig.deltas[:, lm].astype(np.float64), R)
    return ScanExpressions(mesh, L, deltas, landmark_deltas, list(rig.names))


def render_scan_frames(expr: ScanExpressions, texture: np.ndarray, weights: np.ndarray,
                       head_ypr: np.ndarray | None = None, size: tuple[int, int] = (640, 480),
                       iod: float = 110.0, eyelids: bool = True, focal: float | None = None
                       ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(frame BGR uint8, landmarks (68, 2))`` per row of ``weights`` (T, N): the scan at those
    weights, turned by ``head_ypr`` (T, 3) radians (yaw, pitch, roll; None: still) about a point
    :data:`PIVOT_DEPTH` behind the eyes, framed by :func:`~solver.evaluation.render_scan.scan_view`
    and seen through a pinhole of ``focal`` pixels (None: orthographic)."""
    from .synth_video import darken_open_mouth, eye_gaps, inner_lip_gap, lid_colours, shade_closed_eyelids

    W = np.asarray(weights, np.float64)
    if W.ndim != 2 or W.shape[1] != len(expr.names):
        raise FacecapError(f"weights must be (T, {len(expr.names)}), got {W.shape}")
    head = np.zeros((len(W), 3)) if head_ypr is None else np.asarray(head_ypr, np.float64)
    if head.shape != (len(W), 3):
        raise FacecapError(f"head_ypr must be ({len(W)}, 3) yaw, pitch, roll per frame, got {head.shape}")
    L = expr.landmarks
    level, scale, rest_centre = scan_view(L, size, iod)
    pivot = 0.5 * (L[36] + L[45]) - level.T @ np.array([0.0, 0.0, PIVOT_DEPTH * np.linalg.norm(L[45] - L[36])])
    rest = project(L, level, scale, rest_centre, size, focal)
    rest_gap, rest_eyes = inner_lip_gap(rest), eye_gaps(rest)
    skin = (lid_colours(render_textured(expr.mesh, texture, level, scale, rest_centre, size, focal=focal), rest)
            if eyelids else None)
    for w, (yaw, pitch, roll) in zip(W, head):
        verts, lms = expr.shape(w)
        R = rotation_ypr(yaw, pitch, roll) @ level
        # the head turned about the pivot: R·(x − centre) = H·level·(x − pivot) + level·(pivot − rest_centre)
        centre = pivot - R.T @ (level @ (pivot - rest_centre))
        mesh = TexturedMesh(verts, expr.mesh.uvs, expr.mesh.faces, expr.mesh.face_uvs)
        frame = render_textured(mesh, texture, R, scale, centre, size, focal=focal).astype(np.float32)
        pts = project(lms, R, scale, centre, size, focal)
        darken_open_mouth(frame, pts, rest_gap, iod)
        if eyelids:
            shade_closed_eyelids(frame, pts, rest_eyes, skin)
        yield np.clip(frame + 0.5, 0, 255).astype(np.uint8), pts
