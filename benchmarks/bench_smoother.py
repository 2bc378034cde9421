"""Cost of the whole-take (fixed-interval, Rauch–Tung–Striebel) smoother per frame.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_smoother.py [--frames 3000]

Times the two smoothing passes the capture session adds to a whole take with
``smoothing="fixed-interval"`` (:func:`solver.session.smooth_take_landmarks` over the 68 landmarks and
:func:`solver.tracking.kalman.rts_smooth_pose` over the head pose) on a synthetic take, and prints
CPU microseconds per frame (process time, best of 5: the machine is shared, so wall time is noisier).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from solver.session import smooth_take_landmarks  # noqa: E402
from solver.settings import CaptureSettings  # noqa: E402
from solver.tracking.kalman import rts_smooth_pose  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    args = ap.parse_args(argv)
    T = args.frames
    rng = np.random.default_rng(0)
    pts = 300 + np.cumsum(rng.normal(0, 0.5, (T, 68, 2)), axis=0)
    rows = [(k, k / 30.0, pts[k], None) for k in range(T)]
    q = np.tile([1.0, 0, 0, 0], (T, 1)) + rng.normal(0, 0.01, (T, 4))
    t = rng.normal(0, 1, (T, 3)) + [0, 0, 55]
    s = CaptureSettings()
    best_l = best_p = np.inf
    for _ in range(5):
        t0 = time.process_time()
        smooth_take_landmarks(rows, s)
        t1 = time.process_time()
        rts_smooth_pose(q, t, np.arange(T) / 30.0)
        t2 = time.process_time()
        best_l, best_p = min(best_l, t1 - t0), min(best_p, t2 - t1)
    print(f"fixed-interval smoother, {T} frames, CPU time: landmarks {best_l / T * 1e6:.1f} µs/frame, "
          f"pose {best_p / T * 1e6:.1f} µs/frame, total {(best_l + best_p) / T * 1e6:.1f} µs/frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
