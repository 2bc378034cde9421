"""``python -m solver fit-actor``: an actor-specific rig for one performer, from the take itself or
from a neutral 3D scan.

    python -m solver fit-actor --rig RIG --landmark-vertices LMV --landmarks L.csv [--camera cam.json]
        [--prior prior.npz] [--neutral-frames 0,12,40] --out actor.npz
    python -m solver fit-actor --rig RIG --landmark-vertices LMV --scan scan.obj --scan-landmarks S.ljson \\
        --out actor.npz

From the take (:func:`solver.actor.calibration.fit_actor_from_landmarks`): the performer's neutral face is
found as a smooth 3D change of the rig's neutral, jointly with the pose and weights of well-spread
frames, so its depth is seen through the head's rotation; neutral frames help but are not needed.
From a scan (:func:`solver.actor.scan.actor_from_scan`, the paper's path): the rig's neutral is fitted to
the scan by optimal-step non-rigid ICP and every expression carried over by deformation transfer.

``actor.npz`` is a rig like any other (same shape names; the landmark vertices and vertex regions
are stored inside, so ``solve --rig actor.npz`` needs no ``--landmark-vertices``); ``--out DIR/``
writes an OBJ set instead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import FacecapError
from . import add_rig_arguments, landmark_vertices_arg


def register(subparsers) -> None:
    """Add the ``fit-actor`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("fit-actor", help="an actor-specific rig from the take's landmarks or a neutral scan",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_arguments(p, finds_landmarks=True, rig_help="the template rig: OBJ-set folder or rig .npz")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--landmarks", help="the take's landmark file (facecap/OpenFace CSV, .pts, JSON)")
    src.add_argument("--scan", help="a neutral 3D scan of the performer (OBJ, any topology and units)")
    p.add_argument("--scan-landmarks", help="with --scan: its 68 iBUG landmarks (menpo .ljson, a JSON list of "
                                            "68 points or of 68 scan vertex indices)")
    p.add_argument("--scan-units", help="with --scan: its units (mm, cm, m, in; default: found from the landmarks)")
    p.add_argument("--camera", help="with --landmarks: camera JSON (default: guessed from the image size)")
    prior = p.add_mutually_exclusive_group()
    prior.add_argument("--prior", help="with --landmarks: trained prior .npz for the weights (default: facecap's "
                                       "bundled prior, mapped onto the rig's shape names)")
    prior.add_argument("--no-prior", action="store_true", help="with --landmarks: no weight prior (held "
                                                               "expressions and face shape then trade freely)")
    p.add_argument("--neutral-frames", help="with --landmarks: frames known to be neutral, e.g. '0,12,40' (optional)")
    p.add_argument("--jaw-mode", choices=("fixed", "downweight", "contour"), default="contour",
                   help="with --landmarks: jaw-line landmarks (contour for real video, fixed for landmarks "
                        "projected from fixed vertices)")
    p.add_argument("--out", required=True, help="actor rig .npz, or a folder (ending in /) for an OBJ set")
    p.add_argument("--quiet", action="store_true", help="no report")
    p.set_defaults(func=run)


def _is_folder(out: str) -> bool:
    return out.endswith(("/", "\\")) or Path(out).is_dir()


def _write(rig, out: str, plan) -> str:
    """Write the actor through the run's plan: the .npz, or the whole OBJ set at once."""
    from ..rig import write_obj_set

    if _is_folder(out):
        return str(write_obj_set(rig, out, where=plan.staged))
    rig.save(plan.staged(out))
    return out


def _from_scan(args, rig):
    from ..actor.scan import actor_from_scan

    from ..actor.scan import check_template_for_scan

    check_template_for_scan(rig, args.rig)
    if not args.scan_landmarks:
        raise FacecapError("--scan needs --scan-landmarks: the scan's 68 iBUG landmarks (.ljson, a JSON "
                           "list of 68 points or of 68 vertex indices)")
    return actor_from_scan(rig, args.scan, args.scan_landmarks, rig.vertex_region("face"), units=args.scan_units)


def _from_landmarks(args, rig):
    from ..actor.calibration import fit_actor_from_landmarks
    from ..landmarks.io import read_landmarks
    from ..landmarks.screening import screened
    from ..options import parse_frame_list
    from ..take import build_prior, resolve_camera
    from ..settings import CaptureSettings

    if args.scan_landmarks or args.scan_units:
        raise FacecapError("--scan-landmarks and --scan-units go with --scan")
    track, note = screened(read_landmarks(args.landmarks), args.landmarks)
    if note:
        print(f"warning: {note}", file=sys.stderr)
    camera = resolve_camera(args.camera, track.image_size)
    settings = CaptureSettings(jaw_mode=args.jaw_mode)
    from ..prior.default import prior_label

    # without --prior: the bundled default prior (mapped onto the rig's names), which tells face shape
    # from held expressions; a plain ridge let them trade (worse than no calibration, issue 16)
    prior = None if args.no_prior else build_prior(rig, args.prior, settings)
    print(f"fit-actor: {prior_label(args.prior, enabled=not args.no_prior)}", file=sys.stdout)
    neutral = parse_frame_list(args.neutral_frames, "--neutral-frames") if args.neutral_frames else None
    return fit_actor_from_landmarks(rig, track, camera, prior, neutral, settings)


def _plan(out: str, inputs: list, names: list[str]):
    """Before the work: the .npz, or every file of the OBJ set (``neutral.obj``,
    ``expressions/<shape>.obj``), planned (:class:`~solver.fileio.OutputPlan`): writable,
    replacing no input, all written together at the end."""
    from ..fileio import OutputPlan
    from ..rig import obj_set_paths

    plan = OutputPlan(inputs)
    if not _is_folder(out):
        plan.add(out, "--out", (".npz",))
        return plan
    for inp in inputs:
        if Path(inp).resolve() == Path(out).resolve():
            raise FacecapError(f"--out {out}: is also an input; write the actor rig elsewhere")
    for path in obj_set_paths(names, out):
        plan.add(path, "--out (OBJ set)", within=out)
    return plan


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver fit-actor`` with the parsed arguments; returns the exit code."""
    from ..rig import load_rig

    inputs = [p for p in (args.rig, args.landmark_vertices, args.landmarks, args.scan, args.scan_landmarks,
                          args.camera, args.prior) if p]
    _plan(args.out, inputs, [])           # the output's folder and name, before the rig is read
    rig = load_rig(args.rig, landmark_vertices_arg(args, args.quiet))   # e.g. ICT's vertex_indices.json
    if rig.landmark_vertices is None:
        raise FacecapError(f"{args.rig}: the rig has no landmark vertices; pass --landmark-vertices FILE")
    plan = _plan(args.out, inputs, rig.names)
    actor, report = _from_scan(args, rig) if args.scan else _from_landmarks(args, rig)
    with plan:
        written = _write(actor, args.out, plan)
    if not args.quiet:
        print(report.summary(), file=sys.stdout)
        print(f"wrote {written}", file=sys.stdout)
    return 0
