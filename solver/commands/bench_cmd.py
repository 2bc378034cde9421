"""Closed-loop accuracy benchmark of the priors: ``python -m solver bench``.

Protocol (issue 2, "Closed-loop benchmark"):

* Rig: ICT-FaceKit (53 shapes). Prior training: ``alex_rom_3.csv`` + the JMTechArt take; test:
  ``alex_rom_4.csv`` (Live Link Face ARKit weights mapped onto the rig's shapes with
  :func:`solver.names.map_shape_names`, clipped to the rig's box [0, 1]).
* The rig is driven with the test take's weights. Its head rotation columns are all zero, so a slow
  synthetic rotation is added (yaw ±8°, pitch ±5°, roll ±3°, periods 11/7/13 s) — takes that carry
  head rotation use theirs — plus a slow translation (±2 cm x, ±1.5 cm y, 55 ± 3 cm depth).
* Camera 640×480, fx = fy = 800 px. The 68 landmark vertices are projected; noise σ = 1, 2, 4 px
  (Gaussian per coordinate) and 2 % outliers (a landmark displaced by 10 px in a random direction)
  are added, with the same noise for every method.
* Each method is solved online by the capture session (:class:`solver.session.CaptureSession`,
  jaw landmarks on fixed vertices as they were projected) with the pose estimated (PnP + Kalman
  filters), never given.

Methods: (a) no prior; (b) ridge ``λ‖α‖²`` with λ tuned on the training takes; (c) the paper's
KDE prior ``λ/P(α)`` with λ tuned on the training takes (prior trained on one training take,
scored on the other); (d) facecap's default (:data:`solver.prior.terms.FACECAP_DEFAULT`, one fixed
setting). The tuning of (b) and (c) runs on 120-frame excerpts of the training takes only, per
noise level, to give the baselines their best chance; (d) is never tuned per noise level or on
the test take. (c) uses the paper's isotropic kernel (one σ), not widened (``tau=0``: the rig is
the performer's own, as in the paper); its λ is printed relative to the
median training density (``λr``: λ/P at a typical training frame).

Metrics (:mod:`solver.evaluation.metrics`; all in the rig's model space, so independent of the estimated pose):

* face: mean per-vertex 3D error ``‖Σ_i (α̂_i − α_i) B_i(v)‖`` over the *face region* = ICT's
  ``idx_to_fitting_verts`` (7,801 skin vertices of the face mask in ``vertex_indices.json``;
  for other rigs, the vertices any shape moves by more than 0.01 rig units);
* depth: the same along the model's z axis only (|Δz|);
* mouth: the face-region vertices that some ``jaw*``/``mouth*`` shape moves by ≥ 0.2 cm;
* w-RMSE: root-mean-square weight error over all frames and shapes;
* reproj: the tracker's mean 2D reprojection error against its (noisy) input landmarks, px;
* fps: frames solved per second (the tracker only; data generation is not timed).
"""

from __future__ import annotations

import dataclasses

import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import FacecapError
from ..evaluation.metrics import Regions, shape_errors
from ..session import CaptureSession
from ..take import TakeSource
from ..settings import CaptureSettings
from ..options import number

TRAIN_TAKES = (("captures", "livelinkface", "alexdjulin_rom", "alex_rom_3.csv"),
               ("captures", "livelinkface", "jmtechart", "MySlate_3_Jason_Millers_iPhone.csv"))
TEST_TAKE = ("captures", "livelinkface", "alexdjulin_rom", "alex_rom_4.csv")
RIG_DIR = ("rigs", "ict_facekit")
SIGMAS = (1.0, 2.0, 4.0)
RIDGE_GRID = (10.0, 30.0, 100.0, 300.0)
PAPER_GRID = (1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)  # relative: λ/P at the median training frame
CHUNK, CHUNK_EVERY = 120, 650  # tuning runs on contiguous excerpts of the training takes


# ================================================================ scene generation
@dataclass
class Scene:
    """A synthetic closed-loop sequence: true weights, pose, clean landmarks."""

    weights: np.ndarray          # (T, N) true weights, in [0, 1]
    times: np.ndarray            # (T,) seconds from 0
    rvecs: np.ndarray            # (T, 3) model → camera
    tvecs: np.ndarray            # (T, 3)
    landmarks: np.ndarray        # (T, 68, 2) clean projected landmark vertices, px
    name: str = ""


def _extra_method(text: str) -> tuple[str, float | None]:
    """``--extra`` ``"gaussian=8"`` → ``("gaussian", 8.0)``, ``"neglog"`` → ``("neglog", None)``."""
    from ..prior.terms import METHODS

    method, _, lam = text.partition("=")
    if method not in METHODS:
        raise FacecapError(f"--extra {text!r}: the method must be one of {', '.join(METHODS)}")
    if not lam:
        return method, None
    try:
        value = float(lam)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value <= 0:
        raise FacecapError(f"--extra {text!r}: λ must be a number > 0 (e.g. gaussian=8)")
    return method, value


def load_bench_rig(data: Path):
    """ICT-FaceKit from the shared data folder ``data``, with its 68 landmark vertices and vertex
    regions (its ``vertex_indices.json``: the face region is ``idx_to_fitting_verts``)."""
    from ..rig import load_rig

    rig_dir = data.joinpath(*RIG_DIR)
    return load_rig(rig_dir, rig_dir / "vertex_indices.json")


def bench_camera():
    """The benchmark's camera: 640×480, 800 px focal length, principal point at the centre."""
    from ..geometry.camera import Camera

    return Camera(800.0, 800.0, 319.5, 239.5, 640, 480)


def head_motion(times: np.ndarray, head_ypr: np.ndarray | None, pivot: np.ndarray,
                distance: float = 55.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (rvec, tvec) of a head at ``distance`` rig units moving slowly.

    Rotation: the take's yaw/pitch/roll (radians) if any is non-zero, else a slow synthetic one.
    ICT model space is +y up, +z out of the face; OpenCV's camera is +y down, +z forward, so a
    frontal face is the model rotated 180° about x. Rotations turn about ``pivot`` (model space).
    """
    t = np.asarray(times, dtype=np.float64)
    if head_ypr is not None and np.abs(head_ypr).max() > 1e-6:
        yaw, pitch, roll = head_ypr[:, 0], head_ypr[:, 1], head_ypr[:, 2]
    else:
        deg = math.pi / 180
        yaw = 8 * deg * np.sin(2 * math.pi * t / 11.0)
        pitch = 5 * deg * np.sin(2 * math.pi * t / 7.0 + 0.5)
        roll = 3 * deg * np.sin(2 * math.pi * t / 13.0 + 1.0)
    trans = np.column_stack([2.0 * np.sin(2 * math.pi * t / 9.0),
                             1.5 * np.sin(2 * math.pi * t / 13.0 + 0.3),
                             distance + 3.0 * np.sin(2 * math.pi * t / 17.0)])
    flip = np.diag([1.0, -1.0, -1.0])
    rvecs, tvecs = np.empty((len(t), 3)), np.empty((len(t), 3))
    for k in range(len(t)):
        cy, sy = math.cos(yaw[k]), math.sin(yaw[k])
        cp, sp = math.cos(pitch[k]), math.sin(pitch[k])
        cr, sr = math.cos(roll[k]), math.sin(roll[k])
        Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
        R = flip @ Ry @ Rx @ Rz
        rvecs[k] = cv2.Rodrigues(R)[0].ravel()
        tvecs[k] = trans[k] - R @ pivot
    return rvecs, tvecs


def render_landmarks(rig, weights: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project the rig's 68 landmark vertices for each frame → (T, 68, 2) px."""
    from ..tracking.pose import project

    n0, d0 = rig.landmark_basis()
    out = np.empty((len(weights), 68, 2))
    for k in range(len(weights)):
        out[k] = project(n0 + np.tensordot(weights[k], d0, axes=1), rvecs[k], tvecs[k], K)
    return out


def add_noise(clean: np.ndarray, sigma: float, outlier_fraction: float = 0.02,
              outlier_px: float = 10.0, seed: int = 0) -> np.ndarray:
    """Gaussian pixel noise plus a fraction of landmarks displaced by ``outlier_px``."""
    rng = np.random.default_rng(seed)
    noisy = clean + rng.normal(0.0, sigma, clean.shape)
    out = rng.random(clean.shape[:2]) < outlier_fraction
    ang = rng.uniform(0, 2 * math.pi, int(out.sum()))
    noisy[out] = clean[out] + outlier_px * np.column_stack([np.cos(ang), np.sin(ang)])
    return noisy


def take_weights(path: Path, rig) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(weights (T, N) mapped to the rig and clipped to [0, 1], times from 0, head_ypr, fps)."""
    from ..retarget.livelink import read_livelink_csv
    from ..names import map_shape_names

    take = read_livelink_csv(path)
    mapping = map_shape_names(take.names, rig.names)
    W = np.clip(np.nan_to_num(mapping.apply(take.weights)), 0.0, 1.0)
    return W, take.times - take.times[0], take.head_ypr, take.fps


def make_scene(rig, path: Path, camera, frames: slice = slice(None)) -> Scene:
    """A closed-loop scene from a Live Link take: its weights driving ``rig`` under a head motion,
    projected by ``camera`` (frames ``frames``)."""
    W, times, head, _ = take_weights(path, rig)
    W, times, head = W[frames], times[frames], head[frames]
    pivot = rig.neutral[rig.landmark_vertices].astype(np.float64).mean(0)
    rvecs, tvecs = head_motion(times, head, pivot)
    return Scene(W, times - times[0], rvecs, tvecs, render_landmarks(rig, W, rvecs, tvecs, camera.K),
                 Path(path).name)


#: The capture settings the priors are compared with. Fixed jaw vertices: the scene's landmarks are
#: the rig's own vertices, no silhouette. No neutral calibration: the scene's face is the rig's, seen
#: without a detector's bias, so there is nothing for it to correct — but its truth, an iPhone's ARKit
#: weights, never rests (alex_rom_4's first 600 frames: no frame with every weight below 0.05), so
#: calibrating would take the performer's resting ARKit weights for the rest and count their removal
#: as error (facecap default 0.0458 → 0.0633 cm at σ = 2 px, 600 frames; ``--with-neutral-calibration``
#: prints that row). The real-detector benchmark (``benchmarks/bench_real.py``) measures the calibration.
BENCH_SETTINGS = CaptureSettings(jaw_mode="fixed", neutral_calibration="off")


# ================================================================ results
@dataclass
class Result:
    """One method's figures in the bench table (face/depth/mouth errors in cm, weight RMSE,
    reprojection px, frames/s, lost frames)."""
    name: str
    face: float
    depth: float
    mouth: float
    w_rmse: float
    reproj: float
    fps: float
    lost: int = 0


def run_tracker(rig, camera, landmarks: np.ndarray, times: np.ndarray, prior, settings=None):
    """Solve a landmark sequence online through the capture session; returns (weights (T, N) —
    lost frames hold the last solved weights, as the tracker does —, reprojection px (T,), fps, lost)."""
    settings = settings if settings is not None else BENCH_SETTINGS
    take = TakeSource.from_arrays(landmarks, times)
    result = CaptureSession(rig, camera, prior, settings).run(take)
    return result.held_weights(), result.reprojection_error_px, result.solve_fps, result.n_lost


def evaluate(name: str, rig, camera, scene: Scene, noisy: np.ndarray, prior, regions: Regions,
             settings=None) -> Result:
    """Solve ``noisy`` landmarks of ``scene`` with ``prior`` through the capture session and score it
    against the truth."""
    W, err, fps, lost = run_tracker(rig, camera, noisy, scene.times, prior, settings)
    face, depth = shape_errors(regions.face_deltas, W, scene.weights)
    mouth, _ = shape_errors(regions.mouth_deltas, W, scene.weights)
    rmse = float(np.sqrt(np.mean((W - scene.weights) ** 2)))
    return Result(name, face, depth, mouth, rmse, float(np.nanmean(err)), fps, lost)


# ================================================================ training / tuning
def train_kde(weights: np.ndarray, rig, **params):
    """A :class:`~solver.prior.kde.KDEPrior` fitted on ``weights`` for ``rig``'s names and regions."""
    from ..prior.kde import KDEPrior

    return KDEPrior(**params).fit(weights, rig.names, rig.regions)


def tune(label: str, build, grid, scenes_and_noise, rig, camera, regions, settings=None,
         verbose: bool = True) -> float:
    """The grid value with the lowest mean face error over the (scene, noisy, context) triples."""
    best, best_err = grid[0], math.inf
    for value in grid:
        errs = []
        for scene, noisy, ctx in scenes_and_noise:
            W, _, _, _ = run_tracker(rig, camera, noisy, scene.times, build(value, ctx), settings)
            errs.append(shape_errors(regions.face_deltas, W, scene.weights)[0])
        e = float(np.mean(errs))
        if verbose:
            print(f"    tune {label}: λ={value:g} → face {e:.4f} cm", flush=True)
        if e < best_err:
            best, best_err = value, e
    return best


def chunks(scene: Scene, length: int = CHUNK, every: int = CHUNK_EVERY) -> list[Scene]:
    """Contiguous excerpts (``length`` frames every ``every``; the whole take if it is short)."""
    T = len(scene.weights)
    if T <= every:
        return [scene]
    out = []
    for a in range(0, T - length + 1, every):
        sl = slice(a, a + length)
        out.append(Scene(scene.weights[sl], scene.times[sl] - scene.times[a], scene.rvecs[sl],
                         scene.tvecs[sl], scene.landmarks[sl], f"{scene.name}[{a}:{a + length}]"))
    return out


def time_training_50k(train_weights: np.ndarray, rig, n: int = 50_000, seed: int = 0) -> tuple[float, object]:
    """Seconds to fit the default KDE prior on ``n`` frames (training frames resampled with 0.01 jitter)."""
    rng = np.random.default_rng(seed)
    W = train_weights[rng.integers(0, len(train_weights), n)]
    W = np.clip(W + rng.normal(0.0, 0.01, W.shape), 0.0, 1.0)
    t0 = time.perf_counter()
    kde = train_kde(W, rig)
    return time.perf_counter() - t0, kde


# ================================================================ report
def format_table(rows: list[Result]) -> str:
    """The bench's results as a fixed-width text table."""
    head = (f"{'method':<28}{'face cm':>9}{'depth cm':>10}{'mouth cm':>10}{'w-RMSE':>9}"
            f"{'reproj px':>11}{'fps':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.name:<28}{r.face:>9.4f}{r.depth:>10.4f}{r.mouth:>10.4f}{r.w_rmse:>9.4f}"
                     f"{r.reproj:>11.3f}{r.fps:>8.0f}" + (f"  ({r.lost} lost)" if r.lost else ""))
    return "\n".join(lines)


def _frames(args, n: int) -> slice:
    stop = n if not args.frames else min(n, args.frames)
    return slice(0, stop, max(1, args.stride))


def run(args) -> int:
    """Run ``python -m solver bench`` with the parsed arguments; returns the exit code."""
    extras = [_extra_method(e) for e in args.extra or []]    # checked before the work, not after it
    from ..paths import shared_data_dir
    from ..prior.terms import FACECAP_DEFAULT, make_prior

    data = Path(args.data) if args.data else shared_data_dir()
    for parts in (RIG_DIR, TEST_TAKE, *TRAIN_TAKES):
        if not data.joinpath(*parts).exists():
            raise FacecapError(f"benchmark data missing: {data.joinpath(*parts)} (see ../shared/data/README.md)")
    rig = load_bench_rig(data)
    camera = bench_camera()
    regions = Regions.from_rig(rig)
    print(f"rig: ICT-FaceKit, {rig.n_shapes} shapes; face region {len(regions.face)} vertices, "
          f"mouth/jaw {len(regions.mouth)}")

    train = [take_weights(data.joinpath(*p), rig)[0] for p in TRAIN_TAKES]
    train_all = np.vstack(train)
    t0 = time.perf_counter()
    kde = train_kde(train_all, rig)
    print(f"prior: trained on {len(train_all)} frames in {time.perf_counter() - t0:.2f} s; clusters "
          f"{kde.n_clusters_}; bandwidths (mean shift, KDE) "
          + ", ".join(f"{r} {hc:.3f}/{hk:.3f}" for r, (hc, hk) in kde.bandwidths_.items()))
    if not args.skip_timing:
        secs, big = time_training_50k(train_all, rig)
        print(f"prior training on 50,000 frames: {secs:.1f} s (clusters {big.n_clusters_})")

    test_scene = make_scene(rig, data.joinpath(*TEST_TAKE), camera, _frames(args, 10 ** 9))
    paper_kde = train_kde(train_all, rig, kernel="isotropic")  # the paper's single σ
    # tuning of (b) and (c) on the training takes: contiguous excerpts; the paper prior is scored
    # on one training take after training it on the other (cross-validation)
    need_tuning = args.ridge_lambda is None or args.paper_lambda is None
    tune_sets = []
    if need_tuning:
        for j, p in enumerate(TRAIN_TAKES):
            sc = make_scene(rig, data.joinpath(*p), camera)
            tune_sets += [(c, j) for c in chunks(sc, every=args.tune_every)]
    cv_kdes = ([train_kde(train[1 - i], rig, kernel="isotropic") for i in range(2)]
               if args.paper_lambda is None else None)
    print(f"test: {test_scene.name}, {len(test_scene.weights)} frames; tuning: "
          f"{sum(len(c.weights) for c, _ in tune_sets)} training frames; facecap default: {FACECAP_DEFAULT}")

    sigmas = [float(s) for s in args.sigmas]
    for si, sigma in enumerate(sigmas):
        noisy = add_noise(test_scene.landmarks, sigma, seed=1000 + si)
        tuning = [(sc, add_noise(sc.landmarks, sigma, seed=2000 + 100 * si + k), j)
                  for k, (sc, j) in enumerate(tune_sets)]
        print(f"\nσ = {sigma:g} px (+2 % outliers of 10 px)", flush=True)
        if args.ridge_lambda is not None:
            lam_ridge = args.ridge_lambda
        else:
            lam_ridge = tune("ridge", lambda v, ctx: make_prior(kde, "ridge", v), RIDGE_GRID, tuning,
                             rig, camera, regions, verbose=args.verbose)
        if args.paper_lambda is not None:
            lam_paper = args.paper_lambda
        else:
            lam_paper = tune("paper", lambda v, ctx: make_prior(cv_kdes[ctx], "paper", v, tau=0.0), PAPER_GRID,
                             tuning, rig, camera, regions, verbose=args.verbose)
        rows = [
            evaluate("(a) no prior", rig, camera, test_scene, noisy, None, regions),
            evaluate(f"(b) ridge λ={lam_ridge:g}", rig, camera, test_scene, noisy,
                     make_prior(kde, "ridge", lam_ridge), regions),
            evaluate(f"(c) paper KDE λ/P λr={lam_paper:g}", rig, camera, test_scene, noisy,
                     make_prior(paper_kde, "paper", lam_paper, tau=0.0), regions),
            evaluate("(d) facecap default", rig, camera, test_scene, noisy, make_prior(kde), regions),
        ]
        for extra, (method, lam) in zip(args.extra or [], extras):
            rows.append(evaluate(f"    {extra}", rig, camera, test_scene, noisy,
                                 make_prior(kde, method, lam), regions))
        if getattr(args, "with_neutral_calibration", False):
            rows.append(evaluate("    (d) + neutral calibration", rig, camera, test_scene, noisy, make_prior(kde),
                                 regions, dataclasses.replace(BENCH_SETTINGS, neutral_calibration="auto")))
        print(format_table(rows), flush=True)
        ridge_face = rows[1].face
        d = rows[3]
        best_other = min(r.face for r in rows[:3])
        print(f"(d) vs ridge: {100 * (d.face - ridge_face) / ridge_face:+.1f} % face error; "
              f"best of (a)–(d): {'(d)' if d.face <= best_other else 'not (d)'}")
    print("\n(timings are noisy: the machine's 2 cores are shared with other jobs)")
    return 0


def register(subparsers) -> None:
    """Add the ``bench`` command to the ``python -m solver`` sub-command parsers."""
    p = subparsers.add_parser("bench", help="closed-loop benchmark of the priors (ICT rig, Live Link Face takes)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--data", help="shared data folder (default: ../shared/data)")
    p.add_argument("--frames", type=number("--frames", "--bench-frames"), default=0, help="use only the first N test frames (0 = all)")
    p.add_argument("--stride", type=number("--stride"), default=1, help="use every k-th test frame")
    p.add_argument("--tune-every", type=number("--tune-every"), default=CHUNK_EVERY,
                   help=f"tune (b), (c) on {CHUNK}-frame excerpts of the training takes every N frames "
                        f"(default {CHUNK_EVERY})")
    p.add_argument("--sigmas", nargs="+", type=number("--sigmas"), default=list(SIGMAS),
                   help="pixel noise levels (default 1 2 4)")
    p.add_argument("--ridge-lambda", type=number("--ridge-lambda"), help="skip tuning (b): use this λ")
    p.add_argument("--paper-lambda", type=number("--paper-lambda"),
                   help="skip tuning (c): use this λ (relative: λ/P at the median training frame)")
    p.add_argument("--extra", nargs="*", help="extra methods to report, e.g. gaussian=8 neglog=4")
    p.add_argument("--skip-timing", action="store_true", help="skip the 50,000-frame training timing")
    p.add_argument("--with-neutral-calibration", action="store_true",
                   help="also solve (d) with the session's neutral calibration (off in the table: see BENCH_SETTINGS)")
    p.add_argument("--verbose", action="store_true", help="print the tuning grid")
    p.set_defaults(func=run)
