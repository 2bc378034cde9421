"""Before / after pictures of the shared real videos: weight curves and contact sheets (issue 16).

    .venv/bin/python benchmarks/real_curves.py [--out docs] [--videos single_face,face_noface]

Each video of ``../shared/data/videos`` with a hand-label file (``benchmarks/labels/*.json``) is solved
as a user solves it (``CaptureSession`` on the default detector's landmarks, ICT-FaceKit, the bundled
default prior, defaults), once with ``neutral_calibration="off"`` (*before*: the rig's own neutral,
the behaviour before neutral calibration) and once with the default ``"auto"`` (*after*). Written:

* ``<out>/<video>_curves.png`` — the weights an animator checks first (eyeBlink, mouthSmile, jawOpen,
  eyeWide, mouthPucker, cheekPuff; left and right averaged), before dashed and after solid, with the
  labelled segments shaded (neutral, smile, eyes shut);
* ``<out>/<video>_sheet_before.jpg`` / ``_after.jpg`` — :func:`solver.evaluation.figures.write_solve_sheet`
  (the solved mesh's outline over 8 frames, the strongest weights printed).

It prints, per video and shape, the mean weight on the labelled resting frames and the max over the
labelled shut-eye frames, before → after.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from solver.paths import shared_data_dir  # noqa: E402

SHAPES = ("eyeBlink", "mouthSmile", "jawOpen", "eyeWide", "mouthPucker", "cheekPuff")
SHADES = {"neutral": "#9ecae1", "smile": "#fdd0a2", "eyes_shut": "#c7e9c0"}
VIDEOS = {"single_face": "single_face.mp4", "face_noface": "face_noface.mov"}


def log(msg: str) -> None:
    print(f"real_curves: {msg}", file=sys.stderr, flush=True)


def solve(video: Path, rig, track, mode: str):
    """The default session on the video's detected landmarks, with ``neutral_calibration=mode``."""
    from solver.session import CaptureSession
    from solver.settings import CaptureSettings
    from solver.take import TakeSource, build_prior, resolve_camera

    settings = CaptureSettings(neutral_calibration=mode)
    take = TakeSource.from_track(track, video.name)
    camera = resolve_camera(None, track.image_size)
    return CaptureSession(rig, camera, build_prior(rig, None, settings), settings).run(take)


def shape_curve(result, stem: str) -> np.ndarray:
    """(T,) mean over the sides of the rig's shapes named ``stem`` (``eyeBlink_L``/``_R``)."""
    cols = [i for i, n in enumerate(result.names) if n.split("_")[0] == stem]
    return np.nanmean(result.weights[:, cols], axis=1)


def plot(path: Path, title: str, before, after, segments) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(SHAPES), 1, figsize=(8, 1.35 * len(SHAPES) + 0.6), sharex=True)
    frames = after.frames
    for ax, stem in zip(axes, SHAPES):
        for seg in segments:
            if seg["label"] in SHADES:
                a, b = seg["frames"]
                ax.axvspan(a - 0.5, b + 0.5, color=SHADES[seg["label"]], lw=0)
        ax.plot(frames, shape_curve(before, stem), "--", color="0.45", lw=1.2, label="before (rig's neutral)")
        ax.plot(frames, shape_curve(after, stem), "-", color="#d62728", lw=1.6, label="after (neutral calibration)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel(stem, rotation=0, ha="right", va="center", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper right", ncol=2)
    axes[0].set_title(title + "  (shaded: labelled neutral / smile / eyes shut)", fontsize=9)
    axes[-1].set_xlabel("video frame", fontsize=8)
    fig.tight_layout()
    from solver.fileio import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def summary(name: str, before, after, segments) -> list[str]:
    lines = []
    for seg in segments:
        if seg["label"] not in ("neutral", "eyes_shut"):
            continue
        a, b = seg["frames"]
        rows = (after.frames >= a) & (after.frames <= b)
        stat = np.nanmean if seg["label"] == "neutral" else np.nanmax
        parts = [f"{stem} {stat(shape_curve(before, stem)[rows]):.2f} → {stat(shape_curve(after, stem)[rows]):.2f}"
                 for stem in SHAPES]
        what = "mean on the resting frames" if seg["label"] == "neutral" else "max on the shut-eye frames"
        lines.append(f"{name} {what} {a}–{b}: " + ", ".join(parts))
    return lines


def main(argv: list[str] | None = None) -> int:
    from solver.commands.bench_cmd import load_bench_rig
    from solver.evaluation.figures import write_solve_sheet
    from solver.fileio import atomic_path
    from solver.landmarks.io import read_landmarks
    from solver.cli import main as cli

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE.parent / "docs"), help="folder for the pictures")
    ap.add_argument("--videos", default=",".join(VIDEOS), help="comma-separated, from " + ", ".join(VIDEOS))
    args = ap.parse_args(argv)
    data = shared_data_dir()
    if data is None or not (data / "videos").is_dir():
        raise SystemExit("needs the shared data (videos, ICT-FaceKit): see /work/shared/data/README")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rig = load_bench_rig(data)
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.videos.split(","):
            video = data / "videos" / VIDEOS[name]
            labels = json.loads((HERE / "labels" / f"{name}.json").read_text(encoding="utf-8"))
            lm = Path(tmp) / f"{name}.csv"
            cli(["landmarks", "--video", str(video), "--out", str(lm)])
            track = read_landmarks(lm)
            before, after = solve(video, rig, track, "off"), solve(video, rig, track, "auto")
            log(f"{name}: rest from {after.neutral_source}")
            plot(out / f"{name}_curves.png", video.name, before, after, labels["segments"])
            for tag, res in (("before", before), ("after", after)):
                sheet = out / f"{name}_sheet_{tag}.png"
                write_solve_sheet(sheet, video, rig, res, res.weights, n_cells=8, columns=4, cell_width=220,
                                  title=f"{video.name}: {tag} ({'rig neutral' if tag == 'before' else 'neutral calibration'})")
                with atomic_path(sheet.with_suffix(".jpg"), suffix=".jpg") as jpg:
                    cv2.imwrite(str(jpg), cv2.imread(str(sheet)), [cv2.IMWRITE_JPEG_QUALITY, 80])
                sheet.unlink()
            lines += summary(name, before, after, labels["segments"])
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
