"""``python -m solver train-prior``: learn the KDE prior from Live Link Face takes and/or markers.

    python -m solver train-prior --rig RIG --landmark-vertices LMV --captures A.csv [B.csv …] \\
        [--markers M.csv|M.c3d … --marker-map MAP.json] --out prior.npz

Live Link Face channels are mapped onto the rig's shapes by name (unknown names are reported);
marker captures are solved into the rig's weights with the paper's bounded L1/Tikhonov 3D fit
(:mod:`solver.prior.markers`; :mod:`solver.prior.training` gathers both). Prints the frames used, clusters per region, bandwidths and the time.
"""

from __future__ import annotations

import argparse
import time

from ..errors import FacecapError
from ..options import number
from . import add_rig_arguments


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver train-prior`` with the parsed arguments; returns the exit code."""
    from ..fileio import check_output_path
    from ..prior.kde import KDEPrior
    from ..rig import load_rig
    from ..prior.training import collect_training_weights

    check_output_path(args.out, [args.rig, args.landmark_vertices, args.marker_map,
                                 *(args.captures or []), *(args.markers or [])])
    rig = load_rig(args.rig, args.landmark_vertices)
    print(f"rig: {rig.n_shapes} shapes ({int(rig.upper_mask.sum())} upper, "
          f"{int((~rig.upper_mask).sum())} lower face)")
    if not args.captures and not args.markers:
        raise FacecapError("give training data: --captures TAKE.csv … and/or --markers M.csv [--marker-map MAP.json]")
    W = collect_training_weights(rig, args.captures or [], args.markers or [], args.marker_map,
                                 args.beta, args.eps, log=print)
    t0 = time.perf_counter()
    kde = KDEPrior(kernel=args.kernel, bandwidth_scale=args.bandwidth_scale,
                   min_std=args.min_std).fit(W, rig.names, rig.regions)
    secs = time.perf_counter() - t0
    kde.save(args.out)
    print(f"frames used: {kde.n_frames_}")
    for region, (hc, hk) in kde.bandwidths_.items():
        print(f"  {region} face: {kde.n_clusters_[region]} clusters; bandwidth (sphered units) "
              f"mean shift {hc:.3f}, KDE {hk:.3f}")
    print(f"trained in {secs:.2f} s → {args.out}")
    return 0


def register(subparsers) -> None:
    """Add the ``train-prior`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("train-prior", help="learn the KDE weight prior from prior 3D captures",
                              description=__doc__.splitlines()[0])
    add_rig_arguments(p)
    p.add_argument("--captures", nargs="+", metavar="CSV", help="Live Link Face CSV takes")
    p.add_argument("--markers", nargs="+", metavar="FILE", help="marker trajectories (.csv or .c3d)")
    p.add_argument("--marker-map", metavar="JSON",
                   help='marker → vertex map {"marker": vertex_index} (default: markers with iBUG '
                        'equivalents, AnimFace names, place the others on the rig\'s face)')
    p.add_argument("--beta", type=number("--beta"), default=1e-3, help="L1 weight β of the marker fit (rig units²)")
    p.add_argument("--eps", type=number("--eps"), default=1e-6, help="Tikhonov ε of the marker fit")
    p.add_argument("--kernel", choices=("full", "isotropic"), default="full",
                   help="KDE kernel: full covariance (default) or the paper's single σ")
    p.add_argument("--bandwidth-scale", type=number("--bandwidth-scale"), default=1.0, help="multiplier on the automatic KDE bandwidth")
    p.add_argument("--min-std", type=number("--min-std"), default=0.02, help="floor on each shape's std before sphering")
    p.add_argument("--out", required=True, help="output prior .npz")
    p.set_defaults(func=run)
