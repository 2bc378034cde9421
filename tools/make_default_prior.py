"""Regenerate facecap's bundled default prior, ``solver/data/default_prior_arkit.npz``.

    python tools/make_default_prior.py [--data ../shared/data] [--out solver/data/default_prior_arkit.npz]

Trains :class:`solver.prior.kde.KDEPrior` (the defaults of ``python -m solver train-prior``) over ARKit's
52 shape names on all three MIT-licensed Live Link Face takes in ``DATA/captures/livelinkface``
(alexdjulin_rom/alex_rom_3.csv, alex_rom_4.csv, jmtechart/*.csv; sources in solver/data/README.md).
Mean shift is seeded (``random_state=0``) and the BLAS runs on one thread (its clusters depend on the
order sums are taken in), so the same takes give the same prior. Prints the frames,
clusters, the file's size and a checksum of its arrays.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):   # before numpy loads
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

from solver.names import ARKIT_NAMES, default_region  # noqa: E402
from solver.prior.kde import KDEPrior  # noqa: E402
from solver.prior.training import collect_training_weights  # noqa: E402

TAKES = ("alexdjulin_rom/alex_rom_3.csv", "alexdjulin_rom/alex_rom_4.csv")


def takes(data: Path) -> list[Path]:
    base = data / "captures" / "livelinkface"
    files = [base / t for t in TAKES] + sorted((base / "jmtechart").glob("*.csv"))
    missing = [str(f) for f in files if not f.is_file()]
    if missing or len(files) != 3:
        raise SystemExit(f"make_default_prior: Live Link takes not found: {', '.join(missing) or base}")
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "solver" / "data" / "default_prior_arkit.npz")
    args = ap.parse_args(argv)
    rig = SimpleNamespace(names=list(ARKIT_NAMES))   # the ARKit name space itself is the "rig"
    W = collect_training_weights(rig, takes(args.data), log=print)
    kde = KDEPrior().fit(W, list(ARKIT_NAMES), [default_region(n) for n in ARKIT_NAMES])
    kde.save(args.out)
    z = np.load(args.out)
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(z[k]).tobytes() for k in sorted(z.files))).hexdigest()
    print(f"frames {kde.n_frames_}, clusters {kde.n_clusters_}; wrote {args.out} "
          f"({args.out.stat().st_size / 1024:.0f} KiB, arrays sha256 {digest[:16]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
