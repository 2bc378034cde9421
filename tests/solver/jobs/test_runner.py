"""Running a manifest on this machine: skip / resume / force, failures recorded, staged outputs,
the report, ``--job`` and ``--emit-commands``."""

from __future__ import annotations

import csv
import json
import shlex
import subprocess
import sys

import pytest

from solver.cli import main
from solver.errors import FacecapError
from solver.jobs.manifest import load_manifest
from solver.jobs.runner import STAGE_PREFIX, JobRecord, launch_job, read_stamp, run_job
from tests.addon.test_addon_helpers import ROOT
from tests.solver.jobs.jobs_helpers import make_takes


def _report(folder) -> dict[str, dict]:
    with open(folder / "out" / "facecap-report.csv", newline="") as fh:
        return {row["take"]: row for row in csv.DictReader(fh)}


def _stage_dirs(folder) -> list:
    return list((folder / "out").rglob(STAGE_PREFIX + "*"))


def test_job_in_process_writes_outputs_stamp_and_record(tmp_path, capsys):
    manifest = make_takes(tmp_path, n_takes=1)
    assert main(["run-manifest", str(manifest), "--job", "t00"]) == 0
    out = capsys.readouterr().out.splitlines()
    record = json.loads(out[-1].split(": ", 1)[1])
    assert record["status"] == "done" and record["frames"] == 6 and record["lost"] == 1
    assert set(record["rigs"]) == {"rigA", "rigB"} and record["rigs"]["rigA"]["mean_reprojection_px"] < 1.0
    take = tmp_path / "out" / "t00"
    assert sorted(record["outputs"]) == sorted(p.name for p in take.iterdir() if p.name != "facecap-job.json")
    assert {"rigA.csv", "rigA.llf.csv", "rigA.quality.csv", "rigB.csv"} <= set(record["outputs"])
    with open(take / "rigA.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 6
    assert read_stamp(load_manifest(manifest).jobs[0], "solver")["status"] == "done"
    assert not _stage_dirs(tmp_path)
    # done, same inputs and settings: skipped without solving
    assert main(["run-manifest", str(manifest), "--job", "t00"]) == 0
    assert "t00: skipped" in capsys.readouterr().out


def test_a_failing_job_leaves_no_output_and_is_recorded(tmp_path):
    job = load_manifest(make_takes(tmp_path, n_takes=1)).jobs[0]

    def half_then_fail(job, stage):
        (stage / "rigA.csv").write_text("half")
        raise FacecapError("rigB: something is wrong\nwith two lines")

    record = run_job(job, "solver", half_then_fail)
    assert record.status == "failed" and record.error == "rigB: something is wrong\\nwith two lines"
    assert [p.name for p in job.output_dir.iterdir()] == ["facecap-job.json"]
    assert read_stamp(job, "solver")["status"] == "failed"

    def bug(job, stage):
        raise ZeroDivisionError("division by zero")

    assert run_job(job, "solver", bug).error == "internal error ZeroDivisionError: division by zero"


def test_an_interrupt_wrapped_by_the_take_stops_the_job_instead_of_failing_it(tmp_path):
    """Ctrl-C or SIGTERM can land in code that wraps what it raises (an import turns it into a
    RuntimeError): the job stops as interrupted, with nothing published and no stamp, instead of
    being recorded as a failed take and the run going on."""
    job = load_manifest(make_takes(tmp_path, n_takes=1)).jobs[0]

    def interrupted(job, stage):
        (stage / "rigA.csv").write_text("half")
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise RuntimeError("Error calling __set_name__ on '_lazy_property' instance") from exc

    with pytest.raises(KeyboardInterrupt):
        run_job(job, "solver", interrupted)
    assert [p.name for p in job.output_dir.iterdir()] == []
    assert read_stamp(job, "solver") is None


@pytest.mark.slow
def test_local_pool_records_failures_skips_resumes_and_forces(tmp_path, capsys):
    manifest = make_takes(tmp_path, n_takes=3, corrupt=(1,))
    assert main(["run-manifest", str(manifest), "--workers", "2"]) == 1      # one take failed
    rows = _report(tmp_path)
    assert [rows[t]["status"] for t in ("t00", "t01", "t02")] == ["done", "failed", "done"]
    assert "t01.csv" in rows["t01"]["error"] and rows["t00"]["frames"] == "6" and rows["t00"]["lost_frames"] == "1"
    assert "rigA=" in rows["t00"]["rigs"] and float(rows["t00"]["mean_reprojection_px"]) > 0
    assert "3 takes: 2 solved, 0 skipped (done before), 1 failed" in (tmp_path / "out" / "facecap-report.txt").read_text()
    first = (tmp_path / "out" / "t00" / "facecap-job.json").read_text()
    capsys.readouterr()

    make_takes(tmp_path, n_takes=3)          # t01 repaired; t00 and t02 rewritten with the same content
    assert main(["run-manifest", str(manifest), "--workers", "2"]) == 0
    assert "2 of 3 takes are done already" in capsys.readouterr().out
    assert [r["status"] for r in _report(tmp_path).values()] == ["skipped", "done", "skipped"]
    assert (tmp_path / "out" / "t00" / "facecap-job.json").read_text() == first

    assert main(["run-manifest", str(manifest), "--force", "--workers", "2"]) == 0
    assert [r["status"] for r in _report(tmp_path).values()] == ["done"] * 3
    assert json.loads((tmp_path / "out" / "t00" / "facecap-job.json").read_text())["record"] != json.loads(first)["record"]

    data = json.loads(manifest.read_text())  # a changed setting redoes the takes
    data["defaults"]["options"]["jaw_mode"] = "contour"
    manifest.write_text(json.dumps(data))
    assert main(["run-manifest", str(manifest), "--workers", "2"]) == 0
    assert [r["status"] for r in _report(tmp_path).values()] == ["done"] * 3
    assert not _stage_dirs(tmp_path)


def test_emit_commands_are_runnable_one_per_take(tmp_path, capsys):
    manifest = make_takes(tmp_path, n_takes=2)
    assert main(["run-manifest", str(manifest), "--emit-commands"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and lines[0].endswith(f"run-manifest {manifest} --job t00")
    proc = subprocess.run(shlex.split(lines[1]), cwd=ROOT, capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "t01: done" in proc.stdout and (tmp_path / "out" / "t01" / "rigB.llf.csv").is_file()
    # the report afterwards, from the stamps: t00 never ran
    assert main(["run-manifest", str(manifest), "--report"]) == 1
    assert [r["status"] for r in _report(tmp_path).values()] == ["failed", "done"]
    assert _report(tmp_path)["t00"]["error"] == "not run yet (no stamp)"


def test_a_killed_job_process_is_a_failed_record(tmp_path):
    record = JobRecord.from_dict(launch_job([sys.executable, "-c", "import os, signal; os.kill(os.getpid(), 9)"], "t"))
    assert record.status == "failed" and "killed by signal 9" in record.error


def test_scheduler_without_distributed_is_one_line(tmp_path, monkeypatch, capsys):
    manifest = make_takes(tmp_path, n_takes=1)
    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed → ImportError
    assert main(["run-manifest", str(manifest), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --scheduler needs Dask's 'distributed' package") and "\n" not in err


@pytest.mark.parametrize("argv, message", [(["--workers", "0"], "--workers 0"),
                                           (["--job", "nope"], "no take named 'nope'")])
def test_bad_flags_are_one_line(tmp_path, capsys, argv, message):
    manifest = make_takes(tmp_path, n_takes=1)
    assert main(["run-manifest", str(manifest), *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_sigterm_stops_the_run_and_its_job_processes(tmp_path):
    """SIGTERM of the run stops the job processes too: no staging folder, no stamp of an unfinished take."""
    import os
    import signal
    import time

    psutil = pytest.importorskip("psutil", reason="needs psutil to find the job processes")
    manifest = make_takes(tmp_path, n_takes=4)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    run = subprocess.Popen([sys.executable, "-m", "solver", "run-manifest", str(manifest), "--workers", "2"],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not _stage_dirs(tmp_path):          # a job is solving
        assert run.poll() is None and time.monotonic() < deadline, run.communicate()
        time.sleep(0.02)
    children = psutil.Process(run.pid).children(recursive=True)
    run.send_signal(signal.SIGTERM)
    _out, err = run.communicate(timeout=120)
    assert run.returncode == 143 and err.strip().endswith("terminated"), err
    _gone, alive = psutil.wait_procs(children, timeout=30)
    assert not alive
    assert not _stage_dirs(tmp_path)
    for take in (tmp_path / "out").iterdir():
        stamp = take / "facecap-job.json"
        if stamp.exists():   # a take finished before the signal: whole
            assert json.loads(stamp.read_text())["status"] in ("done", "failed")
