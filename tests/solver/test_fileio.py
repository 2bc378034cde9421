"""solver.fileio: the one atomic writer, input-file checks, output-path checks, SIGTERM as Ctrl-C."""

from __future__ import annotations

import os
import signal
import stat

import numpy as np
import pytest

from solver.errors import InputFileError, OutputFileError
from solver.fileio import (Terminated, atomic_open, atomic_path, atomic_save_npz, atomic_write_text,
                           check_input_file, check_output_path, exit_code, interrupts_as_exceptions, read_npz)


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name or p.name.startswith(".facecap"))


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt(), SystemExit(3), Terminated()])
def test_any_exception_keeps_the_old_file_and_removes_the_temporary(tmp_path, exc):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    with pytest.raises(type(exc)):
        with atomic_open(target) as fh:
            fh.write("half a new fi")
            raise exc
    assert target.read_text() == "old\n"
    assert leftovers(tmp_path) == []


def test_outputs_get_normal_permissions(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.csv", "x\n")
        atomic_save_npz(tmp_path / "b.npz", x=np.zeros(2))
        (tmp_path / "c.json").write_text("{}")
        os.chmod(tmp_path / "c.json", 0o600)
        atomic_write_text(tmp_path / "c.json", "[]")
    finally:
        os.umask(old)
    mode = lambda name: stat.S_IMODE((tmp_path / name).stat().st_mode)  # noqa: E731
    assert (mode("a.csv"), mode("b.npz"), mode("c.json")) == (0o640, 0o640, 0o640)  # 0600 from before: fixed
    assert (tmp_path / "c.json").read_text() == "[]" and leftovers(tmp_path) == []
    assert np.load(tmp_path / "b.npz")["x"].tolist() == [0.0, 0.0]


def test_atomic_path_keeps_the_suffix_for_format_sniffing_writers(tmp_path):
    import cv2

    with atomic_path(tmp_path / "sheet.png") as tmp:
        assert tmp.name.endswith(".png") and tmp.parent == tmp_path
        assert cv2.imwrite(str(tmp), np.zeros((4, 4, 3), np.uint8))
    assert cv2.imread(str(tmp_path / "sheet.png")).shape == (4, 4, 3)
    assert leftovers(tmp_path) == []


def test_write_errors_are_output_file_errors(tmp_path, monkeypatch):
    import errno

    import solver.fileio as fileio

    def fail(*_a):
        raise OSError(errno.EROFS, "Read-only file system")
    monkeypatch.setattr(fileio.os, "replace", fail)
    with pytest.raises(OutputFileError, match="out.txt: cannot write .Read-only file system.; the folder is on a"):
        atomic_write_text(tmp_path / "out.txt", "x")
    assert leftovers(tmp_path) == [] and not (tmp_path / "out.txt").exists()


def test_check_input_file(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(InputFileError, match="is a FIFO"):
        check_input_file(tmp_path / "fifo", "landmark file")
    with pytest.raises(InputFileError, match="is a folder"):
        check_input_file(tmp_path, "landmark file")
    with pytest.raises(InputFileError, match="landmark file not found"):
        check_input_file(tmp_path / "none", "landmark file")
    (tmp_path / "big").write_bytes(b"x" * 2000)
    with pytest.raises(InputFileError, match="too large"):
        check_input_file(tmp_path / "big", "camera file", max_bytes=1000)
    assert check_input_file(tmp_path / "big", "camera file") == tmp_path / "big"


def test_check_output_path(tmp_path, monkeypatch):
    (tmp_path / "in.csv").write_text("x")
    os.symlink(tmp_path / "in.csv", tmp_path / "alias.csv")
    (tmp_path / "dir.csv").mkdir()
    (tmp_path / "file").write_text("")
    ok = tmp_path / "new" / "deeper" / "w.csv"
    assert check_output_path(ok, [tmp_path / "in.csv"]) == ok
    assert not (tmp_path / "new").exists() and leftovers(tmp_path) == []   # nothing made yet
    cases = [(tmp_path / "alias.csv", [tmp_path / "in.csv"], "is also an input"),
             (tmp_path / "a.csv", [tmp_path / "a.csv"], "is also an input or another output"),
             (tmp_path / "dir.csv", [], "is a folder"),
             (tmp_path / "file" / "w.csv", [], "is a file, not a folder"),
             ("/dev/null", [], "not a regular file")]
    for path, inputs, message in cases:
        with pytest.raises(OutputFileError, match=message):
            check_output_path(path, inputs)
    with pytest.raises(OutputFileError, match="use a name ending in .npz"):
        check_output_path(tmp_path / "m.json", suffixes=(".npz",))
    with pytest.raises(OutputFileError, match="cannot create files in /proc"):
        check_output_path("/proc/facecap/w.csv")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write read-only files")
def test_read_only_output_file(tmp_path):
    (tmp_path / "ro.csv").write_text("x")
    os.chmod(tmp_path / "ro.csv", 0o444)
    with pytest.raises(OutputFileError, match="read-only"):
        check_output_path(tmp_path / "ro.csv")


def test_read_npz_round_trip_and_damage(tmp_path):
    atomic_save_npz(tmp_path / "a.npz", x=np.arange(3.0), name=np.array("rig"))
    data = read_npz(tmp_path / "a.npz", "rig")
    assert data["x"].tolist() == [0.0, 1.0, 2.0] and str(data["name"]) == "rig"
    (tmp_path / "b.npz").write_bytes((tmp_path / "a.npz").read_bytes()[:100])
    with pytest.raises(InputFileError, match="b.npz: not a readable rig .npz"):
        read_npz(tmp_path / "b.npz", "rig")


def test_sigterm_raises_terminated_inside_and_nothing_outside(tmp_path):
    target = tmp_path / "out.csv"
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated) as info:
        with interrupts_as_exceptions():
            with atomic_open(target) as fh:
                fh.write("partial")
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # the handler runs between bytecodes
                    pass
    assert exit_code(info.value) == 143 and exit_code(KeyboardInterrupt()) == 130
    assert not target.exists() and leftovers(tmp_path) == []
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is gone after the block


# ------------------------------------------------------------------ the output plan (issue 18)
from solver.fileio import OutputPlan  # noqa: E402  (the plan's tests, kept together)


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt(), Terminated()])
def test_output_plan_is_all_or_nothing(tmp_path, exc):
    old = tmp_path / "a.csv"
    old.write_text("old\n")
    plan = OutputPlan([])
    a, b = plan.add(old), plan.add(tmp_path / "new" / "deeper" / "b.png", "--heatmap")
    with pytest.raises(type(exc)):
        with plan:
            atomic_write_text(plan.staged(a), "new\n")
            atomic_write_text(plan.staged(b), "png")
            raise exc
    assert old.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]   # no staging folder, no made folder


def test_output_plan_writes_everything_at_the_end(tmp_path):
    plan = OutputPlan([])
    a, b = plan.add(tmp_path / "a.csv"), plan.add(tmp_path / "sub" / "b.csv", "--report")
    with plan:
        atomic_write_text(plan.staged(a), "A")
        atomic_write_text(plan.staged(b), "B")
        assert not a.exists() and not b.exists()          # nothing in place before the block ends
    assert a.read_text() == "A" and b.read_text() == "B" and plan.written == [a, b]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.csv", "b.csv", "sub"]


def test_output_plan_refuses_inputs_each_other_folders_and_escapes(tmp_path):
    inp = tmp_path / "in.csv"
    inp.write_text("x\n")
    os.link(inp, tmp_path / "hard.csv")
    os.symlink(inp, tmp_path / "soft.csv")
    plan = OutputPlan([inp])
    for spelling in (inp, tmp_path / "." / "in.csv", tmp_path / "hard.csv", tmp_path / "soft.csv"):
        with pytest.raises(OutputFileError, match="is also an input"):
            plan.add(spelling)
    plan.add(tmp_path / "out.csv")
    with pytest.raises(OutputFileError, match="is also an input or another output"):
        plan.add(tmp_path / "sub" / ".." / "out.csv", "--report")
    with pytest.raises(OutputFileError, match="names a folder"):
        plan.add(str(tmp_path / "newdir") + "/")
    with pytest.raises(OutputFileError, match="outside the output folder"):
        plan.add(tmp_path / "takes" / ".." / ".." / "evil.csv", "take", within=tmp_path / "takes")
    assert not (tmp_path / "newdir").exists()


def test_solve_keeps_the_old_output_when_a_sidecar_fails(tmp_path, monkeypatch):
    """The quality plot fails after the weights were computed: the old weights file stays
    byte-identical and no report is left (all or nothing)."""
    import solver.evaluation.quality as quality
    from solver.cli import main
    from tests.robustness.hostile_helpers import make_case, solve_argv

    d = make_case(tmp_path / "case")
    (d / "w.csv").write_text("old weights\n")

    def broken(*_a, **_k):
        raise OutputFileError("the plot cannot be written (simulated)")

    monkeypatch.setattr(quality, "plot_quality", broken)
    argv = [str(a) for a in solve_argv(d, "w.csv")]
    argv.remove("--no-quality")
    assert main(argv) == 2
    assert (d / "w.csv").read_text() == "old weights\n"
    assert not (d / "w.quality.csv").exists() and not list(d.glob(".facecap-stage.*"))
    monkeypatch.undo()
    assert main(argv) == 0
    assert {"w.csv", "w.quality.csv", "w.quality.png"} <= {p.name for p in d.iterdir()}


def test_an_interrupt_wrapped_by_the_code_it_landed_in_is_still_an_interrupt(monkeypatch, capsys):
    """Ctrl-C during an import whose class body runs ``__set_name__`` comes out as a RuntimeError
    raised from the KeyboardInterrupt (seen in ``landmarks`` while MediaPipe loaded matplotlib): it
    leaves :func:`interrupts_as_exceptions` as the interrupt, so the command stops as interrupted,
    exit 143 / 130, with no traceback; any other error still surfaces."""
    from solver import cli
    from solver.commands import aam_cmd
    from solver.fileio import interrupt_behind

    def wrapped(_args):
        try:
            raise Terminated()
        except KeyboardInterrupt as exc:
            raise RuntimeError("Error calling __set_name__") from exc

    assert interrupt_behind(RuntimeError("x")) is None
    with pytest.raises(Terminated):
        with interrupts_as_exceptions():
            wrapped(None)
    monkeypatch.setattr(aam_cmd, "run", wrapped)
    assert cli.main(["train-aam", "--video", "v.mp4", "--landmarks", "l.csv", "--out", "a.npz"]) == 143
    assert capsys.readouterr().err.strip() == "terminated"

    def plain(_args):
        raise RuntimeError("a real bug")

    monkeypatch.setattr(aam_cmd, "run", plain)
    with pytest.raises(RuntimeError, match="a real bug"):
        cli.main(["train-aam", "--video", "v.mp4", "--landmarks", "l.csv", "--out", "a.npz"])
