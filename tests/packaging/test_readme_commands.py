"""Issue 17: every command the README shows still exists — its module, sub-command, script and flags.

The README's ```` ``` ```` blocks and inline code are parsed for ``python -m solver …``,
``python -m facecap_addon.batch …`` / ``blender … -P facecap_addon/batch.py -- …``,
``python -m sample_scenes.demo …`` and ``tools/…`` / ``benchmarks/…`` scripts. Flags are checked
against the real argparse parsers of the modules and, for scripts, against the ``add_argument``
calls in their source (read with :mod:`ast`, without running the script). Inline code that is only
flags (``--jaw-mode``) must be a flag of some parser; inline project paths must exist. Fast: nothing
is run, only parsers are built.
"""

from __future__ import annotations

import argparse
import ast
import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"

FLAG = re.compile(r"(?<![\w-])--[A-Za-z][\w-]*")
PREFIX = re.compile(r"^(?:\$\s*)?(?:[A-Z_]+=\S*\s+)*")          # "$ ", "PYTHONPATH=. OMP_NUM_THREADS=1 "
PYTHON = r"(?:\S*/)?python3?"                                  # python, python3, .venv/bin/python


# ---------------------------------------------------------------------------------- parsers
def _flags(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


@lru_cache(maxsize=None)
def solver_parser() -> argparse.ArgumentParser:
    from solver.cli import build_parser

    return build_parser()


@lru_cache(maxsize=None)
def batch_flags() -> frozenset[str]:
    try:
        from facecap_addon.batch import build_parser
    except ImportError:       # no bpy: its own add_argument calls and the capture options' table
        from solver.options import add_arguments

        p = argparse.ArgumentParser()
        add_arguments(p)
        return frozenset(script_flags("facecap_addon/batch.py") | _flags(p) | _manifest_flags())
    return frozenset(_flags(build_parser()) | _manifest_flags())


def _manifest_flags() -> set[str]:
    """``batch --manifest`` has a parser of its own (facecap_addon/batch_manifest.py)."""
    from facecap_addon.batch_manifest import build_parser as manifest_parser

    return set(_flags(manifest_parser()))


@lru_cache(maxsize=None)
def demo_flags() -> frozenset[str]:
    from sample_scenes.demo import build_parser

    return frozenset(_flags(build_parser()))


@lru_cache(maxsize=None)
def script_flags(relpath: str) -> frozenset[str]:
    """The option strings of every ``add_argument`` call in a script (``--x`` and, for
    ``BooleanOptionalAction``, ``--no-x``), read from its source."""
    tree = ast.parse((ROOT / relpath).read_text(encoding="utf-8"))
    flags = {"-h", "--help"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument":
            names = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            flags.update(n for n in names if n.startswith("-"))
            if any(k.arg == "action" and "BooleanOptional" in ast.unparse(k.value) for k in node.keywords):
                flags.update("--no-" + n[2:] for n in names if n.startswith("--"))
    return frozenset(flags)


def all_flags() -> set[str]:
    out = set(_flags(solver_parser())) | set(batch_flags()) | set(demo_flags())
    for p in _subparsers(solver_parser()).values():
        out |= _flags(p)
    for folder in ("tools", "benchmarks"):
        for script in (ROOT / folder).glob("*.py"):
            out |= script_flags(f"{folder}/{script.name}")
    return out


# ---------------------------------------------------------------------------------- the README
def _code_blocks(text: str) -> list[str]:
    return re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def _prose(text: str) -> str:
    return re.sub(r"^```[^\n]*\n.*?^```", "", text, flags=re.MULTILINE | re.DOTALL)


def block_commands(text: str) -> list[str]:
    """Command lines of the code blocks, backslash continuations joined."""
    out = []
    for block in _code_blocks(text):
        joined = re.sub(r"\\\n\s*", " ", block)
        out += [line.strip() for line in joined.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    return out


def inline_spans(text: str) -> list[str]:
    return [" ".join(s.split()) for s in re.findall(r"`([^`]+)`", _prose(text), flags=re.DOTALL)]


def parse_command(line: str) -> tuple[str, str, str] | None:
    """``(kind, target, rest)`` of a command line, None for anything else. ``kind``: solver
    (target: the sub-command), batch, demo or script (target: the script's path)."""
    line = PREFIX.sub("", line.strip())
    subs = _subparsers(solver_parser())
    m = re.match(rf"{PYTHON} -m solver(?:\s+(\S+))?(.*)$", line)
    if m:
        return "solver", m.group(1) or "", m.group(2)
    m = re.match(rf"{PYTHON} -m facecap_addon\.batch(.*)$", line)
    if m:
        return "batch", "", m.group(1)
    m = re.match(r"blender\b.*?-P (\S*facecap_addon/batch\.py)(?: --)?(.*)$", line)
    if m:
        return "batch", "", m.group(2)
    m = re.match(rf"{PYTHON} -m sample_scenes\.demo(.*)$", line)
    if m:
        return "demo", "", m.group(1)
    m = re.match(rf"(?:{PYTHON} )?((?:tools|benchmarks)/[\w./-]+\.py)(.*)$", line)
    if m:
        return "script", m.group(1), m.group(2)
    m = re.match(r"(\S+)(\s.*)?$", line)
    if m and m.group(1) in subs and (m.group(2) or "").lstrip().startswith("--"):
        return "solver", m.group(1), m.group(2) or ""      # inline `fit-actor --scan …`
    return None


def problems(kind: str, target: str, rest: str) -> list[str]:
    """What no longer exists in one command."""
    if kind == "solver":
        subs = _subparsers(solver_parser())
        if target and not target.startswith("-"):
            if target not in subs:
                return [f"python -m solver has no command {target!r}"]
            known = _flags(subs[target])
        else:
            known, rest = _flags(solver_parser()), f"{target} {rest}"
    elif kind == "batch":
        known = batch_flags()
    elif kind == "demo":
        known = demo_flags()
    else:
        if not (ROOT / target).is_file():
            return [f"script {target} does not exist"]
        known = script_flags(target)
    where = f"{kind} {target}".strip()
    return [f"{where}: no flag {flag}" for flag in FLAG.findall(rest) if flag not in known]


def readme_problems(text: str) -> list[str]:
    out, seen = [], 0
    for line in block_commands(text) + inline_spans(text):
        parsed = parse_command(line)
        if parsed is not None:
            seen += 1
            out += [f"{p}  (in: {line[:90]})" for p in problems(*parsed)]
    flags = all_flags()
    for span in inline_spans(text):
        if span.startswith("--") and parse_command(span) is None:
            out += [f"no command has the flag {f} (in: `{span}`)" for f in FLAG.findall(span) if f not in flags]
        elif re.fullmatch(r"(?:solver|facecap_addon|sample_scenes|tools|benchmarks|tests)/[\w./-]+\.(?:py|md|toml)",
                          span.split()[0]) and not (ROOT / span.split()[0]).exists():
            out.append(f"path {span.split()[0]} does not exist")
    assert seen > 20, "the README parser found almost no command: is it still parsing?"
    return out


# ---------------------------------------------------------------------------------- tests
def test_every_readme_command_and_flag_exists():
    found = readme_problems(README.read_text(encoding="utf-8"))
    assert not found, "README commands that no longer exist:\n" + "\n".join(found)


@pytest.mark.parametrize("text, message", [
    ("```\npython -m solver sovle --rig R\n```", "no command 'sovle'"),
    ("```\npython -m solver solve --rig R \\\n    --no-such-flag 3\n```", "no flag --no-such-flag"),
    ("```\n.venv/bin/python -m facecap_addon.batch --video a.mp4 --bogus\n```", "batch: no flag --bogus"),
    ("```\nblender -b r.blend -P facecap_addon/batch.py -- --video a.mp4 --bogus\n```", "no flag --bogus"),
    ("run `python -m sample_scenes.demo --nope`", "demo: no flag --nope"),
    ("`PYTHONPATH=. python benchmarks/bench_gone.py`", "bench_gone.py does not exist"),
    ("`python benchmarks/bench_online.py --compare-nothing`", "no flag --compare-nothing"),
    ("the flag `--definitely-not-a-flag X`", "no command has the flag --definitely-not-a-flag"),
    ("see `tests/solver/test_gone.py`", "path tests/solver/test_gone.py does not exist"),
    ("`fit-actor --scan s.obj --scan-landmarkz x`", "no flag --scan-landmarkz"),
])
def test_a_stale_command_is_found(text, message):
    padding = "```\n" + "python -m solver solve --rig R\n" * 21 + "```\n"     # past the sanity floor
    found = readme_problems(padding + text)
    assert any(message in p for p in found), found


def test_current_commands_pass():
    padding = "```\n" + "python -m solver solve --rig R\n" * 21 + "```\n"
    text = padding + ("```\npython -m solver solve --rig R --landmark-vertices L --no-smooth-pose --start 3\n"
                      "python3 tools/test_matrix.py\n```\n"
                      "`--jaw-mode` and `benchmarks/bench_online.py --compare-scipy`")
    assert readme_problems(text) == []


# ---------------------------------------------------------------------------------- tools/make_docs.py
def _make_docs():
    import importlib.util

    import sys

    if "make_docs" in sys.modules:
        return sys.modules["make_docs"]
    spec = importlib.util.spec_from_file_location("make_docs", ROOT / "tools" / "make_docs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_docs"] = module          # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_readme_marker_block_has_a_make_docs_entry_and_back():
    md = _make_docs()
    names = md.marker_names(README.read_text(encoding="utf-8"))
    assert sorted(names) == sorted(md.ENTRIES)


def test_make_docs_rewrites_only_inside_the_markers():
    md = _make_docs()
    text = ("intro 1.0 MB\n<!-- make_docs:a -->\nold picture\n<!-- /make_docs:a -->\n"
            "size <!-- make_docs:b -->103.7 MB<!-- /make_docs:b --> here 2.0 MB\n")
    new = md.rewrite(text, {"a": "new picture", "b": "108.1 MB"})
    assert new == ("intro 1.0 MB\n<!-- make_docs:a -->\nnew picture\n<!-- /make_docs:a -->\n"
                   "size <!-- make_docs:b -->108.1 MB<!-- /make_docs:b --> here 2.0 MB\n")
    assert md.rewrite(new, {"a": "new picture", "b": "108.1 MB"}) == new       # stable
    assert md.rewrite(text, {"a": "x"}).count("103.7 MB") == 1                   # b untouched


@pytest.mark.parametrize("text, message", [
    ("<!-- make_docs:a -->x", "never closed"),
    ("x<!-- /make_docs:a -->", "closes nothing"),
    ("<!-- make_docs:a --><!-- make_docs:b --><!-- /make_docs:b --><!-- /make_docs:a -->", "opens inside"),
    ("<!-- make_docs:a -->1<!-- /make_docs:a --><!-- make_docs:a -->2<!-- /make_docs:a -->", "used twice"),
])
def test_make_docs_refuses_broken_markers(text, message):
    md = _make_docs()
    with pytest.raises(md.MarkerError, match=message):
        md.rewrite(text, {})


def test_make_docs_refuses_an_entry_without_a_block():
    md = _make_docs()
    with pytest.raises(md.MarkerError, match="no marker block"):
        md.rewrite("plain text", {"a": "x"})
