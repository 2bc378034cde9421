"""Actor-specific rig from a neutral 3D scan (the paper's "Automatic Blendshape Generation").

:func:`actor_from_scan`: the template rig's neutral is deformed onto a scan of the actor by
optimal-step non-rigid ICP (Amberg et al. 2007, :mod:`solver.actor.nricp`), then every expression is
carried over by deformation transfer (Sumner & Popović 2004, :mod:`solver.actor.deformation_transfer`).

1. The scan (OBJ of any topology — tris, quads, n-gons — and any units) and its 68 iBUG landmarks
   are read (:mod:`solver.actor.scan_landmarks`); the best similarity from the scan landmarks to the
   rig's landmark vertices checks that they are a face in iBUG order and gives the units.
2. The scan is brought into the rig's frame (units, then a rigid fit on the landmarks); the
   rig's neutral is fitted by NRICP on the face region only (``face_region``: for ICT the
   7,801 ``idx_to_fitting_verts``); the rest of the connected head (back of the head, mouth bag,
   eye sockets) follows by stiffness (:class:`solver.actor.nricp.NonRigidICP`).
3. Separate components (eyeballs, teeth, gums) follow by a **similarity** fitted to the
   displacement of the nearby head vertices (:func:`follow_components`): a similarity keeps
   each part's own shape — eyeballs stay spheres that can turn in their sockets, teeth stay
   teeth — while its uniform scale follows the surrounding tissue, so a smaller jaw gets smaller
   teeth instead of teeth poking through the lips (a rigid fit would keep the template's size,
   an affine fit would shear the eyeballs).  Layers glued to the head at rest (ICT's eyelashes,
   lacrimal fluid, eye occlusion) take the displacement of their nearest head vertices instead,
   so they stay glued (with a similarity they came 0.2–1.2 mm off the lids on james).
4. Every expression is transferred onto the fitted neutral; the result is a new :class:`Rig`
   with the same names, regions, faces and landmark vertices, in the rig's units and frame.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .deformation_transfer import transfer_rig
from ..errors import FacecapError
from ..geometry.align import umeyama
from ..geometry.meshes import SurfaceQuery, connected_components, triangulate
from .nricp import NonRigidICP, NricpStep
from ..progress import ProgressCallback, notify, span
from ..rig import Rig, read_obj
from .scan_landmarks import check_scan_landmarks, read_scan_landmarks, scan_units

#: NRICP landmark weight per iBUG point: the jaw contour (0–16) is a silhouette-like line whose
#: placement on a 3D surface varies between annotators and templates (1.4–1.8 cm off on
#: menpo3d james vs ICT after the similarity), so it pulls at half weight.
DEFAULT_LANDMARK_WEIGHTS = np.r_[np.full(17, 0.5), np.ones(51)]


@dataclass
class Scan:
    """A scan mesh: ``vertices`` (V, 3) and ``triangles`` (F, 3), in the scan's own units."""

    vertices: np.ndarray
    triangles: np.ndarray


def read_scan(source) -> Scan:
    """A :class:`Scan` from an OBJ path (polygons are fan-triangulated), a ``Scan`` or a
    ``(vertices, triangles)`` pair."""
    if isinstance(source, Scan):
        return source
    if isinstance(source, (str, os.PathLike)):
        verts, (fi, fo) = read_obj(source)
        if len(fo) < 2:
            raise FacecapError(f"{source}: the scan OBJ has no faces ('f' lines): a point cloud "
                               "cannot be fitted; export the scan as a mesh")
        try:
            tris = triangulate(fi, fo)
        except ValueError:
            raise FacecapError(f"{source}: the scan has a face with fewer than 3 corners") from None
        if tris.min() < 0 or tris.max() >= len(verts):
            raise FacecapError(f"{source}: a face refers to a vertex that does not exist")
        return Scan(verts, tris)
    verts, tris = source
    return Scan(np.asarray(verts, np.float64), np.asarray(tris, np.int64))


@dataclass
class ScanFitReport:
    """How a scan fit went.  Distances are in rig units (cm for ICT).

    ``scale`` rig units per scan unit and ``units`` the sentence saying how it was chosen;
    ``landmark_residual`` RMS of the 68 landmarks after the best similarity (before fitting) and
    ``landmark_residual_relative`` (fraction of the eye-corner distance); ``fitted_landmark_error``
    mean distance of the fitted landmark vertices to the scan landmarks; ``scan_to_fit`` /
    ``fit_to_scan``: mean, median, p95 of the distance from scan vertices covered by the face
    region to the fitted face surface, and from fitted face vertices to the scan surface;
    ``seconds`` per stage; ``nricp_steps`` the NRICP schedule as run; ``transform`` the scan → rig
    similarity ``(scale, R, t)``: ``rig_point = scale · R @ scan_point + t``.
    """

    scale: float
    units: str
    landmark_residual: float
    landmark_residual_relative: float
    fitted_landmark_error: float = float("nan")
    scan_to_fit: dict = field(default_factory=dict)
    fit_to_scan: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    nricp_steps: list[NricpStep] = field(default_factory=list)
    transform: tuple = ()

    def summary(self) -> str:
        """A few lines for people."""
        s2f, f2s = self.scan_to_fit, self.fit_to_scan
        return "\n".join([
            self.units,
            f"landmarks: RMS {self.landmark_residual:.3f} after the similarity "
            f"({self.landmark_residual_relative:.3f} of the eye-corner distance); fitted landmark "
            f"vertices {self.fitted_landmark_error:.3f} from the scan's",
            f"scan → fitted face surface: mean {s2f['mean']:.3f}, median {s2f['median']:.3f}, "
            f"p95 {s2f['p95']:.3f} ({s2f['count']} scan vertices)",
            f"fitted face → scan surface: mean {f2s['mean']:.3f}, median {f2s['median']:.3f}, "
            f"p95 {f2s['p95']:.3f} ({f2s['count']} face vertices)",
            "seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in self.seconds.items()),
        ])


def align_scan(scan: Scan, scan_landmarks: np.ndarray, rig: Rig, units=None):
    """Check the landmarks, choose the units, and bring scan + landmarks into the rig's frame.

    Returns ``(scan in rig frame, landmarks in rig frame, report)``; the rigid part is a
    Kabsch fit on the unit-scaled landmarks (the actor keeps their own size; NRICP's first,
    stiff steps then absorb the size difference to the template).
    """
    rig_lm = rig.landmark_basis()[0]
    fit = check_scan_landmarks(scan_landmarks, rig_lm)
    scale, sentence = scan_units(fit.scale, units)
    _, R, t = umeyama(scale * scan_landmarks, rig_lm, with_scale=False)
    to_rig = lambda p: scale * np.asarray(p, np.float64) @ R.T + t   # noqa: E731
    report = ScanFitReport(scale, sentence, fit.residual, fit.relative_residual,
                           transform=(scale, R, t))
    return Scan(to_rig(scan.vertices), scan.triangles), to_rig(scan_landmarks), report


def follow_components(rest: np.ndarray, fitted: np.ndarray, labels: np.ndarray,
                      moved: np.ndarray, margin: float, attached_tol: float = 1e-4) -> np.ndarray:
    """Vertices of the components not in ``moved`` (a vertex mask) carried along with it.

    A component that touches the moved mesh at rest (a vertex within ``attached_tol`` of it:
    ICT's eyelashes, lacrimal fluid and eye-occlusion layers are glued to the lid margin) takes,
    per vertex, the inverse-distance-weighted displacement of its 8 nearest moved vertices, so
    it stays glued.  Any other component (eyeballs, teeth, gums) is carried by the similarity
    (Umeyama, Gaussian-weighted) that maps the nearby moved vertices — within
    ``2·radius + margin`` of its centroid, at least its 50 nearest — from ``rest`` to
    ``fitted``; why a similarity: see the module docstring."""
    out = np.array(fitted, dtype=np.float64)
    anchor = np.where(moved)[0]
    tree = cKDTree(rest[anchor])
    for c in np.unique(labels[~moved]):
        idx = np.where(labels == c)[0]
        dist, near = tree.query(rest[idx], k=min(8, len(anchor)))
        dist, near = dist.reshape(len(idx), -1), near.reshape(len(idx), -1)
        if dist[:, 0].min() <= attached_tol:
            w = 1.0 / np.maximum(dist, 1e-9) ** 2
            shift = fitted[anchor[near]] - rest[anchor[near]]             # (n, k, 3)
            out[idx] = rest[idx] + (w[:, :, None] * shift).sum(1) / w.sum(1, keepdims=True)
            continue
        centre = rest[idx].mean(axis=0)
        reach = 2.0 * np.linalg.norm(rest[idx] - centre, axis=1).max() + margin
        near = tree.query_ball_point(centre, reach)
        if len(near) < 50:
            near = tree.query(centre, k=min(50, len(anchor)))[1]
        nb = anchor[np.asarray(near)]
        w = np.exp(-(np.linalg.norm(rest[nb] - centre, axis=1) / reach) ** 2)
        s, R, t = umeyama(rest[nb], fitted[nb], w)
        out[idx] = s * rest[idx] @ R.T + t
    return out


def _stats(d: np.ndarray) -> dict:
    if not len(d):
        return dict(mean=float("nan"), median=float("nan"), p95=float("nan"), count=0)
    return dict(mean=float(d.mean()), median=float(np.median(d)), p95=float(np.percentile(d, 95)),
                count=int(len(d)))


def fit_surface_errors(fitted: np.ndarray, face_tris: np.ndarray, face_vertices: np.ndarray,
                       scan: Scan) -> tuple[dict, dict]:
    """``(scan → fitted face surface, fitted face → scan surface)`` distance statistics.

    Only scan vertices whose closest point on the fitted face is inside it (not on its rim) are
    counted — the part of the scan the face region covers — and only face vertices whose closest
    scan point is not on the scan's rim.
    """
    face = SurfaceQuery(fitted, face_tris)
    hit = face.closest(scan.vertices)
    back = SurfaceQuery(scan.vertices, scan.triangles).closest(fitted[face_vertices])
    return (_stats(hit.distances[~hit.on_boundary]), _stats(back.distances[~back.on_boundary]))


def fit_neutral(rig: Rig, scan: Scan, scan_landmarks: np.ndarray, face_region, units=None,
                nricp: NonRigidICP | None = None, landmark_weights=None, *,
                progress: ProgressCallback | None = None) -> tuple[np.ndarray, ScanFitReport]:
    """The rig's neutral fitted to the scan (rig units and frame), and the report (no
    expressions yet).  Arguments as :func:`actor_from_scan`."""
    notify(progress, 0.0, "aligning the scan")
    times = {}
    t0 = time.perf_counter()
    face = _check_region(face_region, rig.n_vertices)
    scan_rig, lm_rig, report = align_scan(scan, scan_landmarks, rig, units)
    times["align"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    tris = triangulate(rig.face_indices, rig.face_offsets)
    labels = connected_components(tris, rig.n_vertices)
    moved = np.isin(labels, np.unique(labels[np.r_[face, rig.landmark_vertices]]))
    sub = np.where(moved)[0]
    local = -np.ones(rig.n_vertices, np.int64)
    local[sub] = np.arange(len(sub))
    sub_tris = local[tris[moved[tris].all(axis=1)]]
    rest = rig.neutral.astype(np.float64)
    weights = DEFAULT_LANDMARK_WEIGHTS if landmark_weights is None else np.asarray(landmark_weights, float)
    model = NonRigidICP() if nricp is None else nricp
    target = SurfaceQuery(scan_rig.vertices, scan_rig.triangles)
    model.fit(rest[sub], sub_tris, target, local[face], local[rig.landmark_vertices], lm_rig, weights,
              progress=span(progress, 0.05, 0.9))
    fitted = rest.copy()
    fitted[sub] = model.vertices_
    times["nricp"] = time.perf_counter() - t1

    notify(progress, 0.9, "carrying eyes and teeth along")
    t2 = time.perf_counter()
    face_radius = float(np.sqrt(((rest[face] - rest[face].mean(0)) ** 2).sum(1).mean()))
    fitted = follow_components(rest, fitted, labels, moved, margin=0.2 * face_radius,
                               attached_tol=1e-5 * face_radius)
    times["components"] = time.perf_counter() - t2

    in_face = np.zeros(rig.n_vertices, bool)
    in_face[face] = True
    report.scan_to_fit, report.fit_to_scan = fit_surface_errors(
        fitted, tris[in_face[tris].all(axis=1)], face, scan_rig)
    report.fitted_landmark_error = float(np.linalg.norm(fitted[rig.landmark_vertices] - lm_rig, axis=1).mean())
    report.nricp_steps = list(model.steps_)
    report.seconds = times
    return fitted, report


def actor_from_scan(rig: Rig, scan_obj_path, scan_landmarks, face_region, units=None,
                    nricp: NonRigidICP | None = None, landmark_weights=None, *,
                    progress: ProgressCallback | None = None) -> tuple[Rig, ScanFitReport]:
    """An actor-specific rig from a neutral scan: NRICP of the neutral, deformation transfer
    of every expression.

    Parameters
    ----------
    rig : the template rig, with 68 landmark vertices (iBUG order).
    scan_obj_path : the scan OBJ (any topology and units), or a :class:`Scan`.
    scan_landmarks : the scan's 68 iBUG landmarks: a ``.ljson`` / JSON path or an array of
        (68, 3) points or 68 scan vertex indices (:func:`solver.actor.scan_landmarks.read_scan_landmarks`).
    face_region : indices of the rig vertices fitted to the scan (ICT: ``idx_to_fitting_verts``).
    units : the scan's units ("mm", "cm", "m", "in" or rig units per scan unit); default from
        the landmark similarity (:func:`solver.actor.scan_landmarks.scan_units`).
    nricp : a configured :class:`solver.actor.nricp.NonRigidICP` (default parameters otherwise).
    landmark_weights : (68,) NRICP landmark weights (default :data:`DEFAULT_LANDMARK_WEIGHTS`).
    progress : optional ``progress(fraction, message)``, called at every NRICP stiffness step and
        transferred shape (it may raise to stop the fit; :mod:`solver.progress`).

    Returns
    -------
    (actor rig, :class:`ScanFitReport`).  The menpo3d james scan onto ICT (units mm, found):
    see ``benchmarks/bench_scan_fit.py`` for the distances and timings.
    """
    t0 = time.perf_counter()
    if rig.landmark_vertices is None:
        raise FacecapError("the rig has no landmark vertices: load it with its 68 iBUG landmark "
                           "vertex indices (e.g. ICT's vertex_indices.json)")
    check_template_for_scan(rig)
    notify(progress, 0.0, "reading the scan")
    scan = read_scan(scan_obj_path)
    landmarks = read_scan_landmarks(scan_landmarks, scan.vertices)
    t_read = time.perf_counter() - t0
    fitted, report = fit_neutral(rig, scan, landmarks, face_region, units, nricp, landmark_weights,
                                 progress=span(progress, 0.02, 0.7))
    t1 = time.perf_counter()
    actor = transfer_rig(rig, fitted, span(progress, 0.7, 1.0))
    report.seconds = {"read": t_read, **report.seconds,
                      "transfer": time.perf_counter() - t1, "total": time.perf_counter() - t0}
    notify(progress, 1.0, "actor rig from the scan")
    return actor, report


def check_template_for_scan(rig: Rig, source="the template rig") -> None:
    """Before any fitting: the template has polygons (deformation transfer moves its triangles;
    without them the fit would fail only after the whole NRICP) and at least one shape."""
    if len(rig.face_offsets) < 2 or len(rig.face_indices) == 0:
        raise FacecapError(f"{source} has no faces (polygons): transferring its expressions onto the "
                           "scan needs them; give the rig as an OBJ set or a .npz written with its faces")
    if rig.n_shapes == 0:
        raise FacecapError(f"{source} has no shapes to transfer")


def _check_region(face_region, n_vertices: int) -> np.ndarray:
    if face_region is None:
        raise FacecapError("no face region given: pass the indices of the rig vertices to fit "
                           "to the scan (for ICT: idx_to_fitting_verts of vertex_indices.json)")
    idx = np.unique(np.asarray(face_region, dtype=np.int64).ravel())
    if len(idx) < 100 or idx.min() < 0 or idx.max() >= n_vertices:
        raise FacecapError(f"face region: expected at least 100 vertex indices in [0, {n_vertices}), "
                           f"got {len(idx)} in [{idx.min() if len(idx) else '-'}, "
                           f"{idx.max() if len(idx) else '-'}]")
    return idx
