"""``python -m solver evaluate``: compare solved weights with ground truth (paper, "Quantitative
Evaluation"): per-frame and per-expression errors, a CSV report, heat-map PNGs.

    python -m solver evaluate --rig RIG --landmark-vertices LMV --weights solved.csv [more.csv …]
        (--gt-weights truth.csv | --gt-meshes OBJ_OR_FOLDER [--correspondences pairs.json |
         --gt-landmarks lm.json] [--with-scale]) [--report errors.csv] [--heatmap errors.png]

Errors are in cm over the frontal face without its outer ring, and over the mouth/jaw and eye
regions (see :mod:`solver.evaluation.evaluate` for the definitions: mean per-vertex error, and the paper's
total error = sum of squared per-vertex errors, cm²). Several ``--weights`` files (e.g. solved
without and with the prior) are evaluated on the same frames and drawn side by side.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
from pathlib import Path

import numpy as np

from ..errors import FacecapError
from ..options import number
from . import add_rig_arguments

REGIONS = ("face", "mouth", "eyes")


def register(subparsers) -> None:
    """Add the ``evaluate`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("evaluate", help="errors of solved weights against ground-truth weights or meshes",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_arguments(p, rig_help="rig: OBJ-set folder or rig .npz (the one the weights were solved on)", landmark_help="JSON with the rig's 68 landmark vertex indices (for --gt-landmarks)")
    p.add_argument("--vertex-indices", help="ICT-style vertex_indices.json with idx_to_fitting_verts (the face "
                                            "region; default: --landmark-vertices if it has that list)")
    # "extend": --weights A.csv --weights B.csv and --weights A.csv B.csv both evaluate A and B (with
    # argparse's default "store" a second flag silently replaced the first)
    p.add_argument("--weights", nargs="+", action="extend", required=True, metavar="CSV",
                   help="solved weights CSV(s) (python -m solver solve --out); several after one flag "
                        "or the flag repeated, each evaluated")
    p.add_argument("--labels", nargs="+", action="extend", metavar="NAME",
                   help="a name per --weights file, in the same order (default: file names)")
    gt = p.add_mutually_exclusive_group(required=True)
    gt.add_argument("--gt-weights", help="true weights: Live Link Face CSV or weights CSV (names are mapped)")
    gt.add_argument("--gt-meshes", help="true geometry: an OBJ or a folder of OBJs, frame number in the file name")
    p.add_argument("--gt-rig", help="with --gt-weights: the rig they drive, if not --rig (same topology)")
    p.add_argument("--allow-missing-shapes", action="store_true",
                   help="with --gt-weights: rig shapes without a ground-truth column count as 0")
    p.add_argument("--gt-frame", type=number("--gt-frame"), help="frame number of a single --gt-meshes OBJ without one in its name")
    align = p.add_mutually_exclusive_group()
    align.add_argument("--correspondences", help="JSON [[gt_vertex, rig_vertex], …] for the rigid alignment")
    align.add_argument("--gt-landmarks", help="JSON/.ljson: 68 ground-truth landmark vertex indices or [x,y,z] points")
    p.add_argument("--with-scale", action="store_true", help="align with a similarity (scale too), e.g. a scan in mm")
    p.add_argument("--align", default="auto", choices=("auto", "per-frame", "once", "none"),
                   help="with correspondences: align every frame (auto/per-frame) or once from the first; "
                        "none = the meshes are already in the rig's model space")
    p.add_argument("--on", default="rig", choices=("rig", "ground-truth"),
                   help="measure at the rig's vertices (default) or at the ground truth's (different topology)")
    p.add_argument("--match", default="auto", choices=("auto", "frame", "time", "index"),
                   help="how frames are paired (default: frame numbers if both have them, else time)")
    p.add_argument("--time-offset", type=number("--time-offset"), default=0.0, help="seconds added to the ground-truth times")
    p.add_argument("--per-frame", action="store_true", help="print every frame (default: only for ≤ 40 frames)")
    p.add_argument("--top", type=number("--top"), default=10, help="print the N worst frames (default 10)")
    p.add_argument("--report", help="write per-frame errors of every take to this CSV")
    p.add_argument("--heatmap", help="write a heat-map PNG (front and three-quarter views, takes side by side)")
    p.add_argument("--heatmap-frames", type=number("--heatmap-frames"), nargs="+", help="frame numbers to draw (default: the worst frame)")
    p.add_argument("--vmax", type=number("--vmax"), help="colour-scale maximum in cm (default: 99th percentile, rounded)")
    p.add_argument("--supersample", type=number("--supersample"), default=1, help="heat-map anti-aliasing factor (default 1)")
    p.set_defaults(func=run)


def _vertex_indices(args):
    from ..fileio import read_input_json

    for candidate in (args.vertex_indices, args.landmark_vertices):
        if candidate:
            data = read_input_json(candidate, "vertex-index JSON")
            if isinstance(data, dict) and "idx_to_fitting_verts" in data:
                return candidate
            if candidate == args.vertex_indices:
                raise FacecapError(f"{candidate}: no 'idx_to_fitting_verts' list (the face region)")
    return None


def evaluate_takes(args, rig, regions) -> list:
    """One :class:`~solver.evaluation.evaluate.Evaluation` per ``--weights`` file, on the frames it shares
    with the ground truth."""
    from ..evaluation.evaluate import evaluate_meshes, evaluate_weights, expression_labels
    from ..evaluation.ground_truth import match_frames, read_correspondences, read_landmarks, read_meshes, read_weights
    from ..rig import load_rig

    labels = args.labels or [Path(w).stem for w in args.weights]
    if len(labels) != len(args.weights):
        raise FacecapError(f"{len(labels)} --labels for {len(args.weights)} --weights files")
    solved = [read_weights(w, rig, "solved") for w in args.weights]
    gt_rig = load_rig(args.gt_rig) if args.gt_rig else rig
    out = []
    if args.gt_weights:
        gt = read_weights(args.gt_weights, gt_rig, "ground truth", args.allow_missing_shapes)
        for note in gt.notes:
            print(f"note: {note}")
        for take, label in zip(solved, labels):
            ia, ib = match_frames(take.frames, take.times, gt.frames, gt.times, args.match, args.time_offset)
            frames = take.frames[ia] if take.frames is not None else ia
            ev = evaluate_weights(rig, take.weights[ia], gt.weights[ib], regions, gt_rig, frames, take.times[ia],
                                  label, expression_labels(gt.weights[ib], gt_rig.names))
            out.append(ev)
        return out
    gt = read_meshes(args.gt_meshes, args.gt_frame)
    corr = None
    if args.correspondences:
        corr = read_correspondences(args.correspondences, rig.n_vertices)
    elif args.gt_landmarks:
        corr = read_landmarks(args.gt_landmarks, rig)
    gt_regions = None
    if args.on == "ground-truth":
        gt_regions = {"face": np.arange(len(gt.vertices[0]))}
    for take, label in zip(solved, labels):
        ia, ib = match_frames(take.frames, take.times, gt.frames, None, "frame" if args.match == "auto" else args.match)
        frames = take.frames[ia] if take.frames is not None else ia
        if corr is not None and corr.gt_points is not None and corr.gt_points.ndim == 3:
            raise FacecapError("per-frame landmark points are not supported with OBJ ground truth; give vertex indices")
        ev = evaluate_meshes(rig, take.weights[ia], [gt.vertices[i] for i in ib], gt.triangles,
                             gt_regions or regions, corr, args.with_scale, args.align, args.on,
                             frames=frames, times=take.times[ia], label=label,
                             expressions=[gt.labels[i] for i in ib])
        ev.gt_meshes, ev.gt_triangles = [gt.vertices[i] for i in ib], gt.triangles   # for the heat map
        out.append(ev)
    return out


# ------------------------------------------------------------------ printing
def _fmt(x: float, total: bool = False) -> str:
    if not np.isfinite(x):
        return "—"
    return f"{x:.4g}" if total else f"{x:.4f}"


def summary_table(evals) -> str:
    """Per take: frames, lost frames and the mean/squared error of each region, as a text table."""
    regions = [r for r in REGIONS if r in evals[0].regions]
    head = f"{'take':<22}{'frames':>7}{'lost':>6}" + "".join(f"{r + ' cm':>11}{r + ' cm²':>13}" for r in regions)
    lines = [head, "-" * len(head)]
    for ev in evals:
        s = ev.summary()
        lines.append(f"{ev.label[:21]:<22}{len(ev.frames):>7}{int(ev.lost.sum()):>6}"
                     + "".join(f"{_fmt(s[r]['mean_cm']):>11}{_fmt(s[r]['total_cm2'], True):>13}" for r in regions))
    counts = ", ".join(f"{r} {len(evals[0].regions[r])}" for r in regions)
    lines.append(f"(cm: mean per-vertex error; cm²: total = Σ squared per-vertex error per frame, mean over "
                 f"frames; {evals[0].method}; vertices: {counts})")
    return "\n".join(lines)


def group_table(evals) -> str:
    """Errors per expression group (eyes, brows, mouth, …) of each take, as a text table."""
    from ..evaluation.evaluate import group_rows

    groups = group_rows(evals[0].expressions or [])
    head = f"{'expression':<22}{'frames':>7}" + "".join(f"{ev.label[:13] + ' cm²':>19}" for ev in evals)
    lines = [head, "-" * len(head)]
    for name, rows in groups.items():
        vals = [ev.summary(rows)["face"]["total_cm2"] for ev in evals]
        lines.append(f"{name[:21]:<22}{len(rows):>7}" + "".join(f"{_fmt(v, True):>19}" for v in vals))
    return "\n".join(lines)


def frame_table(evals, positions) -> str:
    """Errors of the chosen frames of each take, as a text table."""
    head = f"{'frame':>7}  {'expression':<18}" + "".join(f"{ev.label[:12] + ' cm':>16}{'cm²':>11}" for ev in evals)
    lines = [head, "-" * len(head)]
    for k in positions:
        expr = (evals[0].expressions or [""] * (k + 1))[k]
        lines.append(f"{int(evals[0].frames[k]):>7}  {expr[:18]:<18}"
                     + "".join(f"{_fmt(ev.mean_cm()[k]):>16}{_fmt(ev.total_cm2()[k], True):>11}" for ev in evals))
    return "\n".join(lines)


def write_report_csv(path: str | os.PathLike, evals) -> None:
    """Per-frame errors of every take (atomic write)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    regions = [r for r in REGIONS if r in evals[0].regions]
    w.writerow(["take", "frame", "time", "expression", "lost"]
               + [f"{r}_{m}" for r in regions for m in ("mean_cm", "total_cm2", "max_cm")])
    for ev in evals:
        stats = [v for r in regions for v in (ev.mean_cm(r), ev.total_cm2(r), ev.max_cm(r))]
        exprs, lost = ev.expressions or [""] * len(ev.frames), ev.lost
        for k in range(len(ev.frames)):
            w.writerow([ev.label, int(ev.frames[k]), _csv(ev.times[k]), exprs[k], int(lost[k])]
                       + [_csv(v[k]) for v in stats])
    from ..fileio import atomic_write_text

    atomic_write_text(path, buf.getvalue())


def _csv(v) -> str:
    return f"{float(v):.6g}" if np.isfinite(v) else ""


# ------------------------------------------------------------------ heat map
def heatmap_rows(evals, rig, positions) -> tuple[list, list[str]]:
    """Panels (rows = frames, one panel per take) for :func:`solver.evaluation.heatmap.heatmap_figure`."""
    from ..evaluation.heatmap import Panel
    from ..geometry.meshes import triangulate

    tris = triangulate(rig.face_indices, rig.face_offsets)
    rows, labels = [], []
    for k in positions:
        row = []
        for ev in evals:
            if ev.lost[k]:
                raise FacecapError(f"frame {int(ev.frames[k])} was lost in {ev.label}: choose another --heatmap-frames")
            if ev.on == "rig":
                verts, ftris, n = rig.shape(ev.weights[k]), tris, rig.n_vertices
            else:   # the ground truth's vertices, aligned to the solve
                verts, ftris, n = np.asarray(ev.gt_meshes[k], np.float64), ev.gt_triangles, len(ev.gt_meshes[k])
                if ev.gt_transforms and ev.gt_transforms[k] is not None:
                    s, R, t = ev.gt_transforms[k]
                    verts = s * verts @ R.T + t
            row.append(Panel(verts, ftris, ev.vertex_values(k, n), ev.label,
                             f"mean {ev.mean_cm()[k]:.3f} cm, total {ev.total_cm2()[k]:.4g} cm^2"))
        rows.append(row)
        expr = (evals[0].expressions or [""] * (k + 1))[k]
        labels.append(f"frame {int(evals[0].frames[k])} {expr}".strip())
    return rows, labels


def run(args: argparse.Namespace) -> int:
    """Run ``python -m solver evaluate`` with the parsed arguments; returns the exit code."""
    import time

    from ..evaluation.evaluate import default_regions
    from ..rig import load_rig

    mesh_only = [flag for flag, value in (("--correspondences", args.correspondences),
                                          ("--gt-landmarks", args.gt_landmarks), ("--gt-frame", args.gt_frame))
                 if value is not None]
    if args.gt_weights and mesh_only:   # they would be ignored, a missing file and all
        raise FacecapError(f"{', '.join(mesh_only)} {'is' if len(mesh_only) == 1 else 'are'} only for --gt-meshes "
                           "(aligning ground-truth meshes); with --gt-weights leave "
                           f"{'it' if len(mesh_only) == 1 else 'them'} out")
    plan, report, heatmap = plan_outputs(args)
    rig = load_rig(args.rig, args.landmark_vertices)
    regions = default_regions(rig, _vertex_indices(args))
    evals = evaluate_takes(args, rig, regions)
    unsolved = [ev.label for ev in evals if ev.lost.all()]
    if len(unsolved) == len(evals):
        raise FacecapError(f"{', '.join(unsolved)}: no frame was solved (every one is lost), so there is nothing "
                           "to compare with the ground truth; solve the take again (its quality report says "
                           "why frames were lost)")
    for label in unsolved:
        print(f"warning: {label}: no frame was solved (every one is lost); its rows are empty", file=sys.stderr)
    common = set(evals[0].frames.tolist())
    for ev in evals[1:]:
        common &= set(ev.frames.tolist())
    if len(evals) > 1 and len(common) < len(evals[0].frames):
        print(f"note: the takes share {len(common)} of their frames; tables use each take's own frames")
    print(summary_table(evals))
    if evals[0].expressions and len(set(evals[0].expressions)) < len(evals[0].frames):
        print("\nper expression (mean total error per frame over the face):")
        print(group_table(evals))
    n = len(evals[0].frames)
    same = all(len(ev.frames) == n and np.array_equal(ev.frames, evals[0].frames) for ev in evals)
    if same:
        if args.per_frame or n <= 40:
            print("\nper frame (face):")
            print(frame_table(evals, range(n)))
        elif args.top > 0:
            worst = np.argsort(-np.nan_to_num(evals[0].total_cm2(), nan=-1))[: args.top]
            print(f"\n{len(worst)} worst frames of {evals[0].label} (face):")
            print(frame_table(evals, sorted(worst)))
    img = None
    if heatmap is not None:
        from ..evaluation.heatmap import heatmap_figure

        if not same:
            raise FacecapError("--heatmap needs the --weights files to cover the same frames")
        if args.heatmap_frames:
            pos = {int(f): k for k, f in enumerate(evals[0].frames)}
            missing = [f for f in args.heatmap_frames if f not in pos]
            if missing:
                raise FacecapError(f"--heatmap-frames {missing} are not among the evaluated frames "
                                   f"({int(evals[0].frames.min())}–{int(evals[0].frames.max())})")
            positions = [pos[f] for f in args.heatmap_frames]
        else:
            positions = [int(np.nanargmax(np.where(evals[0].lost, np.nan, evals[0].total_cm2())))]
        t0 = time.perf_counter()
        rows, labels = heatmap_rows(evals, rig, positions)
        img = heatmap_figure(rows, args.vmax, row_labels=labels, supersample=args.supersample)
        seconds = time.perf_counter() - t0
    with plan:   # the report and the heat map together, or neither
        if report is not None:
            write_report_csv(plan.staged(report), evals)
        if img is not None:
            from ..evaluation.figures import write_png

            write_png(plan.staged(heatmap), img)
    if report is not None:
        print(f"wrote {args.report}")
    if img is not None:
        print(f"wrote {args.heatmap} ({img.shape[1]}×{img.shape[0]} px, {seconds:.2f} s)")
    return 0


def plan_outputs(args) -> tuple:
    """``--report`` and ``--heatmap``, checked before any work against every input and each other."""
    from ..fileio import OutputPlan

    plan = OutputPlan([args.rig, args.landmark_vertices, args.vertex_indices, *args.weights, args.gt_weights,
                       args.gt_meshes, args.gt_rig, args.correspondences, args.gt_landmarks])
    report = plan.add(args.report, "--report") if args.report else None
    heatmap = plan.add(args.heatmap, "--heatmap", (".png",)) if args.heatmap else None
    return plan, report, heatmap
