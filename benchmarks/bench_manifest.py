"""Wall time of a job manifest on this machine: N takes on 1 vs 2 job processes at a time, and the
per-take overhead of running each take in a fresh process.

Builds N synthetic landmark takes (``--frames`` frames each, 68 points projected from a small
generated rig with a moving head; the test suite's generator) × 2 small rigs (.npz) with a ridge
prior, then:

* ``python -m solver run-manifest jobs.json --force --workers W`` for W = 1 and 2 (the local pool:
  the same task and fresh job processes as on a Dask cluster);
* the per-take overhead: the mean wall time of a take's job process (``--job NAME --force``, from
  the start of the process to its exit) minus the mean wall time of the same job run inside this
  already-warm process (:func:`solver.jobs.runner.run_job`).

    .venv/bin/python benchmarks/bench_manifest.py [--takes 8] [--frames 60] [--repeat 1]

Figures are noisy when other jobs share the CPU (this machine's 2 cores often are); the load
average is printed with them.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core per job process: set before numpy loads BLAS

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solver.commands.manifest_cmd import solve_job  # noqa: E402
from solver.jobs.manifest import load_manifest  # noqa: E402
from solver.jobs.runner import run_job  # noqa: E402
from tests.solver.jobs.jobs_helpers import make_takes  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _cli(*args) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "solver", "run-manifest", *args], cwd=ROOT, env=ENV, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--takes", type=int, default=8)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=1, help="runs per figure (the best is printed)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        manifest = make_takes(tmp, a.takes, a.frames, outputs=("weights", "llf"))
        manifest_arg = str(manifest)
        _cli(manifest_arg, "--workers", "2")   # warm the file cache
        print(f"{a.takes} takes × 2 rigs, {a.frames} frames each; load average before: "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        walls = {}
        for workers in (1, 2):
            walls[workers] = min(_cli(manifest_arg, "--force", "--workers", str(workers)) for _ in range(a.repeat))
            print(f"  --workers {workers}: {walls[workers]:.1f} s wall ({walls[workers] / a.takes:.2f} s per take)")
        print(f"  speed-up 1 → 2 workers: {walls[1] / walls[2]:.2f}×")

        jobs = load_manifest(manifest).jobs
        fresh = [_cli(manifest_arg, "--job", j.name, "--force") for j in jobs]
        run_job(jobs[0], "solver", solve_job, force=True)   # warm: imports, caches
        inside = []
        for j in jobs:
            t0 = time.perf_counter()
            run_job(j, "solver", solve_job, force=True)
            inside.append(time.perf_counter() - t0)
        f, i = statistics.mean(fresh), statistics.mean(inside)
        print(f"  one take in a fresh process: {f:.2f} s; the same take in a warm process: {i:.2f} s; "
              f"per-take overhead of the fresh process: {f - i:.2f} s")
        print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
