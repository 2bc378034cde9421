"""Run a manifest's jobs: skip what is done, solve the rest each in a fresh process, report.

One job = one take (all its rigs). Its life:

1. **Current?** Its *fingerprint* — SHA-256 over the content of every input (video, landmarks,
   camera, AAM, .blend, each rig's files, landmark vertices, prior), the job's settings and the
   facecap version — is compared with the stamp beside its outputs (``<take dir>/facecap-job.json``;
   ``facecap-job.blender.json`` for the Blender batch). A ``done`` stamp with the same fingerprint
   and every output it lists present: skipped (unless ``force``). The settings hold the inputs'
   absolute paths, so a manifest moved to another mount point redoes its takes.
2. **Solve** in the job's own process (:func:`run_job`), into a hidden staging folder inside the
   take's folder (so the renames below stay on one file system); the stamp is removed first.
3. **Publish**: every staged file is renamed into place (``os.replace``: each file appears whole
   or not at all), then the stamp is written (atomically). A job killed anywhere before that
   leaves no stamp, so the next run redoes it; its staging folder is removed by the job itself
   (SIGTERM cleans up like Ctrl-C), or else by the next run's coordinator.
4. **Fail**: any error is recorded in the stamp as ``failed`` with its one line, and the other
   jobs go on.

The pool (:func:`run_jobs`) has one code path for every scheduler: a *task* is
:func:`launch_job` — start the job's command as a subprocess, wait, read the record it prints —
submitted to an executor with ``submit`` and ``as_completed``. Locally that is the standard
library's :class:`~concurrent.futures.ThreadPoolExecutor` (:class:`LocalPool`): its threads only
wait on processes, so no Dask is needed on a workstation and nothing is pickled; on a cluster it is
a Dask ``distributed.Client`` (:mod:`solver.jobs.dask_runner`) running the very same task. The
fresh process per job means a crash (or a leak) in one take never takes a worker down, and the
job process dies with its worker (``PR_SET_PDEATHSIG`` on Linux), so a worker killed mid-job leaves
no job running on behind the scheduler's back when it reruns the job elsewhere.
"""

from __future__ import annotations

import concurrent.futures
import csv
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ..errors import FacecapError, one_line
from ..fileio import atomic_write_text, reraise_interrupt
from .manifest import Job, Manifest

STAMPS = {"solver": "facecap-job.json", "blender": "facecap-job.blender.json"}
STAGE_PREFIX = ".facecap-stage-"
#: The line a job process prints last: its record as JSON (read by :func:`launch_job`).
RECORD_PREFIX = "facecap-job-record: "
#: Stands for the worker's own Python in a job command (a cluster's machines differ).
PYTHON = "{python}"


@dataclass
class JobRecord:
    """What happened to one job (a row of the report; the stamp holds it too)."""

    name: str
    status: str                      # done | skipped | failed
    frames: int | None = None
    lost: int | None = None
    mean_reprojection_px: float | None = None
    wall_s: float | None = None
    error: str = ""
    rigs: dict = field(default_factory=dict)       # rig → {frames, lost, mean_reprojection_px}
    outputs: list = field(default_factory=list)    # file names in the take's folder
    host: str = ""

    @classmethod
    def from_dict(cls, d: dict) -> "JobRecord":
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


# ---------------------------------------------------------------------------------- fingerprint
def content_hash(path: Path) -> str:
    """SHA-256 of a file's bytes, or of a folder's files (relative names and contents, sorted;
    hidden files left out)."""
    h = hashlib.sha256()
    path = Path(path)
    files = [path] if path.is_file() else sorted(
        p for p in path.rglob("*") if p.is_file() and not any(s.startswith(".") for s in p.relative_to(path).parts))
    for f in files:
        h.update(str(f.relative_to(path) if f != path else "").encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def fingerprint(job: Job, kind: str) -> str:
    """The job's fingerprint: inputs' contents + settings + facecap version (see the module docstring)."""
    from .. import __version__

    payload = {"kind": kind, "facecap": __version__, "writes": job.writes(kind),
               "settings": job.settings(), "inputs": [content_hash(p) for p in job.input_paths()]}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def stamp_path(job: Job, kind: str) -> Path:
    """Where a job's stamp of ``kind`` lives (beside its outputs)."""
    return job.output_dir / STAMPS[kind]


def read_stamp(job: Job, kind: str) -> dict | None:
    """A job's stamp of ``kind``, or None when there is none or it cannot be read."""
    try:
        return json.loads(stamp_path(job, kind).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def skipped_record(job: Job, kind: str, fp: str) -> JobRecord | None:
    """The job's stamped record, marked ``skipped``, when it is current: a ``done`` stamp with this
    fingerprint and every output it lists present; else None (the stamp is read once)."""
    stamp = read_stamp(job, kind)
    if (stamp is not None and stamp.get("status") == "done" and stamp.get("fingerprint") == fp
            and all((job.output_dir / name).is_file() for name in stamp.get("record", {}).get("outputs", []))):
        return _skipped(JobRecord.from_dict(stamp["record"]))
    return None


def remove_stale_stages(job: Job) -> None:
    """Staging folders a killed job left behind (only the coordinator calls this, before it starts
    the job: no process of this job is running then)."""
    if job.output_dir.is_dir():
        for p in job.output_dir.glob(STAGE_PREFIX + "*"):
            shutil.rmtree(p, ignore_errors=True)


# ---------------------------------------------------------------------------------- one job
def run_job(job: Job, kind: str, solve: Callable[[Job, Path], dict], force: bool = False) -> JobRecord:
    """Run one job in this process: skip it if current, else solve, publish and stamp it.

    Parameters
    ----------
    job : Job
    kind : {"solver", "blender"}
    solve : callable
        ``solve(job, stage)`` writes the job's outputs into the folder ``stage`` and returns
        ``{"frames", "lost", "mean_reprojection_px", "rigs"}``; a :class:`FacecapError` (or any
        exception) fails the job with its one line.
    force : bool
        Run even when current.
    """
    import socket

    fp = fingerprint(job, kind)
    current = None if force else skipped_record(job, kind, fp)
    if current is not None:
        return current
    t0 = time.perf_counter()
    host = f"{socket.gethostname()}:{os.getppid()}"
    try:
        job.output_dir.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=job.output_dir))
    except OSError as exc:   # no stamp can be written there either: the record says why
        return JobRecord(job.name, "failed", wall_s=time.perf_counter() - t0, host=host,
                         error=f"{job.output_dir}: cannot write the take's outputs there ({exc.strerror or exc})")
    try:
        stamp_path(job, kind).unlink(missing_ok=True)   # from here on the take is not "done"
        try:
            stats = solve(job, stage)
        except Exception as exc:  # a bug in one take must not stop the others: recorded, named
            reraise_interrupt(exc)   # Ctrl-C / SIGTERM that landed in code which wrapped it: stop
            record = JobRecord(job.name, "failed", wall_s=time.perf_counter() - t0, error=_failure(exc), host=host)
        else:
            outputs = _publish(stage, job.output_dir)
            record = JobRecord(job.name, "done", stats.get("frames"), stats.get("lost"),
                               stats.get("mean_reprojection_px"), time.perf_counter() - t0,
                               rigs=stats.get("rigs", {}), outputs=outputs, host=host)
        atomic_write_text(stamp_path(job, kind), json.dumps(
            {"status": record.status, "fingerprint": fp, "record": asdict(record)}, indent=1) + "\n")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return record


def _skipped(record: JobRecord) -> JobRecord:
    record.status = "skipped"
    return record


def _publish(stage: Path, out_dir: Path) -> list[str]:
    """Rename every staged file into ``out_dir`` (each appears whole); their names, sorted."""
    names = []
    for f in sorted(p for p in stage.rglob("*") if p.is_file()):
        rel = f.relative_to(stage)
        (out_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        os.replace(f, out_dir / rel)
        names.append(rel.as_posix())
    return names


def print_record(record: JobRecord) -> None:
    """The job process's last stdout line: its record, read back by :func:`launch_job`."""
    print(RECORD_PREFIX + json.dumps(asdict(record)), flush=True)


# ---------------------------------------------------------------------------------- the task
def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: SIGTERM the job process when the thread that started it (a worker) goes away."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def launch_job(argv: list[str], name: str, env: dict | None = None) -> dict:
    """The task a pool runs: the job's command in a fresh process; its record as a dict.

    ``argv`` may hold :data:`PYTHON`, replaced by this (worker) process's Python. A process that
    ends without printing its record (killed, crashed) is a ``failed`` record with its exit
    status and the last line it wrote on stderr.
    """
    import socket

    argv = [sys.executable if a == PYTHON else a for a in argv]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors="replace",
                            env={**os.environ, **(env or {})},
                            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    with _LOCK:
        _RUNNING.add(proc)
    try:
        stdout, stderr = proc.communicate()
    finally:
        with _LOCK:
            _RUNNING.discard(proc)
    for line in reversed(stdout.splitlines()):
        if line.startswith(RECORD_PREFIX):
            return json.loads(line[len(RECORD_PREFIX):])
    how = (f"killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exit code {proc.returncode}")
    last = next((ln.strip() for ln in reversed(stderr.splitlines()) if ln.strip()), "")
    return asdict(JobRecord(name, "failed", wall_s=time.perf_counter() - t0, host=socket.gethostname(),
                            error=one_line(f"job process ended ({how}) without finishing"
                                           + (f": {last[:300]}" if last else ""))))


_RUNNING: set = set()          # the job processes this process is waiting on (see LocalPool.terminate)
_LOCK = threading.Lock()


# ---------------------------------------------------------------------------------- the pool
class LocalPool:
    """``workers`` job processes at a time on this machine (threads that each wait on one)."""

    def __init__(self, workers: int) -> None:
        self._ex = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, workers))

    def submit(self, fn, *args, key: str | None = None):
        return self._ex.submit(fn, *args)

    def as_completed(self, futures):
        return concurrent.futures.as_completed(futures)

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)

    def terminate(self) -> None:
        """Ctrl-C / SIGTERM of the run: stop the job processes (SIGTERM: each removes its staging
        folder, nothing half-written is published) instead of waiting for them."""
        with _LOCK:
            for proc in _RUNNING:
                proc.terminate()


def jobs_for(manifest: Manifest, kind: str, only: Iterable[str] = ()) -> list[Job]:
    """The manifest's jobs that write something for ``kind`` (all, or the ``only`` names)."""
    only = list(only)
    jobs = [manifest.job(n) for n in only] if only else list(manifest.jobs)
    return [j for j in jobs if j.writes(kind)]


def run_jobs(jobs: list[Job], kind: str, command: Callable[[Job], list[str]], pool, force: bool = False,
             log: Callable[[str], None] = print) -> list[JobRecord]:
    """Skip the current jobs, run the others through ``pool``; the records in the jobs' order.

    ``command(job)`` is the job process's argv (see :func:`launch_job`); ``pool`` has
    ``submit(fn, *args, key=…)`` and ``as_completed(futures)`` (:class:`LocalPool`,
    :class:`solver.jobs.dask_runner.DaskPool`).
    """
    records: dict[str, JobRecord] = {}
    futures = {}
    for job in jobs:
        current = None if force else skipped_record(job, kind, fingerprint(job, kind))
        if current is not None:
            records[job.name] = current
            continue
        remove_stale_stages(job)
        futures[pool.submit(launch_job, command(job), job.name, key=f"facecap-{kind}-{job.name}-{os.urandom(4).hex()}")] = job
    skipped = len(records)
    if skipped:
        log(f"{skipped} of {len(jobs)} takes are done already (unchanged inputs and settings): skipped")
    for n, fut in enumerate(pool.as_completed(list(futures)), 1):
        job = futures[fut]
        try:
            record = JobRecord.from_dict(fut.result())
        except Exception as exc:  # the scheduler gave up on it (e.g. it killed several workers)
            record = JobRecord(job.name, "failed", error=f"the scheduler lost the job: {one_line(exc)}")
        records[job.name] = record
        log(f"[{n}/{len(futures)}] {summary_line(record)}")
    return [records[j.name] for j in jobs]


def _failure(exc: Exception) -> str:
    """A failed job's one line: the error itself for what a take's input or the machine can cause,
    "internal error …" naming anything else (a bug)."""
    if isinstance(exc, (FacecapError, OSError, ValueError, RuntimeError, MemoryError)):
        return one_line(exc)
    return f"internal error {type(exc).__name__}: {one_line(exc)}"


def summary_line(r: JobRecord) -> str:
    """One line for the report: a job's status, frames, lost frames, mean reprojection and wall time."""
    if r.status == "failed":
        return f"{r.name}: failed: {r.error}"
    err = "n/a" if r.mean_reprojection_px is None else f"{r.mean_reprojection_px:.2f} px"
    return (f"{r.name}: {r.status}, {r.frames} frames, {r.lost} lost, mean reprojection {err}, "
            f"{(r.wall_s or 0):.1f} s")


# ---------------------------------------------------------------------------------- the report
REPORT_COLUMNS = ("take", "status", "frames", "lost_frames", "mean_reprojection_px", "wall_s", "rigs", "error")


def write_report(records: list[JobRecord], out_dir: Path, kind: str) -> tuple[Path, Path]:
    """``facecap-report.csv`` (one row per take) and ``facecap-report.txt`` (a short summary) in
    ``out_dir`` (``.blender`` before the suffix for the Blender batch), both atomic."""
    stem = "facecap-report" + ("" if kind == "solver" else f".{kind}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(REPORT_COLUMNS)
    for r in records:
        rigs = ";".join(f"{k}={v['mean_reprojection_px']:.3f}" if v.get("mean_reprojection_px") is not None
                        else f"{k}=n/a" for k, v in r.rigs.items())
        err = "" if r.mean_reprojection_px is None else f"{r.mean_reprojection_px:.3f}"
        w.writerow([r.name, r.status, "" if r.frames is None else r.frames, "" if r.lost is None else r.lost,
                    err, "" if r.wall_s is None else f"{r.wall_s:.2f}", rigs, r.error])
    csv_path, txt_path = out_dir / f"{stem}.csv", out_dir / f"{stem}.txt"
    atomic_write_text(csv_path, buf.getvalue())
    atomic_write_text(txt_path, report_text(records))
    return csv_path, txt_path


def report_text(records: list[JobRecord]) -> str:
    """The short text report of a run: counts per status, frames, lost frames and wall time."""
    counts = {s: sum(r.status == s for r in records) for s in ("done", "skipped", "failed")}
    solved = [r for r in records if r.status != "failed"]
    lines = [f"{len(records)} takes: {counts['done']} solved, {counts['skipped']} skipped (done before), "
             f"{counts['failed']} failed",
             f"frames {sum(r.frames or 0 for r in solved)}, lost {sum(r.lost or 0 for r in solved)}; "
             f"wall time of the solved takes {sum(r.wall_s or 0 for r in records if r.status == 'done'):.1f} s"]
    lines += [f"failed: {r.name}: {r.error}" for r in records if r.status == "failed"]
    return "\n".join(lines) + "\n"
