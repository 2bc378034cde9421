"""``python -m solver retarget``: apply a solved take onto another rig through a shape mapping.

    python -m solver retarget --weights W.csv --mapping MAP.json|PRESET --out W2.csv \\
        [--target-names NAME … | --target-rig RIG] [--format rig|llf] [--lost hold|interpolate|zero|drop]

``W.csv`` is a facecap weights CSV (``solve``'s rig layout) or a Live Link Face take. ``--mapping``
is a mapping JSON (:mod:`solver.retarget.mapping`) or a preset: ``arkit52``, ``livelinkface``,
``ict-facekit`` (aliases arkit, llf, ict). The target shapes are the mapping's own list unless
``--target-names`` (names, or one text file of names) or ``--target-rig`` (an OBJ-set folder or rig
``.npz``; only its shape names are used) gives them. ``--format rig`` (default) writes facecap's
rig layout under the target names; ``--format llf`` writes a true Live Link Face take (the targets
mapped onto the app's 52 channels, head pose converted to the app's convention, eye angles kept,
rows resampled at true times to the app's 60 per second unless ``--llf-fps`` says otherwise).
Prints which target shapes nothing drives and which source channels nothing uses.
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_text
from ..retarget.livelink import LOST_POLICIES, add_llf_fps_argument


def register(subparsers) -> None:
    """Add the ``retarget`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("retarget", help="apply a solved take onto another rig through a shape mapping",
                              description=__doc__.split("\n\n")[0],
                              formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    p.add_argument("--weights", required=True, help="take: facecap weights CSV or Live Link Face CSV")
    p.add_argument("--mapping", required=True,
                   help="mapping JSON, or a preset: arkit52, livelinkface, ict-facekit (aliases arkit, llf, ict)")
    p.add_argument("--out", required=True, help="output CSV")
    targets = p.add_mutually_exclusive_group()
    targets.add_argument("--target-names", nargs="+", metavar="NAME",
                         help="target shape names (space/comma separated), or one text file listing them")
    targets.add_argument("--target-rig", help="target rig (OBJ-set folder or .npz): its shape names are the targets")
    p.add_argument("--format", default="rig", choices=("rig", "llf"),
                   help="rig = facecap rig layout under the target names (default); llf = Live Link Face take")
    p.add_argument("--lost", default="hold", choices=LOST_POLICIES,
                   help="with --format llf: how lost (NaN) frames are written (default hold)")
    add_llf_fps_argument(p)
    p.add_argument("--verbose", action="store_true", help="also print which sources drive each target")
    p.set_defaults(func=run)


def _target_names(args) -> list[str] | None:
    if args.target_rig:
        from ..rig import load_rig

        return list(load_rig(args.target_rig).names)
    if not args.target_names:
        return None
    values = args.target_names
    if len(values) == 1 and Path(values[0]).is_file():
        values = [read_input_text(values[0], "target names file")]
    names = [n for v in values for n in re.split(r"[,\s]+", v) if n]
    if not names:
        raise FacecapError("--target-names: no names given")
    return names


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver retarget`` with the parsed arguments; returns the exit code."""
    from ..retarget.livelink import head_ypr_from_livelink, read_livelink_csv, write_livelink_csv, write_weights_csv
    from ..retarget.mapping import load_mapping
    from ..retarget.retargeter import retarget_take

    from ..fileio import check_output_path

    check_output_path(args.out, [args.weights, args.mapping, args.target_rig, *(args.target_names or [])])
    take = read_livelink_csv(args.weights)
    mapping = load_mapping(args.mapping)
    targets = _target_names(args)
    t0 = time.perf_counter()
    result = retarget_take(take, mapping, targets)
    secs = time.perf_counter() - t0
    for line in result.report.lines(verbose=args.verbose):
        print(line)
    if args.format == "llf":
        written = write_livelink_csv(args.out, result.names, result.weights, take.times, take.head_ypr,
                                     take.eye_ypr, head_convention=take.head_convention, lost=args.lost,
                                     fps=args.llf_fps)
        if written.unmapped_sources:
            print(f"target shapes with no Live Link Face channel (not written): {', '.join(written.unmapped_sources)}")
    else:
        head = take.head_ypr if take.head_convention == "facecap" else head_ypr_from_livelink(take.head_ypr)
        try:
            write_weights_csv(args.out, result.names, result.weights, take.times, head, take.frames)
        except ValueError as exc:  # e.g. a target named like a Live Link Face column
            raise InputFileError(f"{args.out}: {exc}") from None
    n_lost = int((~np.isfinite(take.weights).any(axis=1)).sum())
    print(f"retargeted {take.n_frames} frames ({n_lost} lost) from {len(take.names)} channels onto "
          f"{len(result.names)} target shapes in {secs * 1000:.1f} ms; wrote {args.out} ({args.format})")
    return 0
