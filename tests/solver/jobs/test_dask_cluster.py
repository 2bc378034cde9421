"""The manifest on a real Dask cluster started here (``dask scheduler`` + two ``dask worker``
processes on 127.0.0.1): 12 takes × 2 rigs, one take corrupt, a worker killed mid-run, a re-run
that skips everything, ``--force`` that redoes it."""

from __future__ import annotations

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests.addon.test_addon_helpers import ROOT
from tests.solver.jobs.jobs_helpers import make_takes

distributed = pytest.importorskip("distributed", reason="needs Dask's distributed: pip install 'facecap[farm]'")
psutil = pytest.importorskip("psutil", reason="needs psutil (installed with distributed)")

pytestmark = pytest.mark.slow
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
N_TAKES, CORRUPT = 12, 11


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _client(address: str, scheduler: subprocess.Popen, log: Path, deadline_s: float = 180.0):
    """A client of the scheduler, retried while it starts: on a loaded machine the scheduler can
    accept a connection and close it during its own start-up (CI saw ``CommClosedError: Stream is
    closed`` in the handshake), which is not a failure of what the test checks."""
    deadline = time.monotonic() + deadline_s
    while True:
        if scheduler.poll() is not None:
            pytest.fail(f"the dask scheduler exited ({scheduler.returncode}):\n{log.read_text()[-2000:]}")
        try:
            return distributed.Client(address, timeout=30)
        except (OSError, TimeoutError, distributed.comm.core.CommClosedError):
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)


@pytest.fixture
def cluster(tmp_path):
    """A scheduler and two single-thread workers (no nanny: killing the worker kills the worker),
    started with Dask's own commands and torn down after the test."""
    dask = Path(sys.executable).with_name("dask")
    dask = str(dask) if dask.exists() else shutil.which("dask")
    if not dask:
        pytest.skip("the 'dask' command is not installed")
    address = f"tcp://127.0.0.1:{_free_port()}"
    procs = []
    log = open(tmp_path / "dask.log", "w")

    def start(*args):
        procs.append(subprocess.Popen([dask, *args], env=ENV, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path))
        return procs[-1]

    def add_worker():
        return start("worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1", "--no-dashboard")

    start("scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard")
    workers = [add_worker(), add_worker()]

    def wait_for(n):
        with _client(address, procs[0], tmp_path / "dask.log") as client:
            client.wait_for_workers(n, timeout=180)
    try:
        wait_for(2)
        yield SimpleNamespace(address=address, workers=workers, add_worker=add_worker, wait_for=wait_for)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def _run(manifest, address, *flags) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", "run-manifest", str(manifest), "--scheduler", address,
                           *flags], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)


def _report(out) -> dict[str, dict]:
    with open(out / "facecap-report.csv", newline="") as fh:
        return {row["take"]: row for row in csv.DictReader(fh)}


def _job_child(worker):
    """A job process the worker is running (its ``--job`` name), or None."""
    for child in worker.children():
        try:
            argv = child.cmdline()
        except psutil.Error:
            continue
        if "--job" in argv:
            return child, argv[argv.index("--job") + 1]
    return None


def _check_outputs(out, names):
    """Every solved take: a done stamp, every output it lists whole, nothing half-written left."""
    for name in names:
        stamp = json.loads((out / name / "facecap-job.json").read_text())
        assert stamp["status"] == "done", (name, stamp)
        assert set(stamp["record"]["outputs"]) == {"rigA.csv", "rigA.llf.csv", "rigB.csv", "rigB.llf.csv"}
        for rig in ("rigA", "rigB"):
            with open(out / name / f"{rig}.csv", newline="") as fh:
                assert len(list(csv.DictReader(fh))) == 6, (name, rig)
    hidden = [p for p in out.rglob(".*")]
    assert not hidden, hidden          # no staging folder, no temporary file


def test_cluster_runs_resumes_and_survives_a_killed_worker(tmp_path, cluster):
    share = tmp_path / "share"
    manifest = make_takes(share, N_TAKES, corrupt=(CORRUPT,), outputs=("weights", "llf"))
    out = share / "out"
    names = [f"t{i:02d}" for i in range(N_TAKES)]
    coordinator = subprocess.Popen([sys.executable, "-m", "solver", "run-manifest", str(manifest),
                                    "--scheduler", cluster.address], cwd=ROOT, env=ENV, text=True,
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    victim = psutil.Process(cluster.workers[0].pid)
    deadline = time.monotonic() + 120
    found = None
    while found is None:
        assert coordinator.poll() is None, coordinator.communicate()
        assert time.monotonic() < deadline, "worker 0 never started a job"
        found = _job_child(victim)
        time.sleep(0.02)
    job_process, killed_take = found
    victim.kill()                                          # SIGKILL the worker mid-job
    finished_before = (out / killed_take / "facecap-job.json").exists()   # (a job done in that instant)
    stdout, stderr = coordinator.communicate(timeout=300)
    assert coordinator.returncode == 1, stdout + stderr   # 1: a take failed, recorded

    gone, alive = psutil.wait_procs([job_process], timeout=20)
    assert not alive, "the killed worker's job process is still running"
    rows = _report(out)
    assert [n for n, r in rows.items() if r["status"] != "done"] == [names[CORRUPT]]
    assert rows[names[CORRUPT]]["status"] == "failed" and "t11.csv" in rows[names[CORRUPT]]["error"]
    assert all(rows[n]["frames"] == "6" and rows[n]["lost_frames"] == "1" for n in names if n != names[CORRUPT])
    if killed_take != names[CORRUPT] and not finished_before:   # the killed job ran again, on the other worker
        stamp = json.loads((out / killed_take / "facecap-job.json").read_text())
        assert stamp["status"] == "done" and not stamp["record"]["host"].endswith(f":{victim.pid}")
    _check_outputs(out, [n for n in names if n != names[CORRUPT]])
    assert "11 solved, 0 skipped (done before), 1 failed" in (out / "facecap-report.txt").read_text()

    cluster.add_worker()               # the TD replaces the lost worker
    cluster.wait_for(2)
    make_takes(share, N_TAKES, outputs=("weights", "llf"))   # the corrupt take repaired
    stamps = {n: (out / n / "facecap-job.json").read_text() for n in names}
    second = _run(manifest, cluster.address)
    assert second.returncode == 0, second.stdout + second.stderr
    assert "11 of 12 takes are done already" in second.stdout
    assert [n for n, r in _report(out).items() if r["status"] == "done"] == [names[CORRUPT]]

    third = _run(manifest, cluster.address)   # nothing changed: everything skipped, nothing run
    assert third.returncode == 0 and "12 of 12 takes are done already" in third.stdout, third.stdout
    assert {r["status"] for r in _report(out).values()} == {"skipped"}
    assert all((out / n / "facecap-job.json").read_text() == stamps[n] for n in names if n != names[CORRUPT])

    forced = _run(manifest, cluster.address, "--force")
    assert forced.returncode == 0, forced.stdout + forced.stderr
    assert {r["status"] for r in _report(out).values()} == {"done"}
    assert all((out / n / "facecap-job.json").read_text() != stamps[n] for n in names)
    _check_outputs(out, names)


def test_a_scheduler_address_where_no_dask_answers_is_one_error_within_the_timeout():
    """Something that accepts the connection but never speaks Dask (a web server on the port) held
    ``Client`` past 120 s: its timeout covers the connection, not the handshake."""
    import threading

    from solver.errors import FacecapError
    from solver.jobs.dask_runner import DaskPool

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen()
    accepted = []
    threading.Thread(target=lambda: accepted.append(silent.accept()), daemon=True).start()
    raised = []

    def connect() -> None:   # in a thread, so that a hang fails the test instead of hanging the suite
        try:
            DaskPool(f"tcp://127.0.0.1:{silent.getsockname()[1]}", timeout=1.0)
        except FacecapError as exc:
            raised.append(str(exc))

    worker = threading.Thread(target=connect, daemon=True)
    worker.start()
    worker.join(30.0)
    silent.close()
    assert not worker.is_alive(), "DaskPool hung on a port where no Dask scheduler answers"
    assert raised and "no Dask scheduler answered within 6 s" in raised[0], raised
