"""Benchmark: retarget one take (10,000 frames × 52 Live Link Face channels) onto three rigs.

Run: ``.venv/bin/python benchmarks/bench_retarget.py [--frames 10000] [--repeat 5]``. The take is the
real Live Link Face take ``alex_rom_3.csv`` tiled to ``--frames`` (random weights when the shared data
is absent), with 1 % lost (NaN) frames. Targets: the ``ict-facekit`` and ``arkit52`` presets and a
"toon" rig whose rules merge by max, split, apply gains, offsets, ranges and curves. Prints, per rig,
the compile time (name matching, once per take) and the best / median apply time; then the total
for all three (target: well under 1 s) and, for reference, the time to write the result as a Live
Link Face CSV.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from solver.retarget.livelink import LIVELINK_SHAPES, read_livelink_csv, write_livelink_csv  # noqa: E402
from solver.retarget.mapping import Mapping, load_mapping  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.retarget.retargeter import Retargeter  # noqa: E402

TOON = Mapping(
    name="toon",
    targets=["BrowsUp", "browInnerUp_L", "browInnerUp_R", "cheekPuff", "Smile", "Blink_L", "Blink_R", "jawOpen",
             "mouthFunnel", "mouthPucker"],
    rules={"BrowsUp": {"sources": ["browInnerUp", "browOuterUpLeft", "browOuterUpRight"], "combine": "max"},
           "Smile": {"sources": ["mouthSmileLeft", "mouthSmileRight"], "gain": 1.5, "offset": -0.1, "range": [0, 1.2]},
           "Blink_L": {"sources": ["eyeBlinkLeft"], "curve": "ease-in"},
           "Blink_R": {"sources": ["eyeBlinkRight"], "curve": 1.5},
           "jawOpen": {"curve": "ease", "gain": 1.2},
           "mouthPucker": {"sources": ["mouthPucker", "mouthFunnel"], "combine": "max"}})


def take_weights(frames: int) -> tuple[list[str], np.ndarray, str]:
    path = shared_data_dir() / "captures/livelinkface/alexdjulin_rom/alex_rom_3.csv"
    if path.exists():
        take = read_livelink_csv(path)
        W = np.tile(take.weights, (frames // take.n_frames + 1, 1))[:frames]
        names, label = take.names, f"{path.name} tiled"
    else:
        W = np.random.default_rng(0).uniform(0, 1, (frames, 52))
        names, label = list(LIVELINK_SHAPES), "random weights (shared data absent)"
    W = W.copy()
    W[:: 100] = np.nan  # 1 % lost frames exercise the NaN path
    return names, W, label


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    names, W, label = take_weights(args.frames)
    print(f"bench_retarget: {W.shape[0]} frames x {W.shape[1]} channels ({label})")
    total = 0.0
    for mapping in (load_mapping("ict-facekit"), load_mapping("arkit52"), TOON):
        t0 = time.perf_counter()
        compiled = Retargeter(mapping, names)
        t_compile = time.perf_counter() - t0
        runs = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            out = compiled.apply(W)
            runs.append(time.perf_counter() - t0)
        total += t_compile + min(runs)
        print(f"bench_retarget: -> {mapping.name:<12} {out.shape[1]:>2} targets: compile {t_compile * 1e3:.2f} ms, "
              f"apply best {min(runs) * 1e3:.2f} ms, median {statistics.median(runs) * 1e3:.2f} ms")
    print(f"bench_retarget: three rigs (compile + best apply) {total * 1e3:.1f} ms; "
          f"target well under 1 s: {'PASS' if total < 1.0 else 'FAIL'}")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        write_livelink_csv(Path(d) / "take.csv", compiled.target_names, out, np.arange(len(out)) / 30.0)
        print(f"bench_retarget: writing the toon result as a Live Link Face CSV: {time.perf_counter() - t0:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
