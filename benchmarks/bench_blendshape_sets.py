"""Blendshape-set comparison (paper, "Comparison with reduced Blendshape Set"), closed loop.

One take, three shape sets of a face, each solved without and with facecap's default prior, all
evaluated on the same ground truth: the full ICT-FaceKit geometry of the take.

* Take and noise exactly as ``python -m solver bench`` at σ = 2 px: ``alex_rom_4`` drives the full
  ICT rig (53 shapes), the bench's camera and head motion, 2 px Gaussian noise + 2 % outliers of
  10 px (seed 1001, the bench's σ = 2 px seed).
* Sets: **ICT full** (53 shapes); **ICT L/R merged** (each ``_L``/``_R`` pair replaced by one shape
  moving both sides, 33 shapes; weights of the training takes mapped by the mean of the two sides);
  the procedural **sample head** (``sample_scenes.sample_rig.make_sample_rig``: 52 ARKit shapes on
  a different, stylised face; landmarks still come from the ICT face).
* Prior: none, or facecap's default (``solver.prior.terms.make_prior``) trained per set on the bench's
  training takes (alex_rom_3 + JMTechArt) mapped onto that set.
* Metrics (``solver.evaluation.evaluate``) over ICT's frontal face without its outer ring, and its mouth/jaw
  and eye regions: **per vertex** for the ICT sets (same topology: ``‖x̂_v − x_v‖``); **nearest
  surface** (each ground-truth vertex's exact distance to the solved surface) for every set,
  every ``--surface-every``-th frame, the sample head after one similarity (Umeyama) from its 68
  neutral landmark vertices to ICT's. ``covered`` = the face vertices within 1 cm of the sample
  head's neutral surface (where the two faces agree at rest). A "neutral" row (all weights 0)
  shows each face's error floor.

    .venv/bin/python benchmarks/bench_blendshape_sets.py [--frames N] [--surface-every 20]
        [--figure docs/heatmap_prior.png]

``--figure`` also writes the README figure: a smile frame and a jaw-open frame of the take, ICT
full set without prior vs facecap default, one colour scale, totals in the captions.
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

from sample_scenes.sample_rig import make_sample_rig  # noqa: E402
from solver.commands import bench_cmd as B  # noqa: E402
from solver.evaluation.evaluate import default_regions, evaluate_meshes, evaluate_weights  # noqa: E402
from solver.geometry.align import umeyama  # noqa: E402
from solver.names import shape_key  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.prior.terms import make_prior  # noqa: E402
from solver.rig import Rig  # noqa: E402
from solver.geometry.meshes import SurfaceQuery, triangulate  # noqa: E402


def merge_sides(rig: Rig) -> Rig:
    """The rig with every ``X_L``/``X_R`` pair replaced by one shape ``X`` = both deltas."""
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(rig.names):
        base = n[:-2] if shape_key(n)[1] and n[-2:] in ("_L", "_R") else n
        groups.setdefault(base, []).append(i)
    names = list(groups)
    deltas = np.stack([rig.deltas[idx].sum(0) for idx in groups.values()])
    return Rig(rig.neutral, deltas, names, rig.landmark_vertices, None, rig.face_indices, rig.face_offsets)


def similar_rig(rig: Rig, target: Rig) -> Rig:
    """``rig`` moved by the similarity that best maps its landmark vertices onto ``target``'s."""
    s, R, t = umeyama(rig.neutral[rig.landmark_vertices], target.neutral[target.landmark_vertices])
    neutral = s * rig.neutral.astype(np.float64) @ R.T + t
    deltas = s * rig.deltas.astype(np.float64) @ R.T
    return Rig(neutral, deltas, rig.names, rig.landmark_vertices, list(rig.regions), rig.face_indices, rig.face_offsets)


def face_patch(rig: Rig, vertices: np.ndarray, rings: int = 2) -> Rig:
    """``rig`` with only the polygons within ``rings`` edge rings of ``vertices`` (the solved surface
    the ground-truth face is measured against; the back of the head, teeth and eyeballs cannot be
    nearest to a face vertex and only cost time)."""
    fi, fo = rig.face_indices.astype(np.int64), rig.face_offsets.astype(np.int64)
    poly = np.repeat(np.arange(len(fo) - 1), np.diff(fo))
    near = np.zeros(rig.n_vertices, bool)
    near[vertices] = True
    for _ in range(rings):
        touched = np.zeros(len(fo) - 1, bool)
        np.logical_or.at(touched, poly, near[fi])
        near[fi[touched[poly]]] = True
    inside = np.ones(len(fo) - 1, bool)
    np.logical_and.at(inside, poly, near[fi])
    sel = inside[poly]
    sizes = np.diff(fo)[inside]
    return Rig(rig.neutral, rig.deltas, rig.names, rig.landmark_vertices, list(rig.regions),
               fi[sel].astype(np.int32), np.r_[0, np.cumsum(sizes)].astype(np.int32))


class LazyShapes:
    """``rig.shape(weights[t])`` on demand (the take's full meshes would need gigabytes)."""

    def __init__(self, rig: Rig, weights: np.ndarray) -> None:
        self.rig, self.weights = rig, weights

    def __len__(self) -> int:
        return len(self.weights)

    def __getitem__(self, t: int) -> np.ndarray:
        return self.rig.shape(self.weights[t])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=0, help="first N frames of the take (0 = all 3,809)")
    ap.add_argument("--surface-every", type=int, default=20, help="nearest-surface metric every k-th frame")
    ap.add_argument("--figure", help="also write the README heat-map figure here (PNG)")
    ap.add_argument("--data", help="shared data folder (default ../shared/data)")
    args = ap.parse_args(argv)

    data = Path(args.data) if args.data else shared_data_dir()
    ict = B.load_bench_rig(data)
    camera = B.bench_camera()
    frames = slice(0, args.frames or None)
    scene = B.make_scene(ict, data.joinpath(*B.TEST_TAKE), camera, frames)
    noisy = B.add_noise(scene.landmarks, 2.0, seed=1001)
    W_true = scene.weights
    regions = default_regions(ict)
    print(f"take {scene.name}: {len(W_true)} frames, σ = 2 px + 2 % outliers; ground truth: full ICT geometry; "
          f"regions: face {len(regions['face'])}, mouth {len(regions['mouth'])}, eyes {len(regions['eyes'])} vertices")

    sample = make_sample_rig()
    sample_in_ict = similar_rig(sample, ict)
    covered_q = SurfaceQuery(sample_in_ict.neutral, triangulate(sample.face_indices, sample.face_offsets))
    covered = regions["face"][covered_q.distance(ict.neutral[regions["face"]]) < 1.0]
    surf_regions = dict(regions, covered=covered)
    merged = merge_sides(ict)
    # (name, rig solved, the same rig in ICT's space for evaluation, per-vertex comparable)
    sets = [("ICT full", ict, face_patch(ict, regions["face"]), True),
            ("ICT L/R merged", merged, face_patch(merged, regions["face"]), True),
            ("sample head", sample, sample_in_ict, False)]
    stride = slice(0, None, max(1, args.surface_every))
    gt_meshes = LazyShapes(ict, W_true[stride])
    print(f"nearest surface: every {args.surface_every}th frame ({len(gt_meshes)} frames); 'covered' = "
          f"{len(covered)} face vertices within 1 cm of the sample head at rest\n")

    rows, solved = [], {}
    for name, rig, eval_rig, per_vertex in sets:
        train = np.vstack([B.take_weights(data.joinpath(*p), rig)[0] for p in B.TRAIN_TAKES])
        kde = B.train_kde(train, rig)
        for prior_name, prior in (("none", None), ("facecap", make_prior(kde))):
            t0 = time.perf_counter()
            W, _, fps, lost = B.run_tracker(rig, camera, noisy, scene.times, prior)
            t1 = time.perf_counter()
            row = dict(set=f"{name} ({rig.n_shapes})", prior=prior_name, fps=fps, lost=lost)
            if per_vertex:
                ev = evaluate_weights(rig, W, W_true, regions, gt_rig=ict)
                row["vertex"] = ev.summary()
            surf = evaluate_meshes(eval_rig, W[stride], gt_meshes, regions=surf_regions, align="none",
                                   on="ground-truth", method="nearest-surface")
            row["surface"] = surf.summary()
            print(f"  {row['set']:<22} prior {prior_name:<8} solve {t1 - t0:5.1f} s ({fps:.0f} fps), "
                  f"evaluate {time.perf_counter() - t1:5.1f} s", flush=True)
            rows.append(row)
            solved[(name, prior_name)] = (rig, W)
    for name, rig in (("neutral ICT", sets[0][2]), ("neutral sample head", sample_in_ict)):
        Z = np.zeros((len(W_true), rig.n_shapes))
        row = dict(set=name, prior="—", fps=np.nan, lost=0)
        if name == "neutral ICT":
            row["vertex"] = evaluate_weights(ict, Z, W_true, regions).summary()
        row["surface"] = evaluate_meshes(rig, Z[stride], gt_meshes, regions=surf_regions, align="none",
                                         on="ground-truth", method="nearest-surface").summary()
        rows.append(row)

    print("\n" + format_table(rows))
    print("\n" + conclusion(rows))
    if args.figure:
        write_figure(args.figure, ict, regions, W_true, solved)
    print("\n(timings are noisy: the machine's 2 cores are shared with other jobs)")
    return 0


def _v(row, kind, region, key):
    return row.get(kind, {}).get(region, {}).get(key, np.nan)


def format_table(rows) -> str:
    head = (f"{'blendshape set':<22}{'prior':<9}{'face cm':>9}{'face cm²':>10}{'mouth cm':>10}{'mouth cm²':>11}"
            f"{'eyes cm':>9}{'eyes cm²':>10} | {'surf face':>9}{'surf mouth':>11}{'surf covered':>13}")
    lines = ["per vertex (cm: mean per-vertex error, cm²: total = Σ squared error per frame, mean over frames)"
             " | nearest surface, mean cm", head, "-" * len(head)]
    for r in rows:
        cells = []
        for region in ("face", "mouth", "eyes"):
            m, t = _v(r, "vertex", region, "mean_cm"), _v(r, "vertex", region, "total_cm2")
            cells.append(f"{m:>{9 if region != 'mouth' else 10}.4f}" if np.isfinite(m) else f"{'n/a':>{9 if region != 'mouth' else 10}}")
            cells.append(f"{t:>{10 if region != 'mouth' else 11}.1f}" if np.isfinite(t) else f"{'n/a':>{10 if region != 'mouth' else 11}}")
        surf = [_v(r, "surface", g, "mean_cm") for g in ("face", "mouth", "covered")]
        lines.append(f"{r['set']:<22}{r['prior']:<9}" + "".join(cells)
                     + f" | {surf[0]:>9.4f}{surf[1]:>11.4f}{surf[2]:>13.4f}" + (f"  ({r['lost']} lost)" if r["lost"] else ""))
    return "\n".join(lines)


def conclusion(rows) -> str:
    """Sentences from the measured numbers: the two ICT sets share the face, so their difference is
    the set's effect alone (per-vertex face error); the sample head is another face, so it is read
    against its own neutral floor (nearest-surface error on the covered face)."""
    def get(s, p, kind, region):
        r = next(r for r in rows if r["set"].startswith(s) and r["prior"] == p)
        return _v(r, kind, region, "mean_cm")

    full_n, full_p = get("ICT full", "none", "vertex", "face"), get("ICT full", "facecap", "vertex", "face")
    red_n, red_p = get("ICT L/R", "none", "vertex", "face"), get("ICT L/R", "facecap", "vertex", "face")
    set_effect = abs(full_n - red_n)
    prior_effect = min(full_n - full_p, red_n - red_p)
    out = [f"Same face, two sets: without a prior the full set has {full_n:.4f} cm and the L/R-merged set "
           f"{red_n:.4f} cm mean face error (the set changes it by {set_effect:.4f} cm); facecap's prior brings "
           f"them to {full_p:.4f} / {red_p:.4f} cm (−{100 * (1 - full_p / full_n):.0f} % / "
           f"−{100 * (1 - red_p / red_n):.0f} %)"]
    out.append("so the prior matters more than the set." if prior_effect > set_effect
               else "so here the set matters as much as the prior.")
    floor = get("neutral sample", "—", "surface", "covered")
    s_n, s_p = get("sample head", "none", "surface", "covered"), get("sample head", "facecap", "surface", "covered")
    out.append(f"The sample head is another face: at rest it is already {floor:.3f} cm from the ICT surface "
               f"on the covered face; solved it is {s_n:.3f} cm without and {s_p:.3f} cm with the prior "
               f"(nearest-surface)" + (", i.e. the face's identity, not its expressions, dominates that error."
                                       if floor >= 0.8 * s_p else "."))
    return " ".join(out[:2]).replace(") so", "), so") + "\n" + out[2]


def write_figure(path, ict, regions, W_true, solved) -> None:
    from solver.evaluation.heatmap import Panel, heatmap_figure
    from solver.evaluation.figures import write_png

    names = ict.names
    smile = W_true[:, [names.index("mouthSmile_L"), names.index("mouthSmile_R")]].mean(1)
    jaw = W_true[:, names.index("jawOpen")]
    picks = [("smile", int(np.argmax(smile - 0.5 * jaw))), ("jaw open", int(np.argmax(jaw - 0.5 * smile)))]
    tris = triangulate(ict.face_indices, ict.face_offsets)
    rows, labels = [], []
    for label, k in picks:
        row = []
        for prior_name, title in (("none", "no prior"), ("facecap", "facecap default prior")):
            rig, W = solved[("ICT full", prior_name)]
            ev = evaluate_weights(rig, W[k:k + 1], W_true[k:k + 1], regions)
            row.append(Panel(rig.shape(W[k]), tris, ev.vertex_values(0, rig.n_vertices), title,
                             f"total {ev.total_cm2()[0]:.4g} cm^2, mean {ev.mean_cm()[0]:.3f} cm"))
        rows.append(row)
        labels.append(f"{label} (frame {k})")
    t0 = time.perf_counter()
    img = heatmap_figure(rows, row_labels=labels, supersample=2,
                         title="Per-vertex error vs ground truth (alex_rom_4, closed loop, 2 px noise)")
    out = write_png(path, img, max_width=1000, compression=9)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KB, {time.perf_counter() - t0:.2f} s)")


if __name__ == "__main__":
    sys.exit(main())
