"""Check the solved gaze against the hand gaze labels of the real videos (issue 19's "Must show").

    .venv/bin/python benchmarks/check_gaze_labels.py [--markdown] [--detectors mediapipe,dlib]

The labels are the ``"gaze"`` key of ``benchmarks/labels/*.json`` (written by eye from enlarged eye
crops of every frame; directions in the performer's own frame). Each labelled video is solved as a
user solves it — ``python -m solver solve --video … --rig ICT-FaceKit --out …`` with the default
prior and gaze on, once per detector (``mediapipe``: Face Mesh's iris points; ``dlib``: the pupil
located in the image) — and the per-eye yaw/pitch read back from the eight eyeLook weights of the
weights CSV is checked segment by segment (:mod:`solver.evaluation.gaze_labels`): a glance needs
the labelled sign on both eyes, a lens segment no false glance (value: the 90th percentile of
|angle|, degrees); and over the labelled frames each eye's yaw must correlate positively with its
iris point's offset toward image right in the detector's own landmarks (``python -m solver
landmarks``; value: the correlation). One pass/fail table per detector.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

LABELS = Path(__file__).resolve().parent / "labels"
RIG = ("rigs", "ict_facekit")


def gaze_labels() -> list[tuple[str, dict]]:
    """``(label file name, its gaze labels with "video")`` of every label file that has gaze labels."""
    out = []
    for path in sorted(LABELS.glob("*.json")):
        labels = json.loads(path.read_text(encoding="utf-8"))
        if "gaze" in labels:
            out.append((path.name, dict(labels["gaze"], video=labels["video"])))
    return out


def solved_angles(video: Path, data: Path, detector: str, folder: Path):
    """``solve --video VIDEO --detector DETECTOR`` (defaults otherwise) and ``landmarks`` of the same
    detector: (F, 2, 2) yaw/pitch degrees per video frame and the landmark track (its iris points)."""
    from solver.cli import main
    from solver.evaluation.gaze_labels import take_angles
    from solver.landmarks.io import read_landmarks
    from solver.retarget.livelink import read_livelink_csv

    out, lm = folder / f"{video.stem}_{detector}.csv", folder / f"{video.stem}_{detector}_landmarks.csv"
    for argv in (["solve", "--video", str(video), "--rig", str(data.joinpath(*RIG)), "--detector", detector,
                  "--out", str(out), "--no-quality", "--quiet"],
                 ["landmarks", "--video", str(video), "--detector", detector, "--out", str(lm)]):
        with contextlib.redirect_stdout(io.StringIO()):     # its one-line summary is not the table's
            code = main(argv)
        if code != 0:
            raise SystemExit(f"python -m solver {' '.join(argv)} failed")
    return take_angles(read_livelink_csv(out)), read_landmarks(lm)


def run(detectors: list[str], data: Path | None = None) -> dict[str, list[tuple[str, object]]]:
    """``{detector: [(label file, LabelCheck), …]}`` over every video with gaze labels."""
    from solver.evaluation.gaze_labels import check_gaze_labels, image_sign_checks
    from solver.paths import shared_data_dir

    data = data or shared_data_dir()
    results: dict[str, list] = {d: [] for d in detectors}
    with tempfile.TemporaryDirectory(prefix="check_gaze_") as tmp:
        for name, labels in gaze_labels():
            video = data / labels["video"]
            if not video.exists():
                print(f"check_gaze_labels: {video} missing, {name} skipped", file=sys.stderr)
                continue
            for det in detectors:
                angles, track = solved_angles(video, data, det, Path(tmp))
                checks = check_gaze_labels(labels, angles)
                checks += image_sign_checks(labels, _by_frame(track.points, track.frames),
                                            _by_frame(track.eyes, track.frames), angles)
                results[det] += [(labels["video"], c) for c in checks]
    return results


def _by_frame(rows: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Rows of a track placed at their video frames (NaN between)."""
    out = np.full((int(np.max(frames)) + 1,) + rows.shape[1:], np.nan)
    out[np.asarray(frames, np.int64)] = rows
    return out


def table(detector: str, rows, markdown: bool) -> str:
    """One detector's checks as a text or Markdown table, with the pass count."""
    lines = [f"gaze labels, detector {detector}"]
    if markdown:
        lines += ["", "| video | segment | check | value | result |", "|---|---|---|---|---|"]
        lines += [f"| `{Path(v).name}` | {c.segment} | {c.what} | {c.value:.2f} | {'pass' if c.passed else 'FAIL'} |"
                  for v, c in rows]
    else:
        lines += [f"  {Path(v).name:<16} {c.segment:<11} {c.what:<56} {c.value:7.2f}  {'pass' if c.passed else 'FAIL'}"
                  for v, c in rows]
    lines.append(f"{detector}: {sum(c.passed for _, c in rows)}/{len(rows)} checks pass")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detectors", default="mediapipe,dlib", help="comma-separated detectors")
    ap.add_argument("--markdown", action="store_true", help="Markdown tables (for the README)")
    args = ap.parse_args(argv)
    dets = [d.strip() for d in args.detectors.split(",") if d.strip()]
    results = run(dets)
    for det in dets:
        print(table(det, results[det], args.markdown))
        print()
    absent = {labels["video"]: labels.get("absent", []) for _, labels in gaze_labels()}
    for video, dirs in absent.items():
        if dirs:
            print(f"{video}: never looks {', '.join(dirs)} (nothing to check there)")
    return 0 if all(c.passed for rows in results.values() for _, c in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
