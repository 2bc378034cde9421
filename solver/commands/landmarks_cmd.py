"""``python -m solver landmarks``: 68-point landmarks for every frame of a video (or one photo) → file."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import FacecapError, InputFileError
from ..evaluation.figures import contact_sheet, face_tile, write_png
from ..options import number
from ..settings import DETECTORS, CaptureSettings

HELP = """\
Detect and track 68-point iBUG landmarks in a video (or one image) and write them to a landmark file:
the solver's CSV (frame,time,x0,y0,…,x67,y67; pixels, 0-based; empty cells = lost frame), .json, or
.pts (one image). Lost frames (no face) are kept as empty rows. Videos also get each eye's iris
centre and confidence (iris_rx,iris_ry,iris_rc,iris_lx,iris_ly,iris_lc: MediaPipe's iris points, or
the pupil located in the image for dlib; empty for a closed eye), which the solve's gaze uses;
--no-iris leaves them out.

Licence note: the default 'mediapipe' detector (Face Mesh reduced to 68 points) is Apache-2.0. '--detector
dlib' uses dlib's 68-point model trained on the iBUG 300-W data set, which is for NON-COMMERCIAL use only.
"""


def register(subparsers) -> None:
    """Add the ``landmarks`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("landmarks", help="68-point landmarks from a video or image "
                                                "(dlib model: iBUG 300-W, non-commercial use only)",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--video", help="video file or folder of images (natural sort order)")
    src.add_argument("--image", help="one photo")
    p.add_argument("--detector", choices=list(DETECTORS), default=CaptureSettings().detector,
                   help="landmark source (default mediapipe: Face Mesh reduced to 68 points, Apache-2.0; "
                        "dlib: HOG detector + 68-point predictor, iBUG 300-W model, non-commercial use only)")
    p.add_argument("--aam", help="performer-trained AAM (.npz from 'train-aam') refining every frame")
    smooth = p.add_mutually_exclusive_group()
    smooth.add_argument("--smooth", action="store_true",
                        help="write causally Kalman-smoothed landmarks (marked '# smoothed=kalman'; a solve "
                             "then does not smooth them again). Default: raw detections, which 'solve' "
                             "smooths itself (zero-lag over a whole take)")
    smooth.add_argument("--no-smooth", action="store_true", help="write raw landmarks (the default)")
    p.add_argument("--no-cnn", action="store_true",
                   help="dlib only: never fall back to the slow CNN face detector when HOG finds no face")
    p.add_argument("--iris", action=argparse.BooleanOptionalAction, default=True,
                   help="videos: also write the iris centres (the solve's gaze; default on)")
    p.add_argument("--scores", action=argparse.BooleanOptionalAction, default=True,
                   help="videos, CSV: also write MediaPipe's own blendshape "
                        "scores (score_* columns; the solve's measurement of the shapes 68 points barely "
                        "see; default on)")
    p.add_argument("--fps", type=number("--fps"), help="frame rate of an image folder (default 30)")
    p.add_argument("--max-frames", type=number("--max-frames"), help="stop after this many frames")
    p.add_argument("--overlay", help="also write a PNG contact sheet of a few frames with the points drawn")
    p.add_argument("--overlay-frames", type=number("--overlay-frames"), default=6, help="frames in the contact sheet (default 6)")
    p.add_argument("--out", required=True, help="output landmark file (.csv, .json; .pts for --image)")
    p.set_defaults(func=run)


# ----------------------------------------------------------------------------------------- drawing


# ----------------------------------------------------------------------------------------- progress

class ProgressLine:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, stream=None) -> None:
        self.total = max(int(total), 1)
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0

    def update(self, done: int, lost: int, fps: float, force: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < 0.2):
            return
        self._last = now
        total = max(self.total, done)
        n = int(30 * done / total)
        self.stream.write(f"\r[{'#' * n}{'-' * (30 - n)}] {done}/{total} frames, {lost} lost, {fps:.1f} frames/s")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# ----------------------------------------------------------------------------------------- command

def _make_smoother(enabled: bool, fps: float):
    if not enabled:
        return None
    try:
        from ..tracking.kalman import LandmarkKalman  # H1's filter; imported lazily
    except ImportError as exc:
        raise FacecapError(f"smoothing needs solver.tracking.kalman.LandmarkKalman ({exc}); leave out --smooth") from None
    return LandmarkKalman(dt=1.0 / fps if fps > 0 else 1 / 30)


def _check_out(args):
    """Plan --out (and --overlay) before any detection: ``(plan, out, overlay)``
    (:class:`~solver.fileio.OutputPlan`: both written together at the end, or neither)."""
    from ..fileio import OutputPlan

    plan = OutputPlan([args.video, args.image, args.aam])
    allowed = (".csv", ".json", ".pts") if args.image else (".csv", ".json")
    out = plan.add(args.out, "--out", allowed)
    overlay = plan.add(args.overlay, "--overlay", (".png",)) if args.overlay else None
    return plan, out, overlay


def run(args) -> int:
    """Run ``python -m solver landmarks`` with the parsed arguments; returns the exit code."""
    from ..landmarks.detectors import DlibSource, MediaPipeSource, _load_aam, landmarks_from_image
    from ..landmarks.io import LandmarkTrack, write_landmarks
    from ..landmarks.video import open_video, read_image

    plan, target, overlay = _check_out(args)
    ext = target.suffix.lower()
    out = Path(args.out)
    if args.aam and not Path(args.aam).is_file():
        raise InputFileError(f"--aam {args.aam}: not found")
    aam = _load_aam(args.aam) if args.aam else None

    if args.image:
        img = read_image(args.image)
        src = (DlibSource(cnn_fallback=not args.no_cnn) if args.detector == "dlib"
               else MediaPipeSource(static=True))
        t0 = time.perf_counter()
        pts = landmarks_from_image(img, src, aam=aam)
        dt = time.perf_counter() - t0
        if pts is None:
            other = "dlib" if args.detector == "mediapipe" else "mediapipe"
            tried = ("MediaPipe, and MediaPipe on dlib's face boxes" if args.detector == "mediapipe"
                     else "dlib's HOG and CNN detectors")
            raise FacecapError(f"{args.image}: no face found ({tried}); try --detector {other}, or a "
                               "larger, better-lit, more frontal face")
        with plan:
            write_landmarks(plan.staged(target), LandmarkTrack.single(pts, img.shape[1], img.shape[0]))
            if overlay is not None:
                write_png(plan.staged(overlay), face_tile(img, pts, Path(args.image).name, 512), compression=9)
        print(f"landmarks: 1 frame, 0 lost, {1 / dt:.1f} frames/s ({args.detector}) -> {out}")
        return 0

    reader = open_video(args.video, fps=args.fps)
    if args.detector == "dlib":
        source = DlibSource(cnn_fallback=not args.no_cnn)
    else:
        source = MediaPipeSource()
    smoother = _make_smoother(args.smooth, reader.fps)
    total = reader.frame_count if args.max_frames is None else min(reader.frame_count, args.max_frames)
    n_tiles = max(0, args.overlay_frames) if args.overlay else 0
    wanted = set(np.linspace(0, max(total - 1, 0), n_tiles).round().astype(int).tolist()) if n_tiles else set()
    # Stream: one decoded frame at a time; CSV rows go straight to a staged file (renamed at the end).
    with plan:
        return _detect(args, plan, target, overlay, reader, source, smoother, aam, total, wanted, ext)


def _frame_scores(source, image, names: list[str]) -> np.ndarray | None:
    """The source's blendshape scores for ``image`` in the order of ``names``, or None."""
    found = source.scores(image)
    if found is None:
        return None
    at = dict(zip(*found))
    return np.array([at.get(n, np.nan) for n in names], np.float64)


def _detect(args, plan, target, overlay, reader, source, smoother, aam, total, wanted, ext) -> int:
    """Detect every frame into the plan's staged files (renamed into place when the plan ends)."""
    from ..landmarks.io import LandmarkCsvWriter, LandmarkTrack, write_landmarks
    from ..landmarks.scores import MEDIAPIPE_SCORE_NAMES, scores_unavailable

    out = Path(args.out)
    tiles: list[np.ndarray] = []
    progress = ProgressLine(total)
    json_rows: list[tuple[int, float, np.ndarray | None]] = []
    eyes: dict[int, np.ndarray] | None = {} if args.iris else None
    score_names = list(MEDIAPIPE_SCORE_NAMES) if args.scores and ext == ".csv" else []
    why_no_scores = scores_unavailable(getattr(source, "model_path", None)) if score_names else None
    if why_no_scores:            # no score columns at all rather than empty ones
        print(f"warning: {why_no_scores}; the file has no scores", file=sys.stderr)
        score_names = []
    n = lost = 0
    t0 = time.perf_counter()
    csv_writer = (LandmarkCsvWriter(plan.staged(target), reader.width, reader.height,
                                    "kalman" if smoother else None, eyes=args.iris, score_names=score_names)
                  if ext == ".csv" else None)
    try:
        if csv_writer:
            csv_writer.__enter__()
        for frame in reader.frames(limit=args.max_frames):
            pts = source.process(frame.image, frame.index)
            if pts is not None and aam is not None:
                pts = np.asarray(aam.refine(frame.image, pts), dtype=np.float64)
            if eyes is not None and pts is not None:
                eyes[frame.index] = source.eyes(frame.image, pts)   # from the unsmoothed lids
            scores = _frame_scores(source, frame.image, score_names) if score_names and pts is not None else None
            if smoother is not None:
                if pts is None:
                    smoother.reset()  # no smoothing across a loss: the face may come back elsewhere
                else:
                    pts = smoother.update(pts, frame.time)
            if pts is None:
                lost += 1
            if csv_writer:
                csv_writer.write(frame.index, frame.time, pts, None if eyes is None else eyes.get(frame.index),
                                 scores)
            else:
                json_rows.append((frame.index, frame.time, pts))
            if frame.index in wanted:
                tiles.append(face_tile(frame.image, pts, f"frame {frame.index}  {frame.time:.2f}s"))
            n += 1
            progress.update(n, lost, n / max(time.perf_counter() - t0, 1e-9))
    except BaseException as exc:
        if csv_writer:
            csv_writer.__exit__(type(exc), exc, exc.__traceback__)
        progress.finish()
        raise
    if csv_writer:
        csv_writer.__exit__(None, None, None)
    dt = time.perf_counter() - t0
    progress.update(n, lost, n / max(dt, 1e-9), force=True)
    progress.finish()
    source.close()
    if n == 0:
        raise InputFileError(f"{args.video}: no frames decoded")
    if not csv_writer:
        write_landmarks(plan.staged(target), LandmarkTrack.from_frames(json_rows, reader.width, reader.height,
                                                                       eyes=eyes))
    if overlay is not None and tiles:
        write_png(plan.staged(overlay), contact_sheet(tiles), compression=9)
    mode = args.detector + (" + AAM" if aam is not None else "") + (", smoothed" if smoother else ", raw")
    print(f"landmarks: {n} frames, {lost} lost, {n / dt:.1f} frames/s ({mode}) -> {out}")
    if lost == n:
        print(f"warning: no face found in any frame of {args.video}", file=sys.stderr)
    if score_names and source.scores_error_:
        print(f"warning: {source.scores_error_}; the file has no scores", file=sys.stderr)
    return 0
