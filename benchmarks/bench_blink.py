"""A real blink, solved: the landmarks' eye aspect ratio (EAR) against the solved eyeBlink on
``videos/single_face.mp4`` (frames 20–35; the EAR falls 0.30 → 0.11 at frames 26–28), per smoothing mode.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_blink.py [--detector mediapipe]

Detects raw landmarks once (``python -m solver landmarks``), solves them on ICT-FaceKit with the
default (bundled) prior twice — ``--smoothing fixed-interval`` (the whole-take default) and
``--smoothing causal`` (as live) — and prints, per frame, the EAR (mean of both eyes, Soukupová &
Čech 2016) and the solved blink (mean of eyeBlink_L/R), the frame of each extreme, and the resting
weights (first 15 frames) of shapes that should be quiet.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solver.paths import shared_data_dir  # noqa: E402

QUIET = ("eyeWide_L", "mouthPucker", "cheekPuff_L", "mouthRollLower", "browInnerUp_L")


def ear(p: np.ndarray) -> float:
    def one(e):
        return (np.linalg.norm(e[1] - e[5]) + np.linalg.norm(e[2] - e[4])) / (2 * np.linalg.norm(e[0] - e[3]))
    return 0.5 * (one(p[36:42]) + one(p[42:48]))


def read_weights(path: Path) -> tuple[list[str], np.ndarray]:
    rows = list(csv.reader(line for line in open(path) if not line.startswith("#")))
    return rows[0], np.array([[float(x) if x and ":" not in x else np.nan for x in r] for r in rows[1:]])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detector", default="mediapipe", choices=("mediapipe", "dlib"))
    args = ap.parse_args(argv)
    data = shared_data_dir()
    video, rig = data / "videos" / "single_face.mp4", data / "rigs" / "ict_facekit"
    if not video.is_file():
        raise SystemExit(f"bench_blink: {video} not found (see ../shared/data/README.md)")
    from solver.landmarks.io import read_landmarks

    py = [sys.executable, "-m", "solver"]
    with tempfile.TemporaryDirectory() as tmp:
        lm = Path(tmp) / "lm.csv"
        subprocess.run(py + ["landmarks", "--video", str(video), "--detector", args.detector, "--out", str(lm)],
                       check=True, capture_output=True, cwd=ROOT)
        E = np.array([ear(p) for p in read_landmarks(lm).points])
        curves, rest = {}, {}
        for mode in ("fixed-interval", "causal"):
            out = Path(tmp) / f"{mode}.csv"
            subprocess.run(py + ["solve", "--rig", str(rig), "--landmark-vertices", str(rig / "vertex_indices.json"),
                                 "--landmarks", str(lm), "--smoothing", mode, "--out", str(out), "--no-quality",
                                 "--quiet"], check=True, cwd=ROOT)
            names, W = read_weights(out)
            curves[mode] = 0.5 * (W[:, names.index("eyeBlink_L")] + W[:, names.index("eyeBlink_R")])
            rest[mode] = {n: float(np.nanmean(W[:15, names.index(n)])) for n in QUIET if n in names}
    print(f"single_face.mp4, {args.detector}, ICT-FaceKit, bundled prior")
    print("frame   EAR   blink fixed-interval   blink causal")
    for f in range(20, 36):
        print(f"{f:5d} {E[f]:6.3f} {curves['fixed-interval'][f]:15.3f} {curves['causal'][f]:14.3f}")
    w = slice(20, 36)
    print(f"EAR minimum at frame {int(np.argmin(E[w])) + 20}; blink peak: fixed-interval frame "
          f"{int(np.nanargmax(curves['fixed-interval'][w])) + 20} ({np.nanmax(curves['fixed-interval'][w]):.3f}), "
          f"causal frame {int(np.nanargmax(curves['causal'][w])) + 20} ({np.nanmax(curves['causal'][w]):.3f})")
    print("resting weights (mean of frames 0–14), fixed-interval: "
          + ", ".join(f"{n} {v:.2f}" for n, v in rest["fixed-interval"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
