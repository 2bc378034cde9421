"""Cross-validation of prior settings on the benchmark's two TRAINING takes (never its test take).

Each fold trains the prior on one training take and solves the other closed-loop (same scene,
camera and noise model as ``python -m solver bench``): alex_rom_3 in six 120-frame excerpts
(every 650 frames), the JMTechArt take whole. Prints the mean face error (cm) per fold and their
mean. This is how facecap's default prior (``solver.prior.terms.FACECAP_DEFAULT``) was chosen.

    .venv/bin/python benchmarks/prior_cv.py --sigmas 1 2 4 \\
        --configs ridge:30 ridge:100 gaussian:4 gaussian:4:0.1 gaussian:4:0.1:300 neglog:4:0.1

A config is ``method:λ[:τ[:temporal]]`` (see ``solver.prior.terms.make_prior``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.commands import bench_cmd as B  # noqa: E402
from solver.evaluation.metrics import Regions, shape_errors  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.prior.terms import make_prior  # noqa: E402


def parse_config(text: str):
    parts = text.split(":")
    method, lam = parts[0], float(parts[1])
    tau = float(parts[2]) if len(parts) > 2 else None
    temporal = float(parts[3]) if len(parts) > 3 else None
    return method, lam, tau, temporal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigmas", nargs="+", type=float, default=[2.0])
    ap.add_argument("--configs", nargs="+", default=["ridge:30", "gaussian:4:0.1:300"])
    args = ap.parse_args(argv)
    data = shared_data_dir()
    rig = B.load_bench_rig(data)
    cam = B.bench_camera()
    regions = Regions.from_rig(rig)
    train = [B.take_weights(data.joinpath(*p), rig)[0] for p in B.TRAIN_TAKES]
    kdes = [B.train_kde(train[1 - i], rig) for i in range(2)]  # kdes[i]: prior for scoring take i
    scenes = [B.make_scene(rig, data.joinpath(*p), cam) for p in B.TRAIN_TAKES]
    folds = [B.chunks(scenes[0]), [scenes[1]]]
    print(f"folds: alex_rom_3 {sum(len(c.weights) for c in folds[0])} frames (prior: JMTechArt), "
          f"JMTechArt {len(scenes[1].weights)} frames (prior: alex_rom_3)")
    for sigma in args.sigmas:
        for text in args.configs:
            method, lam, tau, temporal = parse_config(text)
            errs = []
            for i, parts in enumerate(folds):
                e = []
                for j, sc in enumerate(parts):
                    noisy = B.add_noise(sc.landmarks, sigma, seed=77 + i * 100 + j)
                    prior = make_prior(kdes[i], method, lam, temporal, tau)
                    W, _, _, _ = B.run_tracker(rig, cam, noisy, sc.times, prior)
                    e.append(shape_errors(regions.face_deltas, W, sc.weights)[0])
                errs.append(float(np.mean(e)))
            print(f"σ={sigma:g}  {text:<24} alex_rom_3 {errs[0]:.4f}  JMTechArt {errs[1]:.4f}  "
                  f"mean {np.mean(errs):.4f} cm", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
