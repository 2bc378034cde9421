"""Check facecap's solve and MediaPipe's blendshape scores against hand labels of the real videos.

    .venv/bin/python benchmarks/check_labels.py [--markdown] [--detectors mediapipe,dlib]

The labels (``benchmarks/labels/*.json``) were written by eye from the extracted frames of the shared
videos (``single_face.mp4``, ``face_noface.mov``): frame ranges with what is clearly there (neutral,
eyes shut, smile, no face) and what is clearly not (no puff, no pucker), each with a check on the
weights (:func:`solver.evaluation.real_bench.check_labels`). Each video is solved as a user solves it
(``python -m solver solve --video … --rig ICT --prior PRIOR``, the prior trained on the three Live
Link takes — no truth is taken from them here) and scored by MediaPipe FaceLandmarker's 52 ARKit
scores; every check is printed pass/fail and counted per source. Also run by
``benchmarks/bench_real.py`` (unless ``--no-labels``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

LABELS = Path(__file__).resolve().parent / "labels"
PRIOR_TAKES = (("captures", "livelinkface", "alexdjulin_rom", "alex_rom_3.csv"),
               ("captures", "livelinkface", "alexdjulin_rom", "alex_rom_4.csv"),
               ("captures", "livelinkface", "jmtechart", "MySlate_3_Jason_Millers_iPhone.csv"))


def sources_for(video: Path, data: Path, prior: Path, folder: Path, detectors: list[str], peer: bool):
    """``{source name: (names, weights (T, N))}`` for one video."""
    from bench_real import cli, read_solve_csv, rig_args  # noqa: E402 - the sibling script
    from solver.commands.bench_cmd import load_bench_rig

    rig = load_bench_rig(data)
    out = {}
    for det in detectors:
        csv_path = folder / f"{video.stem}_{det}.csv"
        cli("solve", "--video", video, *rig_args(data), "--prior", prior, "--detector", det,
            "--out", csv_path, "--no-quality")
        out[f"facecap ({det})"] = (rig.names, read_solve_csv(csv_path, rig.names))
    if peer:
        from solver.evaluation.peer_scores import video_blendshapes

        try:
            out["MediaPipe scores"] = video_blendshapes(video)
        except Exception as exc:  # noqa: BLE001 - optional peer: say why it is missing
            print(f"check_labels: MediaPipe blendshape scores skipped: {exc}", file=sys.stderr)
    return out


def check_all(markdown: bool = False, data: Path | None = None, detectors: list[str] | None = None,
              peer: bool = True) -> str:
    """Solve every labelled video and return the printed checks (one table per video + counts)."""
    from bench_real import cli, rig_args  # noqa: E402
    from solver.evaluation.real_bench import check_labels
    from solver.paths import shared_data_dir

    data = data or shared_data_dir()
    detectors = detectors or ["mediapipe", "dlib"]
    lines: list[str] = []
    totals: dict[str, list[int]] = {}
    with tempfile.TemporaryDirectory(prefix="check_labels_") as tmp:
        folder = Path(tmp)
        prior = folder / "prior_all_takes.npz"
        cli("train-prior", *rig_args(data), "--captures", *[data.joinpath(*p) for p in PRIOR_TAKES],
            "--out", prior)
        for label_file in sorted(LABELS.glob("*.json")):
            labels = json.loads(label_file.read_text(encoding="utf-8"))
            video = data / labels["video"]
            if not video.exists():
                lines.append(f"{label_file.name}: {video} missing, skipped")
                continue
            sources = sources_for(video, data, prior, folder, detectors, peer)
            results = {name: check_labels(labels, names, w) for name, (names, w) in sources.items()}
            lines.append(_table(f"hand labels of {labels['video']} ({label_file.name})", results, markdown))
            for name, res in results.items():
                t = totals.setdefault(name, [0, 0])
                t[0] += sum(r.passed for r in res)
                t[1] += len(res)
    lines.append("checks passed, all labelled videos: " +
                 "; ".join(f"{name} {p} of {n}" for name, (p, n) in totals.items()))
    return "\n".join(lines) + "\n"


def _table(title: str, results: dict, markdown: bool) -> str:
    names = list(results)
    first = results[names[0]]
    head = ["segment", "check"] + names
    body = []
    for i, r in enumerate(first):
        cells = [r.segment, r.what]
        for n in names:
            c = results[n][i]
            cells.append(f"{'pass' if c.passed else 'FAIL'} {c.value:.2f}")
        body.append(cells)
    body.append(["", "passed"] + [f"{sum(c.passed for c in results[n])} of {len(results[n])}" for n in names])
    if markdown:
        out = [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
        return "\n".join(out) + "\n"
    widths = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
    fmt = lambda r: "  ".join(c.ljust(w) for c, w in zip(r, widths))  # noqa: E731
    return "\n".join([title, fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in body]) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detectors", default="mediapipe,dlib", help="facecap solves to check (comma-separated)")
    ap.add_argument("--no-peer", dest="peer", action="store_false", help="skip MediaPipe's blendshape scores")
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables")
    args = ap.parse_args(argv)
    print(check_all(args.markdown, detectors=[d for d in args.detectors.split(",") if d], peer=args.peer))
    return 0


if __name__ == "__main__":
    sys.exit(main())
