"""Command-line entry point: ``python -m solver <command> …``.

Each command lives in its own module that exposes ``register(subparsers)``; the parser it adds sets
``func`` to a callable taking the parsed arguments and returning an exit code. Errors derived from
:class:`FacecapError` are printed as one line on stderr with exit code 2; SIGTERM stops a command
as cleanly as Ctrl-C (exit 143 / 130).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .commands import add_version_argument, use_plain_help
from .errors import FacecapError, one_line, os_error_line, print_warnings_as_lines
from .fileio import Terminated, exit_code, interrupts_as_exceptions, release_after_interrupt

# Modules that register sub-commands. A module missing here is simply not offered.
COMMAND_MODULES = [
    "solver.commands.solve_cmd",
    "solver.commands.prior_cmd",
    "solver.commands.landmarks_cmd",
    "solver.commands.aam_cmd",
    "solver.commands.calibrate_cmd",
    "solver.commands.retarget_cmd",
    "solver.commands.evaluate_cmd",
    "solver.commands.actor_cmd",
    "solver.commands.bench_cmd",
    "solver.commands.manifest_cmd",
]


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one ``error: …`` line (exit 2) naming the command's
    ``--help``, as every other facecap error, instead of a usage block followed by the line."""

    error_prefix = "error: "

    def error(self, message: str):
        self.exit(2, f"{self.error_prefix}{message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m solver`` parser with every command module's sub-command."""
    parser = OneLineParser(
        prog="python -m solver",
        description="facecap solver: markerless monocular face capture onto blendshape rigs.",
        epilog="Run 'python -m solver COMMAND --help' for a command's options.")
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # the command module itself is absent: not offered
                continue
            raise
        module.register(sub)
    use_plain_help(parser)  # help texts come from docstrings: print them without reST markup
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; errors are one line on stderr (exit 2), warnings one ``warning: …`` line
    each; Ctrl-C and SIGTERM stop cleanly (no temporary files, an old output
    intact) with exit 130 / 143."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:   # a bad flag: its one error line is printed; --help exits as usual
        if exc.code in (0, None):
            raise
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        with interrupts_as_exceptions(), print_warnings_as_lines():
            return int(args.func(args) or 0)
    except FacecapError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:      # what the file system refused (a name too long, a full disk …)
        print(f"error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("terminated" if isinstance(exc, Terminated) else "interrupted", file=sys.stderr)
        code = exit_code(exc)
    release_after_interrupt()       # the traceback and its frames are gone now: free them
    return code


def run_as_program() -> int:
    """``python -m solver``: :func:`main` with the native libraries' log lines off (set before
    MediaPipe, TFLite or OpenCV load; :mod:`solver.landmarks.native_logs`). A script calling
    :func:`main` keeps its own logging."""
    from .landmarks.native_logs import quiet_native_logs

    quiet_native_logs()
    return main()


if __name__ == "__main__":
    sys.exit(run_as_program())
