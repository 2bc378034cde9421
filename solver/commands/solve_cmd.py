"""``python -m solver solve``: solve blendshape weights and head pose from 2D landmarks, online.

    python -m solver solve --rig RIG --landmark-vertices LMV --landmarks L.csv --camera cam.json \\
        [--prior prior.npz | --no-prior (default: the bundled prior)] [--prior-method NAME] [--lambda X] --out weights.csv
    python -m solver solve --rig RIG --landmark-vertices LMV --video V.mp4 [--detector dlib|mediapipe] \\
        [--aam aam.npz] [--camera cam.json] … [--format rig|llf] --out weights.csv

The take runs through the one capture session (:class:`solver.session.CaptureSession`: landmark
Kalman → PnP → joint pose+weight Gauss–Newton → pose Kalman per frame); every field of
:class:`solver.settings.CaptureSettings` has a flag (:mod:`solver.options`). ``--format rig``
(default) writes facecap's layout: ``Timecode, BlendShapeCount``, one column per rig shape, head
yaw/pitch/roll from the solved pose and a ``frame`` column, frames without a face as empty cells.
``--format llf`` writes a true Live Link Face CSV (the app's 63 columns in its order, the rig's
shapes mapped to ARKit channels, head pose in the app's signs, rows resampled at true times to the
app's 60 per second, ``--llf-fps`` to choose another rate or ``source``; see
:func:`solver.retarget.livelink.write_livelink_csv`). Without ``--camera`` the intrinsics are guessed from the image
size (of the video, or the ``# width=… height=…`` line of the landmark CSV); a camera calibrated at
another resolution is rescaled to the take's. ``--rest-take REST`` takes the performer's rest from
another take (a landmark file or a video of the same performer, detector and camera) instead of
finding it in this one: for a take that never rests (:attr:`solver.take.TakeSource.rest_take`).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..errors import FacecapError, one_line
from ..options import add_arguments, given_options, settings_from_args
from ..retarget.livelink import add_llf_fps_argument
from . import add_rig_arguments, landmark_vertices_arg


def register(subparsers) -> None:
    """Add the ``solve`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("solve", help="solve blendshape weights + head pose from landmarks or a video",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_arguments(p, finds_landmarks=True)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--landmarks", help="landmark file (solver CSV frame,time,x0,y0,…; OpenFace CSV; .pts; JSON)")
    src.add_argument("--video", help="video file or image folder: detect landmarks first")
    p.add_argument("--aam", help="with --video: AAM .npz that refines each frame's landmarks")
    p.add_argument("--camera", help="camera JSON {fx, fy, cx, cy, width, height[, dist]} (default: guess)")
    prior = p.add_mutually_exclusive_group()
    prior.add_argument("--prior", help="trained prior .npz (python -m solver train-prior; default: facecap's "
                       "bundled prior from the Live Link Face ROM takes, mapped onto the rig's shape names)")
    prior.add_argument("--no-prior", action="store_true", help="plain bounded fit, no prior")
    p.add_argument("--out", required=True, help="output weights CSV")
    p.add_argument("--format", choices=("rig", "llf"), default="rig",
                   help="rig: facecap's layout (the rig's shape names, head yaw/pitch/roll, a frame "
                        "column; default); llf: a true Live Link Face CSV (the app's 63 columns, "
                        "ARKit names, rows at 60 per second, lost frames hold the last pose)")
    add_llf_fps_argument(p)
    p.add_argument("--no-quality", action="store_true",
                   help="do not write the per-frame quality report (OUT.quality.csv and OUT.quality.png: "
                        "reprojection error, prior energy, lost/recovered frames, pose jumps, flagged frames)")
    p.add_argument("--actor-out", metavar="NPZ",
                   help="with --actor-calibration: also write the performer's actor rig (reuse it with "
                        "--rig ACTOR.npz on the performer's other takes)")
    p.add_argument("--gaze-lens-frames", metavar="FRAMES",
                   help="with --gaze: frames (0-based video frame numbers, e.g. '0-20, 95') where the "
                        "performer looks into the lens; they set the gaze's zero (default: the take's median)")
    p.add_argument("--neutral-frames", metavar="FRAMES",
                   help="frames (0-based video frame numbers, e.g. '0-15, 240') where the performer's face is "
                        "at rest: neutral calibration takes them as the rig's neutral and actor calibration "
                        "holds them at weight 0 (default: the least expressive frames are found)")
    p.add_argument("--rest-take", metavar="FILE",
                   help="another take of the same performer, with the same detector and camera (a landmark "
                        "file, or a video or image folder to detect): its resting face is this take's rest, "
                        "for a take that never rests (it opens sad, the performer scowls throughout); "
                        "default: the rest is found in the take itself")
    p.add_argument("--rest-frames", metavar="FRAMES",
                   help="with --rest-take: its frames (0-based) where the face is at rest (default: found)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    add_arguments(p)
    p.set_defaults(func=run)


def load_rig_from_args(args):
    """The ``--rig`` (with its landmark vertices), checked for solving (also each manifest job's rigs)."""
    from ..rig import load_rig
    from ..validate import check_rig_for_solving

    rig = load_rig(args.rig, landmark_vertices_arg(args, args.quiet))   # e.g. ICT's vertex_indices.json
    check_rig_for_solving(rig, args.rig)
    return rig


def load_prior_from_args(args, rig, settings):
    """The prior term for the fit (None with --no-prior) and the one line that names it: without
    --prior, facecap's bundled default prior (solver.prior.default), mapped onto the rig's shapes."""
    from ..prior.default import prior_label
    from ..take import build_prior

    given = given_options(args)
    if args.no_prior:
        if "prior_method" in given:
            raise FacecapError(f"--prior-method {settings.prior_method} chooses a prior term; it has no "
                               "effect with --no-prior")
        if "prior_lambda" in given:
            raise FacecapError("--lambda sets the prior's weight; it has no effect with --no-prior")
        return None, prior_label(enabled=False)
    return build_prior(rig, args.prior, settings), prior_label(args.prior, settings.prior_method)


def take_from_args(args, settings):
    """The take, and the settings to solve it with: a landmark file that ``landmarks --smooth``
    already smoothed is not smoothed again (one line says so)."""
    import dataclasses

    from ..landmarks.io import read_landmarks
    from ..options import parse_frame_list
    from ..take import TakeSource

    if args.landmarks:
        track = read_landmarks(args.landmarks)
        if track.smoothed and settings.smooth_landmarks:
            settings = dataclasses.replace(settings, smooth_landmarks=False)
            if not args.quiet:
                print(f"landmarks: {args.landmarks} is already smoothed ({track.smoothed}): not smoothed again")
        take = TakeSource.from_track(track, args.landmarks)
    else:
        take = TakeSource.from_video(args.video, detector=settings.detector, aam=args.aam, eyes=settings.gaze,
                                     scores=settings.uses_network_scores)
    if args.gaze_lens_frames:
        take.lens_frames = parse_frame_list(args.gaze_lens_frames, "--gaze-lens-frames")
    if args.neutral_frames:
        take.neutral_frames = parse_frame_list(args.neutral_frames, "--neutral-frames")
    take.rest_take = rest_take_from_args(args, settings)
    return take, settings


def rest_take_from_args(args, settings):
    """The ``--rest-take`` (with its ``--rest-frames``) as a :class:`~solver.take.TakeSource`, or None."""
    from ..take import rest_take_from_path

    if not args.rest_take:
        if args.rest_frames:
            raise FacecapError("--rest-frames marks the rest take's frames at rest; give the take with "
                               "--rest-take (for this take's own, --neutral-frames)")
        return None
    if args.neutral_frames:
        raise FacecapError("--neutral-frames marks this take's own rest and --rest-take takes it from another "
                           "take; give one of them")
    return rest_take_from_path(args.rest_take, settings.detector, args.aam, args.rest_frames, "--rest-frames")


def plan_outputs(args, inputs) -> tuple:
    """The run's :class:`~solver.fileio.OutputPlan`: ``--out``, its quality sidecars
    (``OUT.quality.csv``/``.png`` unless ``--no-quality``) and ``--actor-out``, all checked now
    against the inputs and each other."""
    from ..evaluation.quality import quality_path
    from ..fileio import OutputPlan

    plan = OutputPlan(inputs)
    out = plan.add(args.out, "--out")
    if not args.no_quality:
        report = quality_path(out)
        plan.add(report, "the quality report (--no-quality: none)")
        plan.add(report.with_suffix(".png"), "the quality plot (--no-quality: none)")
    actor_out = plan.add(args.actor_out, "--actor-out", (".npz",)) if args.actor_out else None
    return plan, out, actor_out


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver solve`` with the parsed arguments; returns the exit code."""
    from ..session import CaptureSession
    from ..take import resolve_camera

    inputs = [args.landmarks, args.video, args.rig, args.landmark_vertices, args.camera, args.prior, args.aam,
              args.rest_take]
    settings = settings_from_args(args)
    if args.actor_out and settings.actor_calibration == "off":
        raise FacecapError("--actor-out writes the actor learnt by --actor-calibration online|take; "
                           "add one, or fit an actor with 'python -m solver fit-actor'")
    plan, out, actor_out = plan_outputs(args, inputs)
    rig = load_rig_from_args(args)
    prior, label = load_prior_from_args(args, rig, settings)
    if not args.quiet:
        print(label, file=sys.stdout)
    take, settings = take_from_args(args, settings)
    camera = resolve_camera(args.camera, take.image_size)
    result = CaptureSession(rig, camera, prior, settings).run(take)
    with plan:   # every output renamed into place together, or none
        result.write(plan.staged(out), args.format, args.llf_fps)
        if not args.no_quality:
            result.write_quality(plan.staged(out))
        if actor_out is not None and result.actor_rig is not None:
            result.actor_rig.save(plan.staged(actor_out))
    written = [str(p) for p in plan.written if p != out]
    if result.actor_report is not None and not args.quiet:
        print(result.actor_report.summary(), file=sys.stdout)
    if result.neutral_source is not None and not args.quiet:
        how = ("--rest-frames to mark it" if take.rest_take is not None
               else "--neutral-frames to mark it, --rest-take to take it from another take")
        print(f"neutral calibration: the performer's rest from {result.rest_summary()} "
              f"({how}, --neutral-calibration off for the rig's own neutral)", file=sys.stdout)
    for line in result.warnings:
        print(f"warning: {one_line(line)}", file=sys.stderr)
    if not args.quiet:
        err = result.mean_reprojection_px
        err = f"{err:.2f} px" if np.isfinite(err) else "n/a"
        cam_note = "" if args.camera else f"; camera guessed: f={camera.fx:.0f} px for {camera.width}x{camera.height}"
        flagged = result.flagged_frames()
        quality = (f"; {len(flagged)} frames flagged (frames {', '.join(map(str, result.frames[flagged][:8]))}"
                   f"{' …' if len(flagged) > 8 else ''})" if len(flagged) else "")
        rejected = f", {result.n_rejected} of them rejected" if result.n_rejected else ""
        print(f"solved {result.n_frames} frames ({result.n_lost} without a face{rejected}) with {rig.n_shapes} shapes; "
              f"mean reprojection error {err}; solve {result.solve_fps:.0f} frames/s"
              f"{cam_note}{quality}; wrote {args.out}"
              + (f", {', '.join(str(w) for w in written)}" if written else ""), file=sys.stdout)
    return 0
