"""``python -m solver calibrate``: camera intrinsics from checkerboard images or a video.

    python -m solver calibrate --images DIR --pattern 9x6 --square 2.5 --out cam.json
    python -m solver calibrate --video board.mp4 --pattern 9x6 --out cam.json

``--pattern`` counts the board's INNER corners (columns x rows). Prints the RMS reprojection error.
"""

from __future__ import annotations

import argparse

from ..options import number


def _pattern(text: str) -> tuple[int, int]:
    """``"9x6"`` → ``(9, 6)``; each side in :data:`solver.options.FLAG_RANGES` ``--pattern`` (a
    100000x100000 board would allocate 149 GiB of corner coordinates)."""
    from ..options import FLAG_RANGES

    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--pattern must look like 9x6 (inner corners), got {text!r}") from None
    side = FLAG_RANGES["--pattern"]
    if not (side.contains(cols) and side.contains(rows)):
        raise argparse.ArgumentTypeError(f"--pattern: each side (inner corners) must be {side.describe()}, "
                                         f"got {cols}x{rows}")
    return cols, rows


def register(subparsers) -> None:
    """Add the ``calibrate`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("calibrate", help="camera intrinsics from a checkerboard (images or video)",
                              description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of checkerboard photos")
    src.add_argument("--video", help="video of a checkerboard")
    p.add_argument("--pattern", type=_pattern, default=(9, 6), help="inner corners, columns x rows (default 9x6)")
    p.add_argument("--square", type=number("--square"), default=1.0, help="square size (any unit; default 1)")
    p.add_argument("--max-views", type=number("--max-views"), default=40, help="use at most this many detected boards")
    p.add_argument("--out", required=True, help="camera JSON to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver calibrate`` with the parsed arguments; returns the exit code."""
    from ..geometry.camera import calibrate_checkerboard
    from ..fileio import check_output_path

    check_output_path(args.out, [args.images, args.video])
    res = calibrate_checkerboard(args.images or args.video, args.pattern, args.square, args.max_views)
    res.camera.save(args.out)
    c = res.camera
    print(f"calibrated from {res.n_views} checkerboard views ({res.n_images} images read): fx={c.fx:.1f} fy={c.fy:.1f} "
          f"cx={c.cx:.1f} cy={c.cy:.1f} ({c.width}x{c.height}); RMS reprojection error {res.rms_px:.3f} px; "
          f"wrote {args.out}")
    return 0
