"""``python -m facecap_addon.batch --manifest jobs.json``: the Blender outputs of a job manifest.

    python -m facecap_addon.batch --manifest jobs.json [--workers N | --scheduler tcp://HOST:8786] [--force]
    python -m facecap_addon.batch --manifest jobs.json --blender /opt/blender/blender   # jobs in blender -b
    python -m facecap_addon.batch --manifest jobs.json --emit-commands

The same manifest, jobs, skip / resume rules, pool and report as ``python -m solver run-manifest``
(:mod:`solver.jobs`), for the takes that list the ``blend`` output: each take is one job, run in a
fresh process (this Python with the ``bpy`` module, or ``BLENDER -b -P batch.py`` with
``--blender``), that runs the batch (:func:`facecap_addon.batch.run`) on the take and its rigs —
the rigs' ``object`` s in the take's ``blend``, or one OBJ-set folder imported — and writes
``<output_dir>/<take>/<take>.blend`` (Actions ``<take>`` or ``<take>_<object>``) and, with the
``quality`` output, the quality reports ``<Action>.quality.csv``/``.png``. The stamp is
``facecap-job.blender.json``, the report ``facecap-report.blender.csv``/``.txt``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from solver.errors import FacecapError, one_line, print_warnings_as_lines
from solver.fileio import exit_code, interrupts_as_exceptions, release_after_interrupt
from solver.jobs.manifest import option_flags


def build_parser() -> argparse.ArgumentParser:
    from solver.jobs.command import add_arguments

    ap = argparse.ArgumentParser(prog="facecap batch --manifest",
                                 description="Run the Blender outputs of a job manifest, one fresh process per take.")
    ap.add_argument("--manifest", required=True, help="job manifest, .json or .csv (schema: solver.jobs.manifest)")
    ap.add_argument("--blender", metavar="PATH",
                    help="run each job as 'PATH -b --factory-startup -P batch.py' (default: this Python's bpy module)")
    add_arguments(ap)
    return ap


def batch_argv(job, stage: Path) -> list[str]:
    """The batch's arguments that solve one job into ``stage``."""
    argv = ["--video", str(job.video), "--take-name", job.name, "--out", str(stage / f"{job.name}.blend")]
    argv += ["--landmarks", str(job.landmarks)] if job.landmarks else []
    argv += ["--blend", str(job.blend)] if job.blend else []
    argv += ["--camera", str(job.camera)] if job.camera else []
    argv += ["--aam", str(job.aam)] if job.aam and not job.landmarks else []
    imported = [r for r in job.rigs if r.object is None]
    objects = [r for r in job.rigs if r.object is not None]
    for r in imported:
        argv += ["--import-rig", str(r.rig), "--landmark-vertices", str(r.landmark_vertices)]
    argv += ["--rig-object", *(r.object for r in objects)] if objects else []
    priors = [r.prior for r in imported + objects]     # the batch's rig order
    if priors[0] == "ridge":
        argv += ["--prior-method", "ridge"]
    elif priors[0] != "none":
        argv += ["--prior", *priors]
    if job.actor == "take":
        argv.append("--fit-actor")
    argv += ["--neutral-frames", job.neutral_frames] if job.neutral_frames else []
    argv += ["--rest-take", str(job.rest_take)] if job.rest_take else []
    argv += ["--rest-frames", job.rest_frames] if job.rest_frames else []
    skip = ("prior_method",) if priors[0] == "ridge" else ()
    skip += ("actor_calibration",) if job.actor == "take" else ()
    return argv + option_flags(job.options, skip)


def solve_job(job, stage: Path) -> dict:
    """One take through the batch, in this (fresh) process (see :func:`solver.jobs.runner.run_job`)."""
    from . import batch

    args = batch.build_parser().parse_args(batch_argv(job, Path(stage)))
    batch.run(args)
    rigs = {}
    for path in sorted(Path(stage).glob("*.quality.csv")):
        rigs[path.name[: -len(".quality.csv")]] = _quality_stats(path)
        if "quality" not in job.outputs:  # written for the figures of the report only
            path.unlink()
            path.with_suffix(".png").unlink(missing_ok=True)
    if not rigs:
        raise FacecapError(f"{job.name}: nothing baked (no frame solved on any rig)")
    errs = [r["mean_reprojection_px"] for r in rigs.values() if r["mean_reprojection_px"] is not None]
    first = next(iter(rigs.values()))
    return {"frames": first["frames"], "lost": max(r["lost"] for r in rigs.values()),
            "mean_reprojection_px": sum(errs) / len(errs) if errs else None, "rigs": rigs}


def _quality_stats(path: Path) -> dict:
    """Frames, lost frames and mean reprojection of a quality report (solver.evaluation.quality)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    lost = sum(r["lost"].strip() in ("1", "True", "true") for r in rows)
    errs = [float(r["reprojection_mean_px"]) for r in rows if r["reprojection_mean_px"].strip()]
    errs = [e for e in errs if math.isfinite(e)]
    return {"frames": len(rows), "lost": lost, "mean_reprojection_px": sum(errs) / len(errs) if errs else None}


def main(argv: list[str]) -> int:
    from solver.jobs.command import run_command
    from solver.jobs.runner import PYTHON

    args = build_parser().parse_args(argv)
    args.manifest = str(args.manifest)
    if args.blender:
        job_argv = [args.blender, "-b", "--factory-startup", "-P", str(Path(__file__).with_name("batch.py")),
                    "--", "--manifest"]
    else:
        job_argv = [PYTHON, "-m", "facecap_addon.batch", "--manifest"]
    try:
        with interrupts_as_exceptions(), print_warnings_as_lines("facecap batch: warning: "):
            return run_command(args, "blender", solve_job, job_argv, log=lambda m: print(f"facecap: {m}", flush=True))
    except (FacecapError, OSError) as exc:
        print(f"facecap batch: error: {one_line(exc)}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt as exc:
        print("facecap batch: interrupted", file=sys.stderr, flush=True)
        code = exit_code(exc)
    release_after_interrupt()
    return code
