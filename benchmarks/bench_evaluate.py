"""Speed of the evaluation and heat maps on the ICT face; optionally the quality-flag thresholds.

* evaluation: per-vertex errors of 5,000 frames (alex_rom_3 + alex_rom_4 weights on ICT-FaceKit,
  "solved" = truth + 0.05 noise) over ICT's frontal face region (7,593 vertices), mean and total
  per frame — target < 10 s;
* heat map: one PNG of one frame, two takes side by side, front and three-quarter views
  (4 renders of the 26,719-vertex head, colour bar, PNG encoding) — target < 1 s;
* nearest surface: one frame of ICT face vertices against the full ICT surface (for information).
* ``--quality``: the closed loop of ``python -m solver bench`` (σ = 2 px + 2 % outliers, facecap
  default prior) solved online; prints the distribution of the per-frame reprojection error and
  pose jumps that ``solver.evaluation.quality``'s default thresholds are read against.

    .venv/bin/python benchmarks/bench_evaluate.py [--frames 5000] [--repeat 3] [--quality]

Figures are wall-clock and CPU seconds; wall time is pessimistic when others share the 2 cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.commands import bench_cmd as B  # noqa: E402
from solver.evaluation.evaluate import default_regions, evaluate_weights  # noqa: E402
from solver.evaluation.heatmap import Panel, heatmap_figure
from solver.evaluation.figures import write_png  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.geometry.meshes import SurfaceQuery, triangulate  # noqa: E402


def timed(fn, repeat: int):
    best_wall, best_cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        best_wall, best_cpu = min(best_wall, time.perf_counter() - w), min(best_cpu, time.process_time() - c)
    return out, best_wall, best_cpu


def quality_distribution(ict, data: Path) -> None:
    from types import SimpleNamespace

    from solver.prior.terms import make_prior
    from solver.evaluation.quality import JUMP_THRESHOLD, REPROJECTION_THRESHOLD_PX, flag_frames, pose_jumps
    from solver.tracking.tracker import FaceTracker

    camera = B.bench_camera()
    scene = B.make_scene(ict, data.joinpath(*B.TEST_TAKE), camera)
    noisy = B.add_noise(scene.landmarks, 2.0, seed=1001)
    kde = B.train_kde(np.vstack([B.take_weights(data.joinpath(*p), ict)[0] for p in B.TRAIN_TAKES]), ict)
    tracker = FaceTracker(ict, camera, make_prior(kde))
    res = [tracker.step(noisy[k], float(scene.times[k])) for k in range(len(noisy))]
    r = SimpleNamespace(lost=np.array([x.lost for x in res]), frames=np.arange(len(res)), times=scene.times,
                        rvecs=np.array([x.rvec for x in res]), tvecs=np.array([x.tvec for x in res]),
                        reprojection_error_px=np.array([x.reprojection_error_px for x in res]))
    deg, cm = pose_jumps(r)
    print(f"\nquality on the closed loop ({len(res)} frames, σ = 2 px + 2 % outliers, facecap prior):")
    for name, v in (("reprojection mean px", r.reprojection_error_px), ("pose jump deg", deg), ("pose jump cm", cm)):
        v = v[np.isfinite(v)]
        print(f"  {name:<22} median {np.median(v):.3f}  99 % {np.percentile(v, 99):.3f}  "
              f"99.9 % {np.percentile(v, 99.9):.3f}  max {v.max():.3f}")
    print(f"  defaults: reprojection {REPROJECTION_THRESHOLD_PX} px, jumps {JUMP_THRESHOLD[0]}°/{JUMP_THRESHOLD[1]} cm "
          f"→ {len(flag_frames(r))} flagged frames, {int(r.lost.sum())} lost")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quality", action="store_true", help="also measure the quality-flag distributions")
    ap.add_argument("--data", help="shared data folder (default ../shared/data)")
    args = ap.parse_args(argv)

    data = Path(args.data) if args.data else shared_data_dir()
    ict = B.load_bench_rig(data)
    regions, t_reg, _ = timed(lambda: default_regions(ict), 1)
    print(f"ICT-FaceKit: {ict.n_vertices} vertices, {ict.n_shapes} shapes; regions in {t_reg:.2f} s: "
          + ", ".join(f"{k} {len(v)}" for k, v in regions.items()))

    takes = [B.take_weights(data.joinpath(*p), ict)[0] for p in (B.TRAIN_TAKES[0], B.TEST_TAKE)]
    truth = np.vstack(takes)
    truth = truth[np.arange(args.frames) % len(truth)]
    rng = np.random.default_rng(0)
    solved = np.clip(truth + rng.normal(0, 0.05, truth.shape), 0, 1)
    ev, wall, cpu = timed(lambda: evaluate_weights(ict, solved, truth, regions), args.repeat)
    _ = ev.summary()
    print(f"evaluate {args.frames} frames × {len(ev.vertices)} vertices: {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"(target < 10 s); mean face error {ev.summary()['face']['mean_cm']:.4f} cm")

    tris = triangulate(ict.face_indices, ict.face_offsets)
    k = int(np.argmax(ev.total_cm2()))

    def figure():
        panels = [[Panel(ict.shape(solved[k]), tris, ev.vertex_values(k, ict.n_vertices), "take A", "a"),
                   Panel(ict.shape(0.5 * (solved[k] + truth[k])), tris, ev.vertex_values(k, ict.n_vertices) / 2,
                         "take B", "b")]]
        return write_png("/tmp/facecap_bench_heatmap.png", heatmap_figure(panels, row_labels=[f"frame {k}"]))

    _, wall, cpu = timed(figure, args.repeat)
    print(f"heat-map PNG (2 panels × front + three-quarter): {wall:.2f} s wall, {cpu:.2f} s CPU (target < 1 s)")

    face_pts = ict.shape(truth[k])[regions["face"]]
    q, wall_b, _ = timed(lambda: SurfaceQuery(ict.shape(solved[k]), tris), 1)
    _, wall_q, cpu_q = timed(lambda: q.distance(face_pts), args.repeat)
    print(f"nearest surface, {len(face_pts)} points to the {len(tris)}-triangle ICT surface: build {wall_b:.2f} s, "
          f"query {wall_q:.2f} s wall, {cpu_q:.2f} s CPU")
    if args.quality:
        quality_distribution(ict, data)
    print("(timings are noisy: the machine's 2 cores are shared with other jobs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
