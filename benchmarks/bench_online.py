"""Speed of the online solve (PnP + both Kalman filters + prior-regularised fit) on one core.

Drives the ICT-FaceKit rig (53 shapes) with the true weights and head rotation of the Live Link
Face take ``alex_rom_4.csv``, projects the 68 landmark vertices through a 640×480 camera (f = 800
px, head ≈ 55 cm away), adds σ = 2 px noise, and times ``FaceTracker.step`` with a ridge prior.
Prints frames per second for a few settings. Figures are noisy when other jobs share the CPU.

Gaze (``--gaze``, on by default): the take's own ARKit eye angles (``LeftEyeYaw…``) turn the ICT
rig's eyeballs (:class:`solver.tracking.gaze.EyeModel`); their iris centres, projected with the head
and σ = 1 px noise, are what MediaPipe's iris points give. The gaze step as the session runs it (:func:`~solver.tracking.gaze.raw_gaze`,
both calibrations, :func:`~solver.tracking.gaze.smooth_gaze`) is timed on the tracker's own poses and
its error against the true angles printed; "with gaze" is the tracker and the gaze step together.
Locating pupils in the image (dlib's Timm & Barth) is landmark detection, not timed here.

    .venv/bin/python benchmarks/bench_online.py [--frames 600] [--repeat 3] [--compare-scipy] [--no-gaze]
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core: set before numpy loads BLAS

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
cv2.setNumThreads(1)

from solver.geometry.camera import Camera  # noqa: E402
from solver.prior.terms import RidgePrior  # noqa: E402
from solver.retarget.livelink import read_livelink_csv  # noqa: E402
from solver.names import map_shape_names  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.tracking.pose import project  # noqa: E402
from solver.rig import load_rig  # noqa: E402
from solver.tracking.tracker import FaceTracker, TrackerSettings  # noqa: E402

FRONTAL = np.diag([1.0, -1.0, -1.0])


def make_scene(rig, n_frames: int, noise_px: float, seed: int = 0, poses: list | None = None):
    """Landmarks (T, 68, 2) and times of the test take driving the rig under a moving head (the true
    ``(rvec, tvec)`` of each frame appended to ``poses`` when given)."""
    take = read_livelink_csv(shared_data_dir() / "captures/livelinkface/alexdjulin_rom/alex_rom_4.csv")
    W = np.clip(map_shape_names(take.names, rig.names).apply(take.weights), 0, 1)[:n_frames]
    ypr = take.head_ypr[:n_frames]
    cam = Camera(800, 800, 319.5, 239.5, 640, 480)
    rng = np.random.default_rng(seed)
    pts = np.empty((len(W), 68, 2))
    times = np.arange(len(W)) / 30.0
    for k in range(len(W)):
        yaw, pitch, roll = ypr[k]
        H = cv2.Rodrigues(np.array([0, yaw, 0.0]))[0] @ cv2.Rodrigues(np.array([pitch, 0, 0.0]))[0] \
            @ cv2.Rodrigues(np.array([0, 0, roll]))[0]
        rvec = cv2.Rodrigues(FRONTAL @ H)[0].ravel()
        tvec = np.array([2 * np.sin(0.2 * times[k]), np.sin(0.13 * times[k]), 55 + 3 * np.sin(0.1 * times[k])])
        pts[k] = project(rig.shape(W[k])[rig.landmark_vertices], rvec, tvec, cam.K)
        if poses is not None:
            poses.append((rvec, tvec))
    pts += rng.normal(0, noise_px, pts.shape)
    return cam, pts, times


def time_tracker(rig, cam, pts, times, prior, settings, repeat: int) -> tuple[float, float, float]:
    """Best-of-``repeat`` frames/s by wall clock and by this process's CPU time, and the mean
    reprojection error (px). CPU-time fps is what one core delivers when others share the machine."""
    best_wall = best_cpu = 0.0
    err = float("nan")
    for _ in range(repeat):
        tracker = FaceTracker(rig, cam, prior, settings)
        t0, c0 = time.perf_counter(), time.process_time()
        res = [tracker.step(p, t) for p, t in zip(pts, times)]
        best_wall = max(best_wall, len(pts) / (time.perf_counter() - t0))
        best_cpu = max(best_cpu, len(pts) / max(time.process_time() - c0, 1e-9))
        err = float(np.mean([r.reprojection_error_px for r in res]))
    return best_wall, best_cpu, err


def gaze_scene(rig, cam, poses, n_frames: int, noise_px: float = 1.0, seed: int = 1):
    """True gaze (T, 2, 2) from the take's eye columns and the iris centres (T, 2, 3) they project to."""
    from solver.tracking.gaze import EyeModel, gaze_from_livelink, ypr_direction

    take = read_livelink_csv(shared_data_dir() / "captures/livelinkface/alexdjulin_rom/alex_rom_4.csv")
    truth = gaze_from_livelink(take.eye_ypr[:n_frames])
    model = EyeModel.from_rig(rig)
    rng = np.random.default_rng(seed)
    eyes = np.ones((len(truth), 2, 3))
    for k, (rvec, tvec) in enumerate(poses):
        iris = np.array([model.centres[e] + model.radius[e] * ypr_direction(*truth[k, e]) for e in range(2)])
        eyes[k, :, :2] = project(iris, rvec, tvec, cam.K) + rng.normal(0, noise_px, (2, 2))
    return truth, eyes


def time_gaze(rig, cam, pts, times, prior, eyes, truth, repeat: int) -> tuple[float, float]:
    """Best-of-``repeat`` CPU seconds per frame of the gaze step on the tracker's poses, and the
    mean |error| (degrees) of the calibrated, smoothed gaze against the truth (after removing the
    truth's own median, since calibration sets each performer's zero)."""
    from solver.tracking.gaze import (EyeModel, calibrate_model, calibration_offset, raw_gaze, smooth_gaze,
                                      vergence_on_lens)

    tracker = FaceTracker(rig, cam, prior, TrackerSettings())
    res = [tracker.step(p, t) for p, t in zip(pts, times)]
    rvecs = np.array([r.rvec for r in res]).reshape(-1, 3)
    tvecs = np.array([r.tvec for r in res]).reshape(-1, 3)
    best = float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        solve = lambda m: raw_gaze(m, eyes, None, rvecs, tvecs, cam.K)   # noqa: E731  (as the session)
        model, raw = calibrate_model(EyeModel.from_rig(rig), solve(EyeModel.from_rig(rig)), None, solve)
        gaze = smooth_gaze(raw[:, :, :2] - calibration_offset(raw), eyes[:, :, 2], times, 30.0,
                           vergence_on_lens(raw))   # as apply_gaze passes it
        best = min(best, (time.process_time() - c0) / len(pts))
    lens = np.nanmedian(raw[:, :, 2:], axis=0)   # where the lens is, on average, from each eye
    err = np.degrees(np.abs((gaze - lens) - (truth - np.median(truth, axis=0))))
    return best, float(np.nanmean(err))


def compare_scipy(rig, cam, pts, times, n_frames: int = 40) -> None:
    """Per-frame weight fit (pose held) by facecap's solver vs SciPy's bounded solvers, same energy."""
    from scipy.optimize import least_squares, minimize

    from solver.fitting.fit import _Landmarks, energy, fit_weights

    prior = RidgePrior(20.0)
    tracker = FaceTracker(rig, cam, prior, TrackerSettings())
    res = [tracker.step(p, t) for p, t in zip(pts[:n_frames + 1], times[:n_frames + 1])]
    B0, D = rig.landmark_basis()
    frames = [(res[k - 1].weights, res[k].landmarks_filtered, cv2.Rodrigues(res[k].rvec)[0], res[k].tvec)
              for k in range(1, len(res))]
    sq = np.sqrt(prior.weight)

    def lsq(a0, q, R, t):
        lm = _Landmarks(B0, D, q, cam.K, None)
        cd, c0 = lm.camera_basis(R), R @ lm.b0 + t.reshape(3, 1)

        def jac(a):
            _r, _uv, xn, yn, iz = lm.residual(c0 + a @ cd)
            J = np.empty((lm.N, 2 * lm.L))
            lm.shape_jacobian(J, cd, xn, yn, iz)
            return np.vstack([J.T, sq * np.eye(lm.N)])
        return least_squares(lambda a: np.concatenate([lm.residual(c0 + a @ cd)[0], sq * a]), a0,
                             jac=jac, bounds=(0, 1)).x

    def lbfgsb(a0, q, R, t):
        return minimize(lambda a: energy(B0, D, q, R, t, cam.K, a, prior), a0, jac=True,
                        method="L-BFGS-B", bounds=[(0, 1)] * len(a0)).x

    def ours(a0, q, R, t):
        return fit_weights(B0, D, q, R, t, cam.K, a0, prior).alpha

    print(f"weight fit alone (pose held, ridge prior, warm start), {len(frames)} frames, analytic Jacobians:")
    for name, fn in [("facecap fit_weights", ours), ("scipy least_squares(trf)", lsq), ("scipy L-BFGS-B", lbfgsb)]:
        c0 = time.process_time()
        out = [fn(*f) for f in frames]
        dt = (time.process_time() - c0) / len(frames)
        E = np.mean([energy(B0, D, f[1], f[2], f[3], cam.K, a, prior)[0] for a, f in zip(out, frames)])
        print(f"  {name:26s} {dt * 1e3:8.2f} ms per frame   mean energy {E:.3f} px²")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--noise", type=float, default=2.0)
    ap.add_argument("--compare-scipy", action="store_true", help="also time SciPy's bounded solvers on the fit")
    ap.add_argument("--gaze", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the gaze step and the online solve with it (default on)")
    args = ap.parse_args()
    data = shared_data_dir() / "rigs/ict_facekit"
    rig = load_rig(data, data / "vertex_indices.json")
    poses: list = []
    cam, pts, times = make_scene(rig, args.frames, args.noise, poses=poses)
    prior = RidgePrior(20.0)
    configs = [
        ("default: PnP on acquisition, joint GN, Kalman", TrackerSettings()),
        ("+ RANSAC PnP every frame", TrackerSettings(pnp_ransac=True)),
        ("+ warm LM PnP every frame", TrackerSettings(warm_pnp=True)),
        ("+ refit weights to the smoothed pose", TrackerSettings(refit_after_smoothing=True)),
        ("no joint refine (PnP, Kalman, fit)", TrackerSettings(joint_refine=False, warm_pnp=True)),
        ("jaw contour", TrackerSettings(jaw_mode="contour")),
    ]
    print(f"ICT rig: {rig.n_shapes} shapes, {len(pts)} frames, noise {args.noise} px, ridge prior, one core; "
          f"load average {os.getloadavg()[0]:.1f}")
    for name, settings in configs:
        wall, cpu, err = time_tracker(rig, cam, pts, times, prior, settings, args.repeat)
        print(f"{name:46s} {wall:6.0f} frames/s wall  {cpu:6.0f} frames/s CPU   reprojection {err:.2f} px")
        if args.gaze and name.startswith("default"):
            truth, eyes = gaze_scene(rig, cam, poses, len(pts))
            per_frame, gerr = time_gaze(rig, cam, pts, times, prior, eyes, truth, args.repeat)
            with_gaze = 1.0 / (1.0 / cpu + per_frame)
            print(f"{'default + gaze (iris centres given)':46s} {'':6s}                  {with_gaze:6.0f} frames/s CPU"
                  f"   gaze step {per_frame * 1e6:.0f} µs/frame, mean |gaze error| {gerr:.2f}° "
                  f"(iris σ = 1 px)")
    if args.compare_scipy:
        compare_scipy(rig, cam, pts, times)


if __name__ == "__main__":
    main()
