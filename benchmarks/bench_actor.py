"""Actor calibration from video landmarks (:func:`solver.actor.calibration.fit_actor_from_landmarks`).

    /work/main/.venv/bin/python benchmarks/bench_actor.py [--frames N] [--seeds 0 1 2 3 4]
        [--kinds smooth struct own] [--performer-rig actor.npz ...] [--skip-real] [--skip-timing]

1. Closed loop, other people perform (``solver.evaluation.performers``; ``--kinds``). Performers =
   the ICT rig with its neutral changed — "smooth": by a smooth random field (Gaussian bumps of
   2–5 cm radius at random face vertices plus a random affine stretch, scaled to a mean of 3–8 mm
   at the landmark vertices); "struct": by structured anatomical differences drawn per seed
   (face width/height/depth, nose length/width/projection, jaw width, chin, cheeks, eye spacing
   and height, mouth width, lips, brow ridge, and finer expression-like ones: eye opening, mouth
   corners, lip gap, brow tilt; region masks of 1–1.5 cm fall-off from the landmark vertices,
   peaks up to 1–1.5 cm); "own": the rig's own face (what calibrating costs when nothing
   differs); rigid part removed; their
   expressions either kept ("kept") or carried by the field's local Jacobian ("warped": the deltas
   of a face whose shape differs, to first order); ``--performer-rig`` adds given rigs (e.g. ICT
   fitted to the james scan). Each performer is driven by the test take's weights (alex_rom_4,
   ``solver.commands.bench_cmd``: ``take_weights``, ``head_motion``, ``render_landmarks``, ``add_noise``
   σ = 2 px + 2 % outliers of 10 px) and solved by the tracker (jaw_mode "fixed": the synthetic
   landmarks are fixed vertices) with the facecap default prior trained on alex_rom_3 + JMTechArt:
   (a) the generic rig, (b) the actor rig fitted on that take's landmarks, (c) the true performer
   rig (the floor). Metrics: face = mean over frames and face vertices (``idx_to_fitting_verts``)
   of ‖Σ α̂ᵢ Dᵢ^solved(v) − Σ αᵢ Dᵢ^true(v)‖ (cm); weight RMSE; the mean solved weight on the
   take's 100 most neutral frames (smallest Σ of true weights).
2. Timing: fit on a 2,000-frame take; the tracker's frames/s with the actor rig.
3. Real videos (landmarks by the default detector via ``python -m solver landmarks``, guessed camera, jaw_mode
   "contour"): reprojection error and the first frame's largest weights before/after.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solver.commands import bench_cmd as bench  # noqa: E402
from solver.evaluation.performers import smooth_performer, structured_performer  # noqa: E402
from solver.actor.calibration import fit_actor_from_landmarks, track_take  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.prior.terms import make_prior  # noqa: E402
from solver.prior.kde import KDEPrior  # noqa: E402
from solver.rig import Rig  # noqa: E402
from solver.tracking.tracker import TrackerSettings  # noqa: E402

N_NEUTRAL = 100


# ------------------------------------------------------------------ synthetic performers
def random_performer(rig: Rig, face: np.ndarray, seed: int, mean_mm: float, warp: bool) -> tuple[Rig, float]:
    """(performer rig, mean landmark offset in cm): a smooth random change of the neutral
    (:func:`solver.evaluation.performers.smooth_performer`)."""
    p = smooth_performer(rig, face, seed, mean_mm / 10.0, warp)
    return p.rig, p.offset_mean


# ------------------------------------------------------------------ metrics
def offset_error(rig: Rig, offsets: np.ndarray, perf: Rig) -> float:
    """Mean landmark distance between rig + offsets and the performer after a similarity fit (cm)."""
    from solver.geometry.align import umeyama

    lm = rig.landmark_vertices
    est = rig.neutral[lm].astype(np.float64) + offsets
    true = perf.neutral[lm].astype(np.float64)
    s, R, t = umeyama(est, true)
    return float(np.linalg.norm(s * est @ R.T + t - true, axis=1).mean())

def expression_error(D_solved: np.ndarray, w_solved: np.ndarray, D_true: np.ndarray,
                     w_true: np.ndarray, chunk: int = 128) -> float:
    """Mean over frames and vertices of ‖Σ α̂ D^solved − Σ α D^true‖ (D: (N, V, 3) face region)."""
    N, V, _ = D_true.shape
    Ds, Dt = D_solved.reshape(N, -1), D_true.reshape(N, -1)
    tot = 0.0
    for a in range(0, len(w_true), chunk):
        diff = (w_solved[a:a + chunk] @ Ds - w_true[a:a + chunk] @ Dt).reshape(-1, V, 3)
        tot += np.linalg.norm(diff, axis=2).sum()
    return tot / (len(w_true) * V)


def _load_transfer(spec: str | None):
    """``FUNCTION(rig, new_neutral) -> deltas`` from "module:function" (a returned Rig gives its deltas)."""
    if not spec:
        return None
    import importlib

    module, _, name = spec.partition(":")
    fn = getattr(importlib.import_module(module), name)

    def transfer(rig, neutral):
        out = fn(rig, neutral)
        return out.deltas if isinstance(out, Rig) else np.asarray(out)
    return transfer


#: every solve's neutral calibration (``--neutral-calibration``)
NEUTRAL_CALIBRATION = "auto"


def run_tracker(rig, camera, landmarks, times, prior, settings):
    """The capture session's online solve (``settings``: the TrackerSettings the fit uses)."""
    import dataclasses

    from solver.settings import CaptureSettings

    cs = CaptureSettings(**dataclasses.asdict(settings)) if isinstance(settings, TrackerSettings) else settings
    cs = dataclasses.replace(cs, neutral_calibration=NEUTRAL_CALIBRATION)
    W, err, fps, lost = bench.run_tracker(rig, camera, landmarks, times, prior, cs)
    return W, float(np.nanmean(err)), fps


def closed_loop(args, data: Path, rig: Rig, camera, prior, face: np.ndarray) -> list[dict]:
    W, times, head, _ = bench.take_weights(data.joinpath(*bench.TEST_TAKE), rig)
    if args.frames:
        W, times, head = W[:args.frames], times[:args.frames], head[:args.frames]
    pivot = rig.neutral[rig.landmark_vertices].astype(np.float64).mean(0)
    rvecs, tvecs = bench.head_motion(times, head, pivot)
    neutral_rows = np.argsort(W.sum(1), kind="stable")[:N_NEUTRAL]
    settings = TrackerSettings(jaw_mode="fixed")
    performers = []
    mags = np.linspace(3.0, 8.0, len(args.seeds)) if len(args.seeds) > 1 else [5.0] * len(args.seeds)
    transfer = _load_transfer(args.expression_transfer)
    if "own" in args.kinds:   # the rig's own face: what calibrating a face that needs none costs
        performers.append(("own face kept", rig, 0.0))
    for kind in (k for k in args.kinds if k != "own"):
        for seed, mm in zip(args.seeds, mags):
            for warp in args.deltas:
                if kind == "smooth":
                    perf, mag = random_performer(rig, face, seed, mm, warp == "warped")
                else:
                    p = structured_performer(rig, seed, warp == "warped")
                    perf, mag = p.rig, p.offset_mean
                performers.append((f"{kind[:6]} {seed} {warp}", perf, mag))
    for path in args.performer_rig or []:
        perf = Rig.load(path).with_landmarks(rig.landmark_vertices)
        d = perf.neutral[rig.landmark_vertices] - rig.neutral[rig.landmark_vertices]
        performers.append((Path(path).stem, perf, float(np.linalg.norm(d - d.mean(0), axis=1).mean())))
    rows = []
    for name, perf, mag in performers:
        clean = bench.render_landmarks(perf, W, rvecs, tvecs, camera.K)
        noisy = bench.add_noise(clean, args.sigma, seed=1000)
        D_true = perf.deltas[:, face].astype(np.float64)
        t0 = time.perf_counter()
        actor, report = fit_actor_from_landmarks(rig, noisy, camera, prior, settings=settings, times=times)
        fit_s = time.perf_counter() - t0
        row = dict(name=name, kind=name.split()[0], offset_mm=10 * mag, fit_s=fit_s, report=report)
        solves = [("a", rig), ("b", actor), ("c", perf)]
        if args.given_neutral:
            # (b+n): the take's most neutral frames given as neutral (their true weights are the
            # performer's resting weights, not 0: a realistic, slightly wrong hint)
            given = np.argsort(W.sum(1), kind="stable")[:args.given_neutral]
            actor_n, _ = fit_actor_from_landmarks(rig, noisy, camera, prior, given, settings, times=times)
            solves.append(("bn", actor_n))
        if transfer is not None:
            solves.append(("bt", Rig(actor.neutral, transfer(rig, actor.neutral.astype(np.float64)), list(rig.names),
                                     rig.landmark_vertices, list(rig.regions), rig.face_indices, rig.face_offsets)))
        for key, solve_rig in solves:
            Ws, rep, fps = run_tracker(solve_rig, camera, noisy, times, prior, settings)
            row[key] = dict(face=expression_error(solve_rig.deltas[:, face].astype(np.float64), Ws, D_true, W),
                            rmse=float(np.sqrt(np.mean((Ws - W) ** 2))), reproj=rep, fps=fps,
                            neutral=float(Ws[neutral_rows].mean()))
        row["true_neutral"] = float(W[neutral_rows].mean())
        row["b_offset_err_mm"] = 10 * offset_error(rig, report.landmark_offsets, perf)
        rows.append(row)
        print_row(row, flush=True)
        if "bn" in row:
            bn = row["bn"]
            print(f"{'':<20}(b+n) {args.given_neutral} most neutral frames given: face {bn['face']:.4f} "
                  f"({100 * (bn['face'] - row['a']['face']) / row['a']['face']:+.0f} % vs a), "
                  f"rmse {bn['rmse']:.4f}, neu {bn['neutral']:.3f}")
        if "bt" in row:
            bt = row["bt"]
            print(f"{'':<20}(b') with {args.expression_transfer}: face {bt['face']:.4f}, "
                  f"rmse {bt['rmse']:.4f}, neu {bt['neutral']:.3f}")
    return rows


HEAD = (f"{'performer':<20}{'off mm':>7}{'face a':>8}{'face b':>8}{'face c':>8}{'b vs a':>8}"
        f"{'rmse a':>8}{'rmse b':>8}{'rmse c':>8}{'neu a':>7}{'neu b':>7}{'neu c':>7}{'neu true':>9}"
        f"{'rep a':>7}{'rep b':>7}{'lm err':>7}{'fit s':>7}")


def print_row(r: dict, flush: bool = False) -> None:
    a, b, c = r["a"], r["b"], r["c"]
    print(f"{r['name']:<20}{r['offset_mm']:>7.1f}{a['face']:>8.4f}{b['face']:>8.4f}{c['face']:>8.4f}"
          f"{100 * (b['face'] - a['face']) / a['face']:>+7.0f}%{a['rmse']:>8.4f}{b['rmse']:>8.4f}"
          f"{c['rmse']:>8.4f}{a['neutral']:>7.3f}{b['neutral']:>7.3f}{c['neutral']:>7.3f}"
          f"{r['true_neutral']:>9.3f}{a['reproj']:>7.2f}{b['reproj']:>7.2f}{r['b_offset_err_mm']:>7.2f}"
          f"{r['fit_s']:>7.1f}", flush=flush)


def summary(rows: list[dict]) -> None:
    kinds = sorted({r.get("kind", "") for r in rows})
    if len(kinds) > 1:
        for kind in kinds:
            print(f"-- {kind} performers")
            _summary([r for r in rows if r.get("kind", "") == kind])
        print("-- all other people (the rig's own face left out)")
    _summary([r for r in rows if r.get("kind", "") != "own"])


def _summary(rows: list[dict]) -> None:
    if not rows:
        return
    if all(r.get("kind") == "own" for r in rows):
        a, b = np.mean([r["a"]["face"] for r in rows]), np.mean([r["b"]["face"] for r in rows])
        print(f"{'mean':<27}{a:>8.4f}{b:>8.4f}{'':>8}{100 * (b - a) / a:>+7.0f}%   (what calibrating costs "
              "when the performer has the rig's face)")
        return
    a = np.mean([r["a"]["face"] for r in rows])
    b = np.mean([r["b"]["face"] for r in rows])
    c = np.mean([r["c"]["face"] for r in rows])
    if all("bn" in r for r in rows):
        bn = np.mean([r["bn"]["face"] for r in rows])
        print(f"{'mean (b+n)':<27}{'':>8}{bn:>8.4f}{'':>8}{100 * (bn - a) / a:>+7.0f}%   neutral-frame "
              f"mean weight {np.mean([r['bn']['neutral'] for r in rows]):.3f}")
    print(f"{'mean':<27}{a:>8.4f}{b:>8.4f}{c:>8.4f}{100 * (b - a) / a:>+7.0f}%   "
          f"neutral-frame mean weight a {np.mean([r['a']['neutral'] for r in rows]):.3f} → "
          f"b {np.mean([r['b']['neutral'] for r in rows]):.3f} (floor c "
          f"{np.mean([r['c']['neutral'] for r in rows]):.3f}, true {rows[0]['true_neutral']:.3f})")
    worst = min(100 * (r["a"]["face"] - r["b"]["face"]) / r["a"]["face"] for r in rows)
    print("target (b) ≥ 50 % below (a): " + ("met" if b <= 0.5 * a else "NOT met")
          + f" on the mean ({100 * (a - b) / a:.0f} %); smallest cut of one performer {worst:.0f} %")


# ------------------------------------------------------------------ timing
def timing(data: Path, rig: Rig, camera, prior, face: np.ndarray, n_frames: int = 2000) -> None:
    W, times, head, _ = bench.take_weights(data.joinpath(*bench.TEST_TAKE), rig)
    W, times, head = W[:n_frames], times[:n_frames], head[:n_frames]
    pivot = rig.neutral[rig.landmark_vertices].astype(np.float64).mean(0)
    rvecs, tvecs = bench.head_motion(times, head, pivot)
    perf, _ = random_performer(rig, face, 0, 5.0, False)
    noisy = bench.add_noise(bench.render_landmarks(perf, W, rvecs, tvecs, camera.K), 2.0, seed=1000)
    settings = TrackerSettings(jaw_mode="fixed")
    t0, c0 = time.perf_counter(), time.process_time()
    actor, report = fit_actor_from_landmarks(rig, noisy, camera, prior, settings=settings, times=times)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    t = report.timings
    print(f"fit-actor on {len(W)} frames: {wall:.1f} s wall, {cpu:.1f} s CPU (target < 30 s on one core); "
          f"tracker passes {t['track']:.1f} s, joint refinement {t['joint']:.1f} s, basis {t['basis']:.1f} s")
    for name, r in (("generic rig", rig), ("actor rig", actor)):
        c0 = time.process_time()
        _, _, fps = run_tracker(r, camera, noisy, times, prior, settings)
        cpu_fps = len(W) / max(time.process_time() - c0, 1e-9)
        print(f"tracker with the {name}: {fps:.0f} frames/s wall, {cpu_fps:.0f} frames/s CPU "
              f"(target ≥ 500; same vertex and shape count: {r.n_vertices} × {r.n_shapes})")


# ------------------------------------------------------------------ real videos
VIDEOS = (("single_face.mp4", 72), ("face_noface.mov", 72))


def real_videos(data: Path, rig: Rig, prior, neutral_frames: list[int] | None = None) -> None:
    from solver.geometry.camera import Camera
    from solver.landmarks.io import read_landmarks

    mean = prior.terms[0].mean if hasattr(prior, "terms") else np.zeros(rig.n_shapes)
    settings = TrackerSettings(jaw_mode="contour")
    with tempfile.TemporaryDirectory() as tmp:
        for name, n in VIDEOS:
            video = data / "videos" / name
            if not video.exists():
                print(f"{name}: not found, skipped")
                continue
            csv = Path(tmp) / (video.stem + ".csv")
            subprocess.run([sys.executable, "-m", "solver", "landmarks", "--video", str(video),
                            "--out", str(csv)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            track = read_landmarks(csv)
            camera = Camera.guess(track.width, track.height)
            pts, ts = track.points[:n], track.times[:n]
            before = track_take(rig, camera, pts, ts, prior, settings)
            for label, nf in (("no neutral frames", None), (f"neutral frames {neutral_frames}", neutral_frames)):
                if label.startswith("neutral") and not neutral_frames:
                    continue
                actor, report = fit_actor_from_landmarks(rig, pts, camera, prior, nf, settings, times=ts)
                after = track_take(actor, camera, pts, ts, prior, settings)
                print(f"{name} (first {n} frames, {int((~before.lost).sum())} tracked; {label}): "
                      f"reprojection {before.mean_error_px:.2f} → {after.mean_error_px:.2f} px; "
                      f"{report.summary()}")
                for tag, tr in (("before", before), ("after ", after)):
                    k = int(np.flatnonzero(~tr.lost)[0])
                    w = tr.weights[k]
                    top = np.argsort(-w)[:5]
                    excess = np.maximum(w - mean, 0.0).sum()
                    print(f"    first frame {tag}: {tr.error_px[k]:.2f} px, max weight {w.max():.2f}, "
                          f"Σ above the prior mean {excess:.2f}; "
                          + ", ".join(f"{rig.names[i]} {w[i]:.2f}" for i in top))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", help="shared data folder (default ../shared/data)")
    ap.add_argument("--frames", type=int, default=0, help="use the first N frames of the test take (0 = all)")
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4],
                    help="synthetic performers (none: only --performer-rig)")
    ap.add_argument("--kinds", nargs="+", default=["smooth", "struct", "own"],
                    choices=["smooth", "struct", "own"],
                    help="synthetic performers: smooth random fields, structured anatomical differences "
                         "(solver.evaluation.performers), the rig's own face")
    ap.add_argument("--deltas", nargs="+", default=["kept", "warped"], choices=["kept", "warped"])
    ap.add_argument("--sigma", type=float, default=2.0, help="landmark noise σ, px (default 2)")
    ap.add_argument("--performer-rig", nargs="*", help="extra performer rigs (.npz, same topology), "
                                                       "e.g. ICT fitted to the james scan")
    ap.add_argument("--given-neutral", type=int, default=5,
                    help="also fit with the take's N most neutral frames given as neutral (0 = no)")
    ap.add_argument("--expression-transfer", metavar="MODULE:FUNCTION",
                    help="also solve (b') with the actor's expressions carried by FUNCTION(rig, new_neutral) "
                         "→ deltas or Rig, e.g. solver.actor.deformation_transfer:transfer_rig")
    ap.add_argument("--neutral-frames", type=int, nargs="*", default=[0, 1, 2, 3, 4],
                    help="real videos: also calibrate with these frames given as neutral")
    ap.add_argument("--neutral-calibration", choices=["auto", "off"], default="auto",
                    help="the solves' neutral calibration (default auto, as a user's solve; off: each rig's "
                         "own neutral, as before it existed)")
    ap.add_argument("--skip-closed-loop", action="store_true")
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--skip-real", action="store_true")
    args = ap.parse_args(argv)
    global NEUTRAL_CALIBRATION
    NEUTRAL_CALIBRATION = args.neutral_calibration
    data = Path(args.data) if args.data else shared_data_dir()
    rig = bench.load_bench_rig(data)
    camera = bench.bench_camera()
    face = rig.vertex_region("face")
    train = np.vstack([bench.take_weights(data.joinpath(*p), rig)[0] for p in bench.TRAIN_TAKES])
    prior = make_prior(KDEPrior().fit(train, rig.names, rig.regions))
    print(f"BLAS threads: OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}; "
          f"prior: facecap default trained on {len(train)} frames (alex_rom_3 + JMTechArt)")
    if not args.skip_closed_loop:
        print(f"\nclosed loop: {bench.TEST_TAKE[-1]}, σ = {args.sigma:g} px + 2 % outliers, jaw_mode fixed; "
              "face = expression 3D error (cm), neu = mean weight on the 100 most neutral frames, "
              "lm err = actor-fit landmark offset error (mm, after removing the similarity part)")
        print(HEAD)
        print("-" * len(HEAD))
        rows = closed_loop(args, data, rig, camera, prior, face)
        summary(rows)
    if not args.skip_timing:
        print()
        timing(data, rig, camera, prior, face)
    if not args.skip_real:
        print("\nreal videos (landmarks by `python -m solver landmarks`, its default detector; Camera.guess, jaw_mode contour, ICT rig)")
        real_videos(data, rig, prior, args.neutral_frames)
    print("\n(timings are pessimistic: the machine's 2 cores are shared with other jobs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
