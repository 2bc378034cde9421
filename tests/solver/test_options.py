"""Issue 12: every capture setting is reachable from the command line (``solve``), the batch and the
Blender panel (the panel half is in ``test_addon_ui.py``), or deliberately excluded with a reason."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from solver.cli import build_parser
from solver.options import (CHOICES, EXCLUDED, OPTIONS, default, description, field_type,
                            settings_from_args)
from solver.settings import CaptureSettings

FIELDS = [f.name for f in dataclasses.fields(CaptureSettings)]


def test_every_settings_field_is_an_option_or_excluded_with_a_reason():
    options = [o.field for o in OPTIONS]
    assert len(options) == len(set(options)), "an option is listed twice"
    assert not set(options) & set(EXCLUDED)
    assert sorted(options + list(EXCLUDED)) == sorted(FIELDS)
    assert all(len(reason) > 10 for reason in EXCLUDED.values())
    for opt in OPTIONS:                        # documented in the settings' docstrings
        assert description(opt.field).endswith(".") and len(description(opt.field)) > 15, opt.field


def _changed_value(field: str) -> tuple[list[str], object]:
    """Command-line words setting ``field`` to a value other than its default, and that value."""
    opt = next(o for o in OPTIONS if o.field == field)
    kind, value = field_type(field), default(field)
    if kind is bool:
        return [("--no-" if value else "--") + opt.cli_flag[2:]], not value
    if field in CHOICES:
        new = next(c for c in CHOICES[field] if c != value)
        return [opt.cli_flag, new], new
    new = ((1 if value is None else value + 1) if kind is int
           else (0.5 if not value else value * 2))
    if not opt.range.contains(new):            # e.g. a fraction at 0.75: halfway to its maximum
        new = (value + opt.maximum) / 2
    return [opt.cli_flag, str(new)], new


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _check_parser(parser: argparse.ArgumentParser, required: list[str]) -> None:
    for opt in OPTIONS:
        words, value = _changed_value(opt.field)
        args = parser.parse_args(required + words)
        got = getattr(settings_from_args(args), opt.field)
        assert got == pytest.approx(value) if isinstance(value, float) else got == value, opt.field
        untouched = settings_from_args(parser.parse_args(required))
        assert untouched == CaptureSettings()       # flags not given keep the defaults


def test_every_option_is_a_solve_flag():
    solve = _subparser(build_parser(), "solve")
    _check_parser(solve, ["--rig", "r", "--landmarks", "l.csv", "--out", "w.csv"])
    text = solve.format_help()
    for opt in OPTIONS:
        assert opt.cli_flag in text


def test_every_option_is_a_batch_flag():
    pytest.importorskip("bpy")
    from facecap_addon.batch import build_parser as batch_parser

    _check_parser(batch_parser(), ["--video", "v.mp4", "--rig-object", "Face", "--out", "o.blend"])


def test_bad_option_values_are_one_clear_error(capsys):
    solve = _subparser(build_parser(), "solve")
    with pytest.raises(SystemExit) as exc:
        solve.parse_args(["--rig", "r", "--landmarks", "l", "--out", "o", "--lambda", "-3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--lambda must be a number > 0" in err[0], err


@pytest.mark.parametrize("flag, value", [("--prior-scale", "nan"), ("--fit-iterations", "0"),
                                         ("--fit-iterations", "1e9"), ("--min-inlier-fraction", "inf"),
                                         ("--actor-seconds", "-1"), ("--jaw-weight", "-0.5")])
def test_every_numeric_option_has_a_range(flag, value, capsys):
    solve = _subparser(build_parser(), "solve")
    with pytest.raises(SystemExit):
        solve.parse_args(["--rig", "r", "--landmarks", "l", "--out", "o", flag, value])
    assert f"{flag} must be" in capsys.readouterr().err


def test_settings_made_elsewhere_are_checked_by_the_same_ranges():
    from solver.errors import FacecapError
    from solver.options import check_settings

    with pytest.raises(FacecapError, match="--fit-iterations must be a whole number from 1 to 1000"):
        check_settings(dataclasses.replace(CaptureSettings(), fit_iterations=0))
    assert check_settings(CaptureSettings()) == CaptureSettings()
    for opt in OPTIONS:                          # the defaults are inside their own ranges
        if field_type(opt.field) in (int, float) and default(opt.field) is not None:
            assert opt.range.contains(default(opt.field)), opt.field
