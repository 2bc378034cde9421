"""The manifest flags and their flow, shared by ``python -m solver run-manifest`` and
``python -m facecap_addon.batch --manifest`` (each passes the function that solves one job in its
process and the command that starts such a process)."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from typing import Callable

from ..errors import FacecapError
from .manifest import Job, load_manifest
from .runner import PYTHON, JobRecord, LocalPool, jobs_for, print_record, read_stamp, run_job, run_jobs, \
    summary_line, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--job``, ``--force``, ``--workers``, ``--scheduler``, ``--emit-commands``, ``--report``."""
    parser.add_argument("--job", metavar="NAME",
                        help="run only this take, in this process (what every job process runs, and "
                             "what --emit-commands prints); exit 0 done or skipped, 2 failed")
    parser.add_argument("--force", action="store_true", help="redo takes that are done already")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="job processes at a time on this machine (default: the number of cores)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:8786",
                        help="run the jobs on this Dask distributed scheduler's workers instead")
    parser.add_argument("--emit-commands", action="store_true",
                        help="print one shell command per take (for Flamenco, OpenCue, Deadline …) and exit")
    parser.add_argument("--report", action="store_true",
                        help="only write the summary report from the takes' stamps (after a farm ran them)")


def run_command(args: argparse.Namespace, kind: str, solve: Callable[[Job, "os.PathLike"], dict],
                job_argv: list[str], log: Callable[[str], None] = print) -> int:
    """The manifest flow: one job here (``--job``), the command list, the report, or all jobs.

    ``job_argv`` starts a job process up to the manifest path (:data:`~solver.jobs.runner.PYTHON`
    for this Python), e.g. ``[PYTHON, "-m", "solver", "run-manifest"]``. Returns the exit code:
    0 all done or skipped, 1 some failed (each recorded), 2 ``--job`` failed.
    """
    if args.workers < 1:
        raise FacecapError(f"--workers {args.workers}: give 1 or more")
    manifest = load_manifest(args.manifest, kind)
    if args.job:
        job = manifest.job(args.job)
        if not job.writes(kind):
            raise FacecapError(f"{manifest.path}: take {job.name} lists no output that this command writes "
                               f"(outputs: {', '.join(job.outputs)})")
        record = run_job(job, kind, solve, args.force)
        print(summary_line(record), flush=True)
        print_record(record)
        if record.status == "failed":
            print(f"error: {record.error}", file=sys.stderr, flush=True)
            return 2
        return 0
    jobs = jobs_for(manifest, kind)
    if not jobs:
        raise FacecapError(f"{manifest.path}: no take lists an output that this command writes")

    def command(job: Job) -> list[str]:
        return [*job_argv, str(manifest.path), "--job", job.name, *(["--force"] if args.force else [])]

    if args.emit_commands:
        for job in jobs:
            print(shlex.join(sys.executable if a == PYTHON else a for a in command(job)))
        return 0
    if args.report:
        records = [_recorded(j, kind) for j in jobs]
    else:
        pool = _pool(args)
        log(f"{len(jobs)} takes × {sum(len(j.rigs) for j in jobs) / len(jobs):.3g} rigs; "
            + (f"scheduler {args.scheduler}" if args.scheduler else f"{args.workers} job processes at a time"))
        try:
            records = run_jobs(jobs, kind, command, pool, args.force, log)
        except KeyboardInterrupt:
            pool.terminate()
            raise
        finally:
            pool.close()
    csv_path, txt_path = write_report(records, manifest.output_dir, kind)
    print(txt_path.read_text(encoding="utf-8").rstrip())
    print(f"wrote {csv_path}, {txt_path}")
    return 1 if any(r.status == "failed" for r in records) else 0


def _pool(args):
    if args.scheduler:
        from .dask_runner import DaskPool

        return DaskPool(args.scheduler)
    return LocalPool(args.workers)


def _recorded(job: Job, kind: str) -> JobRecord:
    stamp = read_stamp(job, kind)
    if stamp is None:
        return JobRecord(job.name, "failed", error="not run yet (no stamp)")
    return JobRecord.from_dict(stamp["record"])
