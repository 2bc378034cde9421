"""``python -m solver run-manifest``: many takes × many rigs from a job manifest, resumable.

    python -m solver run-manifest jobs.json [--workers N | --scheduler tcp://HOST:8786] [--force]
    python -m solver run-manifest jobs.json --emit-commands      # one shell command per take
    python -m solver run-manifest jobs.json --job t01            # one take, in this process
    python -m solver run-manifest jobs.json --report             # the report from the stamps

The manifest (JSON or CSV; schema in :mod:`solver.jobs.manifest`) lists the takes; each take is one
job that solves it on each of its rigs (as ``python -m solver solve`` does: the same flags, the same
:class:`~solver.session.CaptureSession`, the take read or detected once) and writes the weights
(``<rig>.csv``), Live Link Face (``<rig>.llf.csv``), quality (``<rig>.quality.csv``/``.png``) and
actor (``<rig>.actor.npz``) outputs into ``<output_dir>/<take>/``. Every job runs in a fresh process;
a job whose inputs and settings are unchanged since it was done is skipped (``--force`` redoes it),
a failed job is recorded with its one-line error and the others go on; the summary report
``<output_dir>/facecap-report.csv`` + ``.txt`` lists every take. Exit code 0: all done or skipped;
1: some takes failed (see the report); 2: bad manifest (nothing run). Blender outputs (``blend``):
``python -m facecap_addon.batch --manifest jobs.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from ..errors import FacecapError, one_line


def register(subparsers) -> None:
    """Add the ``run-manifest`` command to the ``python -m solver`` sub-command parsers."""
    from ..jobs.command import add_arguments

    p = subparsers.add_parser("run-manifest", help="many takes × many rigs from a job manifest (resumable; "
                                                   "local pool or Dask cluster)",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("manifest", help="job manifest, .json or .csv (see python -m solver.jobs.manifest's docstring)")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver run-manifest`` with the parsed arguments; returns the exit code."""
    from ..jobs.command import run_command
    from ..jobs.runner import PYTHON

    return run_command(args, "solver", solve_job, [PYTHON, "-m", "solver", "run-manifest"])


def solve_argv(job, rig, out: Path) -> list[str]:
    """The ``python -m solver solve`` arguments of one rig of a job."""
    from ..jobs.manifest import option_flags

    argv = ["solve", "--rig", str(rig.rig), "--out", str(out), "--quiet"]
    argv += ["--landmark-vertices", str(rig.landmark_vertices)] if rig.landmark_vertices else []
    argv += ["--landmarks", str(job.landmarks)] if job.landmarks else ["--video", str(job.video)]
    argv += ["--camera", str(job.camera)] if job.camera else []
    argv += ["--aam", str(job.aam)] if job.aam and not job.landmarks else []
    argv += {"none": ["--no-prior"], "ridge": ["--prior-method", "ridge"]}.get(rig.prior, ["--prior", rig.prior])
    argv += ["--neutral-frames", job.neutral_frames] if job.neutral_frames else []
    argv += ["--rest-take", str(job.rest_take)] if job.rest_take else []
    argv += ["--rest-frames", job.rest_frames] if job.rest_frames else []
    return argv + option_flags(job.options, ("prior_method",) if rig.prior == "ridge" else ())


class _RaisingParser(argparse.ArgumentParser):
    """An argument parser whose errors are raised with argparse's message (its subparsers too),
    instead of printing usage and exiting."""

    def error(self, message: str):
        raise FacecapError(message)


def _solve_args(argv: list[str]) -> argparse.Namespace:
    from . import solve_cmd

    parser = _RaisingParser(prog="run-manifest")
    solve_cmd.register(parser.add_subparsers())
    try:
        return parser.parse_args(argv)
    except FacecapError as exc:   # the manifest was checked: not expected
        raise FacecapError(f"{exc} (solve arguments {' '.join(argv[1:])})") from None


def solve_job(job, stage: Path) -> dict:
    """Solve one take on each of its rigs into ``stage`` (see :func:`solver.jobs.runner.run_job`)."""
    from ..session import CaptureSession
    from ..take import resolve_camera
    from ..options import settings_from_args
    from . import solve_cmd

    take = camera = None
    rigs = {}
    for spec in job.rigs:
        weights = Path(stage) / f"{spec.name}.csv"
        args = _solve_args(solve_argv(job, spec, weights))
        settings = settings_from_args(args)
        rig = solve_cmd.load_rig_from_args(args)
        prior, prior_line = solve_cmd.load_prior_from_args(args, rig, settings)
        print(f"{spec.name}: {prior_line}")
        if take is None:   # read (or detect) the take once for all its rigs
            take, take_settings = solve_cmd.take_from_args(args, settings)
            take = dataclasses.replace(take, frames=list(take.frames), label=job.name)
            camera = resolve_camera(args.camera, take.image_size)
        # a landmark file smoothed already is not smoothed again (solve's rule), for every rig
        settings = dataclasses.replace(settings, smooth_landmarks=take_settings.smooth_landmarks)
        result = CaptureSession(rig, camera, prior, settings).run(take)
        for line in result.warnings:
            print(f"warning: {spec.name}: {one_line(line)}", file=sys.stderr)
        _write(job, spec, result, weights)
        err = result.mean_reprojection_px
        rigs[spec.name] = {"frames": result.n_frames, "lost": result.n_lost,
                           "mean_reprojection_px": float(err) if np.isfinite(err) else None}
    errs = [r["mean_reprojection_px"] for r in rigs.values() if r["mean_reprojection_px"] is not None]
    first = next(iter(rigs.values()))
    return {"frames": first["frames"], "lost": max(r["lost"] for r in rigs.values()),
            "mean_reprojection_px": float(np.mean(errs)) if errs else None, "rigs": rigs}


def _write(job, spec, result, weights: Path) -> None:
    if "weights" in job.outputs:
        result.write(weights, "rig")
    if "llf" in job.outputs:
        result.write(weights.with_suffix(".llf.csv"), "llf")
    if "quality" in job.outputs:
        result.write_quality(weights)
    if "actor" in job.outputs and result.actor_rig is not None:
        result.actor_rig.save(weights.with_suffix(".actor.npz"))
