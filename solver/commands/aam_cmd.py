"""``python -m solver train-aam``: train a performer-specific AAM on a few checked frames of a video."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..errors import FacecapError, InputFileError
from ..options import number, parse_frame_list

HELP = """\
Train an Active Appearance Model of the performer (Fast Simultaneous Inverse Compositional fitting,
Tzimiropoulos & Pantic 2013) on a few frames of a video whose landmarks you have checked or corrected.
The model refines the detector's landmarks when passed to 'landmarks --aam aam.npz'.

Without --frames, diverse frames are picked automatically by shape clustering (farthest-point sampling
of Procrustes-aligned shapes: one typical frame, then the most different expressions) and listed, so
you can check and correct their landmarks, then train again with --frames.
"""


def register(subparsers) -> None:
    """Add the ``train-aam`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("train-aam", help="train a performer-specific AAM on checked frames",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--video", required=True, help="the performer's video (or folder of images)")
    p.add_argument("--landmarks", required=True,
                   help="landmark file of that video (solver CSV, OpenFace CSV or JSON), checked/corrected "
                        "at least on the training frames")
    p.add_argument("--frames", help="comma-separated frame numbers to train on (0-based, as in the "
                                    "landmark file), e.g. 1,20,45; default: pick --n-frames diverse frames")
    p.add_argument("--n-frames", type=number("--n-frames"), default=15, help="frames to pick automatically (default 15)")
    p.add_argument("--ref-iod", type=number("--ref-iod"), default=None,
                   help="inter-ocular distance of the model's reference frame in pixels "
                        "(default: the AAM's; larger is more precise and slower)")
    p.add_argument("--out", required=True, help="output model (.npz)")
    p.set_defaults(func=run)


#: Most frames an AAM trains on (its appearance PCA holds one component per frame; ~15 is best).
MAX_TRAINING_FRAMES = 200


def parse_frames(text: str) -> list[int]:
    """``"1,20, 45"`` → ``[1, 20, 45]`` (0-based video frames; ranges like 30-34 too)."""
    frames = parse_frame_list(text, "--frames")
    if frames[0] < 0:
        raise FacecapError(f"--frames: frame numbers are 0-based and cannot be negative ({frames[0]})")
    return frames


def run(args) -> int:
    """Run ``python -m solver train-aam`` with the parsed arguments; returns the exit code."""
    from ..landmarks.aam import AAM, select_training_frames
    from ..landmarks.io import read_landmarks
    from ..landmarks.screening import screened
    from ..landmarks.video import open_video

    from ..fileio import check_output_path
    from ..validate import check_track_for_video

    out = check_output_path(args.out, [args.video, args.landmarks], "--out", (".npz",))
    kwargs = {} if args.ref_iod is None else {"ref_iod": float(args.ref_iod)}
    AAM(**kwargs).check_parameters()
    if not 3 <= args.n_frames <= MAX_TRAINING_FRAMES:
        raise FacecapError(f"--n-frames must be at least 3 and at most {MAX_TRAINING_FRAMES} (about 15 is best), "
                           f"got {args.n_frames}")
    reader = open_video(args.video)
    track = read_landmarks(args.landmarks)
    if len(track) == 0:
        raise InputFileError(f"{args.landmarks}: no landmark frames")
    check_track_for_video(track, reader.width, reader.height, reader.frame_count, None, not reader.is_video,
                          args.landmarks, args.video)
    track, note = screened(track, args.landmarks)
    if note:
        print(f"warning: {note}", file=sys.stderr)
    row_of = {int(f): i for i, f in enumerate(track.frames)}
    lost = track.lost

    if args.frames:
        frames = parse_frames(args.frames)
        missing = [f for f in frames if f not in row_of]
        if missing:
            raise FacecapError(f"--frames: {missing} not in {args.landmarks} (it has frames "
                               f"{int(track.frames.min())}…{int(track.frames.max())})")
        empty = [f for f in frames if lost[row_of[f]]]
        if empty:
            raise FacecapError(f"--frames: {empty} have no landmarks in {args.landmarks} (lost frames); "
                               "choose others or add their landmarks")
        if not 3 <= len(frames) <= MAX_TRAINING_FRAMES:
            raise FacecapError(f"--frames: an AAM needs at least 3 and at most {MAX_TRAINING_FRAMES} training frames "
                               "(about 15 is best)")
        print(f"training on the {len(frames)} frames given: {','.join(map(str, frames))}")
    else:
        rows = select_training_frames(track.points, k=args.n_frames)
        if len(rows) < 3:
            raise FacecapError(f"{args.landmarks}: only {len(rows)} frames have landmarks; "
                               "an AAM needs at least 3")
        frames = [int(track.frames[r]) for r in rows]
        print(f"picked {len(frames)} diverse frames by shape clustering: {','.join(map(str, frames))}")
        print("  (check/correct their landmarks, then re-run with --frames to train on exactly these)")

    wanted = set(frames)
    images: dict[int, np.ndarray] = {}
    last = max(wanted)
    for frame in reader:
        if frame.index in wanted:
            images[frame.index] = frame.image
        if frame.index >= last:
            break
    unread = sorted(wanted - set(images))
    if unread:
        raise FacecapError(f"{args.video}: frames {unread} could not be read (the video has fewer frames "
                           "than the landmark file)")
    for f in frames:
        pts = track.points[row_of[f]]
        h, w = images[f].shape[:2]
        if not np.isfinite(pts).all() or (pts < -0.5 * w).any() or (pts[:, 0] > 1.5 * w).any() or (pts[:, 1] > 1.5 * h).any():
            raise FacecapError(f"frame {f}: landmarks lie far outside the {w}x{h} image; "
                               "do the landmark file and the video match?")

    t = time.perf_counter()
    aam = AAM(**kwargs).fit([images[f] for f in frames], np.stack([track.points[row_of[f]] for f in frames]))
    aam.save(out)
    print(f"AAM: {aam.shape_basis_.shape[0]} shape + {aam.levels_[-1].A.shape[0]} appearance components, "
          f"{len(aam.levels_)} scales, trained in {time.perf_counter() - t:.2f} s -> {out}")
    return 0
