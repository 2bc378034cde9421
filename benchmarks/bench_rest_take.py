"""A take that never rests, solved with its own found rest and with a rest take (``solve --rest-take``).

    FACECAP_SHARED_DATA=../shared/data .venv/bin/python benchmarks/bench_rest_take.py [--markdown]
        [--detectors true,mediapipe,dlib] [--keep DIR]

The james scan moved in 3D by ICT-FaceKit and rendered, as ``benchmarks/bench_real.py``'s
``james_3d`` (its head sways all the time), in three clips with known weights:

1. **the take**, 240 frames with no rest in them: sad (browInnerUp 0.6, mouthFrown 0.4), then
   crying with the eyes shut, a big smile and sad again (:data:`EXPRESSIONS`, :data:`KEYS`). Its
   own rest can only be one of its expressions: the sad opening is the likeliest, and then it
   reads as no expression.
2. **a rest take**, 90 frames of the same face at rest (every weight 0), the head swaying as in the
   take: what a performer records before a session.
3. **a control**: ``james_3d``'s clip of ``bench_real.py`` (alex_rom_4's blinks, smiles, jaw and
   brows, with 45 true-neutral frames), whose own rest is there to be found; solved with and
   without the rest take, its scores (:func:`solver.evaluation.real_bench.score_take`) say what a
   rest take costs a take that rests.

Each detector (``true``: the clip's own landmarks as a landmark file) solves as a user does
(``python -m solver solve``, the bundled rig, a prior trained on alex_rom_3 and the JMTechArt take,
as ``bench_real.py``). Printed: per segment of the take, the median of its expressed shapes
(solved / true), and the mean |weight error| over the take; for the control, bench_real's scores.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_real as B  # noqa: E402  (the sibling benchmark: its rig, clips, prior and solve)

#: the take's expressions, ICT/ARKit base names (both sides)
EXPRESSIONS = {
    "sad": dict(browInnerUp=0.6, mouthFrown=0.4),
    "cry": dict(browInnerUp=0.8, browDown=0.4, eyeBlink=1.0, eyeSquint=0.5, mouthFrown=0.6, mouthStretch=0.5,
                mouthLowerDown=0.3, mouthUpperUp=0.3, noseSneer=0.3, jawOpen=0.2),
    "smile": dict(mouthSmile=0.95, jawOpen=0.35, cheekSquint=0.5, eyeSquint=0.4, mouthUpperUp=0.3,
                  mouthLowerDown=0.3),
}
#: (frame, expression) keys, eased between: no frame of the take is at rest
KEYS = [(0, "sad"), (40, "sad"), (55, "cry"), (120, "cry"), (135, "smile"), (200, "smile"), (215, "sad"),
        (240, "sad")]
#: the segments scored (held parts only) and the shapes shown for each
SEGMENTS = [("sad", 0, 40, ("browInnerUp", "mouthFrown")), ("cry", 55, 120, ("browInnerUp", "eyeBlink", "mouthFrown")),
            ("smile", 135, 200, ("mouthSmile", "jawOpen")), ("sad again", 215, 240, ("browInnerUp", "mouthFrown"))]
REST_FRAMES = 90
DETECTORS = ("true", "mediapipe", "dlib")


def expression(names: list[str], values: dict) -> np.ndarray:
    v = np.zeros(len(names))
    for base, x in values.items():
        v[[i for i, n in enumerate(names) if n in (base, base + "_L", base + "_R")]] = x
    return v


def take_weights(names: list[str]) -> np.ndarray:
    """(240, N) the take's true weights: :data:`KEYS` eased (half a cosine) into each other."""
    W = np.zeros((KEYS[-1][0], len(names)))
    for (a, ea), (b, eb) in zip(KEYS[:-1], KEYS[1:]):
        va, vb = expression(names, EXPRESSIONS[ea]), expression(names, EXPRESSIONS[eb])
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(b - a) / (b - a))
        W[a:b] = va + s[:, None] * (vb - va)
    return W


def shape_median(S: np.ndarray, names: list[str], base: str, a: int, b: int) -> float:
    cols = [i for i, n in enumerate(names) if n in (base, base + "_L", base + "_R")]
    return float(np.nanmedian(S[a:b][:, cols]))


def solve(det: str, video: Path, true_csv: Path, rest: tuple[Path, Path] | None, data: Path, prior: Path,
          folder: Path, names: list[str], tag: str) -> tuple[np.ndarray, str]:
    """``solve`` as a user runs it, with ``rest`` (video, true landmarks) as the rest take or not;
    the weights and the line that says where the rest came from."""
    out = folder / f"{video.stem}_{det}_{tag}.csv"
    if det == "true":
        args = ["--landmarks", str(true_csv)] + (["--rest-take", str(rest[1])] if rest else [])
    else:
        args = ["--video", str(video), "--detector", det] + (["--rest-take", str(rest[0])] if rest else [])
    text = B.cli("solve", *args, *B.rig_args(data), "--prior", str(prior), "--out", str(out), "--no-quality")
    said = next((line for line in text.splitlines() if "the performer's rest from" in line), "")
    return B.read_solve_csv(out, names), said.split("rest from ", 1)[-1].split(" (--")[0]


def run(args) -> int:
    from solver.commands.bench_cmd import load_bench_rig
    from solver.evaluation.real_bench import DRIVEN, livelink_clip, score_take
    from solver.names import map_shape_names
    from solver.paths import shared_data_dir
    from solver.retarget.livelink import read_livelink_csv

    data = shared_data_dir()
    if not data.joinpath(*B.RIG).is_dir():
        raise SystemExit(f"shared data missing: {data.joinpath(*B.RIG)}")
    t_start = time.perf_counter()
    rig = load_bench_rig(data)
    names = rig.names
    W = take_weights(names)
    truth_take, windows, step, prior_takes = B.PERFORMERS["alex"]
    ll = read_livelink_csv(data.joinpath(*truth_take))
    control_truth = map_shape_names(ll.names, names).apply(livelink_clip(ll.names, ll.weights[::step], windows,
                                                                         driven=DRIVEN))
    detectors = [d for d in args.detectors.split(",") if d]
    with tempfile.TemporaryDirectory(prefix="bench_rest_take_") as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        prior = folder / "prior.npz"
        B.cli("train-prior", *B.rig_args(data), "--captures", *[data.joinpath(*p) for p in prior_takes],
              "--out", prior)
        clips = {}
        for name, weights in (("never_rests", W), ("rest_take", np.zeros((REST_FRAMES, len(names)))),
                              ("control", control_truth)):
            clips[name] = (folder / f"{name}.mp4", folder / f"{name}_true_landmarks.csv")
            B.make_scan_clip("james_3d", rig, weights, *clips[name])
            B.log(f"{name}: {len(weights)} frames rendered")
        take_rows, control_rows = [], []
        for det in detectors:
            for tag, rest in (("own rest", None), ("rest take", clips["rest_take"])):
                S, said = solve(det, *clips["never_rests"], rest, data, prior, folder, names, tag.replace(" ", "_"))
                cells = [det, tag, said]
                for seg, a, b, shapes in SEGMENTS:
                    cells.append(" ".join(f"{s} {shape_median(S, names, s, a, b):.2f}/"
                                          f"{shape_median(W, names, s, a, b):.2f}" for s in shapes))
                cells.append(f"{np.nanmean(np.abs(S - W)):.3f}")
                take_rows.append(cells)
                C, _ = solve(det, *clips["control"], rest, data, prior, folder, names, tag.replace(" ", "_"))
                s = score_take(names, control_truth, C, rig)
                control_rows.append([det, tag, f"{s.neutral_mean:.3f}"]
                                    + [f"{s.peak[g]:.2f}" for g in B.GROUP_ORDER]
                                    + [f"{s.false_max:.2f} / {s.false_mean:.3f}", f"{s.error_3d:.3f}"])
                B.log(f"{det}, {tag}: solved")
    print(f"james_3d (the james scan moved by ICT-FaceKit, rendered, head swaying); prior trained on "
          f"{', '.join(p[-1] for p in prior_takes)}; rest take: {REST_FRAMES} frames at rest")
    print()
    print(B.format_table("a take that never rests (sad → crying, eyes shut → a big smile → sad; solved / true "
                         "medians of each held segment)",
                         ["detector", "rest", "rest from", *[s[0] for s in SEGMENTS], "mean abs w err"],
                         take_rows, args.markdown))
    print(B.format_table("a take that rests (bench_real.py's james_3d clip, 45 true-neutral frames)",
                         ["detector", "rest", "neutral mean abs w", *B.GROUP_ORDER, "false max / mean", "3D err cm"],
                         control_rows, args.markdown))
    B.log(f"total {time.perf_counter() - t_start:.0f} s wall")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detectors", default=",".join(DETECTORS), help=f"comma-separated, from {', '.join(DETECTORS)}")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown (for the README)")
    ap.add_argument("--keep", help="keep the clips, the prior and the solves in this folder")
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
