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

from .errors import FacecapError, one_line, print_warnings_as_lines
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
]


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one ``error: …`` line (exit 2) naming the command's
    ``--help``, as every other facecap error, instead of a usage block followed by the line."""

    error_prefix = "error: "

    def error(self, message: str):
        self.exit(2, f"{self.error_prefix}{message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m solver",
        description="facecap solver: markerless monocular face capture onto blendshape rigs.",
        epilog="Run 'python -m solver COMMAND --help' for a command's options.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # the command module itself is absent: not offered
                continue
            raise
        module.register(sub)
    return parser


#: Environment settings that keep native libraries' log lines out of a command's output (a user's
#: own value wins): FFmpeg through OpenCV ("moov atom not found" beside facecap's one error line;
#: -8 = AV_LOG_QUIET), OpenCV's own warnings, TensorFlow Lite / glog, and MediaPipe's start-up lines
#: (:data:`solver.landmarks.mediapipe_source.QUIET_ENV`). Read by the libraries when they start, so
#: they are set before any video is opened.
QUIET_NATIVE_ENV = {"OPENCV_FFMPEG_LOGLEVEL": "-8", "OPENCV_LOG_LEVEL": "ERROR", "TF_CPP_MIN_LOG_LEVEL": "2",
                    "GLOG_minloglevel": "2", "FACECAP_QUIET_NATIVE": "1"}


def quiet_native_logs() -> None:
    """Silence native libraries' log lines for this process (the command line and the batch)."""
    import os

    for key, value in QUIET_NATIVE_ENV.items():
        os.environ.setdefault(key, value)


def main(argv: list[str] | None = None) -> int:
    """Run one command; errors are one line on stderr (exit 2), :class:`FacecapWarning` one
    ``warning: …`` line each; Ctrl-C and SIGTERM stop cleanly (no temporary files, an old output
    intact) with exit 130 / 143."""
    quiet_native_logs()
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
    except KeyboardInterrupt as exc:
        print("terminated" if isinstance(exc, Terminated) else "interrupted", file=sys.stderr)
        code = exit_code(exc)
    release_after_interrupt()       # the traceback and its frames are gone now: free them
    return code


if __name__ == "__main__":
    sys.exit(main())
