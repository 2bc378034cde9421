"""Scan → actor rig figures: the synthetic known answer, ICT fitted to the real menpo3d james
scan (distances, landmark residuals, deformation-transfer ratios, timings), and the README
picture.

    python benchmarks/bench_scan_fit.py                     # synthetic + james figures
    python benchmarks/bench_scan_fit.py --picture docs/james_actor_fit.png
    python benchmarks/bench_scan_fit.py --ict-known-answer  # ICT face re-meshed + deformed (slow)

:func:`james_actor_rig` gives the james-fitted ICT actor rig (a synthetic "other performer" for
closed-loop benchmarks), cached under ``~/.cache/facecap`` (``$FACECAP_CACHE``) and regenerated
when the rig, the scan or the fitting code changes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.geometry.meshes import SurfaceQuery, triangulate  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.rig import Rig, _cache_dir, load_rig  # noqa: E402
from solver.actor.scan import Scan, actor_from_scan, read_scan  # noqa: E402
from solver.actor.scan_synthetic import (face_triangles, remesh_surface, smooth_field,  # noqa: E402
                                   synthetic_face_rig)

ICT = shared_data_dir() / "rigs" / "ict_facekit"
JAMES = shared_data_dir() / "scans" / "menpo3d_james"
CODE = ["solver/actor/nricp.py", "solver/actor/scan.py", "solver/actor/scan_landmarks.py",
        "solver/actor/deformation_transfer.py", "solver/geometry/meshes.py"]


def ict_rig_and_face():
    rig = load_rig(ICT, ICT / "vertex_indices.json")
    face = np.array(json.loads((ICT / "vertex_indices.json").read_text())["idx_to_fitting_verts"])
    return rig, face


def fit_james():
    """``(actor rig, report)`` of ICT fitted to the james scan (no cache)."""
    rig, face = ict_rig_and_face()
    return actor_from_scan(rig, JAMES / "james.obj", JAMES / "james.ljson", face)


def _fingerprint() -> str:
    h = hashlib.sha1()
    for p in [ICT / "generic_neutral_mesh.obj", ICT / "vertex_indices.json", JAMES / "james.obj",
              JAMES / "james.ljson"]:
        st = p.stat()
        h.update(f"{p}|{st.st_size}|{st.st_mtime_ns}".encode())
    for rel in CODE:
        h.update((ROOT / rel).read_bytes())
    return h.hexdigest()[:16]


def james_actor_rig(use_cache: bool = True) -> Rig:
    """The ICT rig fitted to the menpo3d james scan (same names/topology/landmark vertices as
    ICT), cached as ``~/.cache/facecap/james-actor-<fingerprint>.npz``."""
    cache = _cache_dir() / f"james-actor-{_fingerprint()}.npz"
    if use_cache and cache.exists():
        return Rig.load(cache)
    actor, _ = fit_james()
    if use_cache:
        actor.save(cache)
    return actor


def synthetic_known_answer() -> dict:
    """Figures of the synthetic known-answer fit (as in tests/solver/actor/test_scan_fit.py), in mm."""
    rig, face = synthetic_face_rig()
    truth = 1.05 * (rig.neutral + smooth_field(rig.neutral, 0.4, 14.0, seed=1))
    verts, tris = remesh_surface(truth[face], face_triangles(rig, face), 1500, seed=2)
    a = np.radians(20)
    R0 = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    to_scan = lambda p: 10.0 * p @ R0.T + [30.0, -50.0, 200.0]   # noqa: E731
    t0 = time.perf_counter()
    actor, rep = actor_from_scan(rig, Scan(to_scan(verts), tris), to_scan(truth[rig.landmark_vertices]), face)
    secs = time.perf_counter() - t0
    s, R, t = rep.transform
    truth_rig = s * to_scan(truth) @ R.T + t
    return _known_answer_figures(actor.neutral[face], truth_rig[face], face_triangles(rig, face), secs)


def _known_answer_figures(fitted, truth, tris, secs) -> dict:
    surf = SurfaceQuery(truth, tris).closest(fitted).distances * 10
    err = np.linalg.norm(fitted - truth, axis=1) * 10
    return dict(surface_median_mm=np.median(surf), surface_p95_mm=np.percentile(surf, 95),
                vertex_median_mm=np.median(err), vertex_p95_mm=np.percentile(err, 95), seconds=secs)


def ict_known_answer(n_points: int = 6000) -> dict:
    """ICT's own face region re-meshed (``n_points`` vertices, Delaunay), deformed by a smooth
    4 mm field, 5% larger, in mm: the fitted ICT face against the known truth, in mm."""
    rig, face = ict_rig_and_face()
    truth = 1.05 * (rig.neutral.astype(np.float64) + smooth_field(rig.neutral, 0.4, 14.0, seed=1))
    ft = face_triangles(rig, face)
    verts, tris = remesh_surface(truth[face], ft, n_points, seed=2)
    to_scan = lambda p: 10.0 * p + [3.0, -5.0, 20.0]   # noqa: E731
    t0 = time.perf_counter()
    actor, rep = actor_from_scan(rig, Scan(to_scan(verts), tris), to_scan(truth[rig.landmark_vertices]), face)
    secs = time.perf_counter() - t0
    s, R, t = rep.transform
    truth_rig = s * to_scan(truth) @ R.T + t
    return _known_answer_figures(actor.neutral[face], truth_rig[face], ft, secs)


def transfer_ratios(template: Rig, actor: Rig) -> np.ndarray:
    """Per shape: Σ|actor delta| / Σ|template delta| over the 68 landmark vertices."""
    lv = template.landmark_vertices
    num = np.linalg.norm(actor.deltas[:, lv], axis=2).sum(1)
    den = np.linalg.norm(template.deltas[:, lv], axis=2).sum(1)
    return num / np.maximum(den, 1e-12)


def picture(path: Path, template: Rig, actor: Rig, face: np.ndarray) -> None:
    """Four panels: the scan, the fitted actor neutral, the fitted face coloured by its distance
    to the scan (0–3 mm, the heat maps' green → red), the actor's jawOpen; downscaled PNG."""
    import cv2

    from solver.evaluation.heatmap import NOT_EVALUATED, error_colors, frame_points, render_mesh, view_matrix
    from solver.evaluation.figures import write_png
    from solver.actor.scan import align_scan
    from solver.actor.scan_landmarks import read_scan_landmarks

    scan = read_scan(JAMES / "james.obj")
    scan_rig = align_scan(scan, read_scan_landmarks(JAMES / "james.ljson"), template)[0].vertices
    tris = triangulate(actor.face_indices, actor.face_offsets)
    main = np.arange(14062)          # ICT face + head + sockets (the teeth etc. are hidden inside)
    keep = tris[np.isin(tris, main).all(axis=1)]
    view, size = (25.0, 5.0), (250, 316)
    framing = frame_points(scan_rig @ view_matrix(view).T, size)
    grey = lambda n: np.tile(NOT_EVALUATED, (n, 1))  # noqa: E731
    d = np.full(actor.n_vertices, np.nan)
    d[face] = SurfaceQuery(scan_rig, scan.triangles).closest(actor.neutral[face]).distances
    jaw = actor.neutral + actor.deltas[actor.names.index("jawOpen")]
    panels = [render_mesh(scan_rig, scan.triangles, grey(len(scan_rig)), view, size, framing, cull=0),
              render_mesh(actor.neutral, keep, grey(actor.n_vertices), view, size, framing),
              render_mesh(actor.neutral, keep, error_colors(d, 0.3), view, size, framing),
              render_mesh(jaw, keep, grey(actor.n_vertices), view, size, framing)]
    labels = ["james scan (mm -> cm)", "fitted ICT neutral", "distance to scan 0-3 mm", "actor jawOpen"]
    for img, text in zip(panels, labels):
        cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (30, 30, 30), 1, cv2.LINE_AA)
    write_png(path, np.concatenate(panels, axis=1))
    print(f"picture: {path} ({path.stat().st_size // 1024} KB)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--picture", type=Path, help="write the README picture here (PNG)")
    ap.add_argument("--ict-known-answer", action="store_true",
                    help="also fit ICT to its own re-meshed, deformed face (slow)")
    ap.add_argument("--no-cache", action="store_true", help="refit james even if cached")
    ap.add_argument("--picture-only", action="store_true",
                    help="only draw --picture from the cached james actor rig")
    args = ap.parse_args(argv)
    if args.picture_only:
        template, face = ict_rig_and_face()
        picture(args.picture, template, james_actor_rig(), face)
        return

    k = synthetic_known_answer()
    print("synthetic known answer (1,752-vertex face, 4 mm field, re-meshed 1,500-vertex mm scan):")
    print("  fitted face vs true surface: median {surface_median_mm:.3f} mm, p95 {surface_p95_mm:.3f} mm; "
          "vs true vertex positions: median {vertex_median_mm:.2f} mm, p95 {vertex_p95_mm:.2f} mm; "
          "{seconds:.1f} s".format(**k))
    if args.ict_known_answer:
        k = ict_known_answer()
        print("ICT known answer (face region re-meshed to 6,000 vertices, 4 mm field, mm):")
        print("  fitted face vs true surface: median {surface_median_mm:.3f} mm, p95 {surface_p95_mm:.3f} mm; "
              "vs true vertex positions: median {vertex_median_mm:.2f} mm, p95 {vertex_p95_mm:.2f} mm; "
              "{seconds:.1f} s".format(**k))

    template, face = ict_rig_and_face()
    wall, cpu = time.perf_counter(), time.process_time()
    actor, report = fit_james()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"ICT -> menpo3d james: {wall:.1f} s wall, {cpu:.1f} s CPU (wall ≫ CPU: machine shared)")
    print("  " + report.summary().replace("\n", "\n  "))
    for st in report.nricp_steps:
        print(f"  NRICP α={st.stiffness:g} β={st.landmark_weight:g}: {st.iterations} it, "
              f"{st.accepted_fraction:.0%} accepted, median {st.median_distance * 10:.2f} mm, "
              f"{st.cg_iterations} CG it, {st.seconds:.1f} s")
    ratio = transfer_ratios(template, actor)
    lo, hi = int(np.argmin(ratio)), int(np.argmax(ratio))
    print(f"  transferred / template delta at the 68 landmark vertices: {ratio.min():.2f} "
          f"({template.names[lo]}) … {ratio.max():.2f} ({template.names[hi]}), median {np.median(ratio):.2f}")
    j = template.names.index("jawOpen")
    lv = template.landmark_vertices
    print(f"  jawOpen chin (landmark 8) dy: template {template.deltas[j][lv[8], 1]:.2f} cm, "
          f"actor {actor.deltas[j][lv[8], 1]:.2f} cm")
    if not args.no_cache:
        cache = _cache_dir() / f"james-actor-{_fingerprint()}.npz"
        actor.save(cache)
        print(f"  actor rig cached: {cache} (james_actor_rig())")
    if args.picture:
        picture(args.picture, template, actor, face)


if __name__ == "__main__":
    main()
