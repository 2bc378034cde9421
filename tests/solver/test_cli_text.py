"""What the command line prints about itself: ``--help`` without reST markup, ``--version``."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import solver
from solver.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
# reST the docstrings use: ``literal``, `interpreted`, :role:`target`, **strong**, a closing "::"
MARKUP = re.compile(r"`|:[a-z]+:`|\*\*|\w::$", re.MULTILINE)


def _parsers(parser: argparse.ArgumentParser):
    yield parser.prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def _markup(text: str) -> list[str]:
    return [line for line in text.splitlines() if MARKUP.search(line)]


def test_no_help_text_of_any_command_has_rest_markup():
    parsers = dict(_parsers(build_parser()))
    assert len(parsers) >= 10 and "python -m solver solve" in parsers   # the top parser and every command
    leaks = {prog: _markup(p.format_help()) for prog, p in parsers.items()}
    assert not {prog: lines for prog, lines in leaks.items() if lines}


def test_the_markup_check_can_fail():
    p = argparse.ArgumentParser(description="see :func:`x` and ``--rig``")
    assert len(_markup(p.format_help())) == 1


def test_help_as_a_user_runs_it():
    r = subprocess.run([sys.executable, "-m", "solver", "retarget", "--help"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0 and "solver.retarget.mapping" in r.stdout and not _markup(r.stdout)


def test_batch_help_has_no_rest_markup(capsys):
    pytest.importorskip("bpy")
    from facecap_addon.batch import build_parser as batch_parser

    assert not _markup(batch_parser().format_help())


def test_version_is_printed_from_one_place(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"facecap {solver.__version__}"
    r = subprocess.run([sys.executable, "-m", "solver", "--version"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"facecap {solver.__version__}"


def test_batch_version(capsys):
    pytest.importorskip("bpy")
    from facecap_addon.batch import main as batch_main

    with pytest.raises(SystemExit) as info:
        batch_main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"facecap {solver.__version__}"


def test_package_and_extension_carry_the_same_version():
    """The version is written in solver/__init__.py; the packaging files must agree with it."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["version"]
    assert pyproject == manifest == solver.__version__
