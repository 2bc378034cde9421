"""Speed of the online solve (PnP + both Kalman filters + prior-regularised fit) on one core.

Drives the ICT-FaceKit rig (53 shapes) with the true weights and head rotation of the Live Link
Face take ``alex_rom_4.csv``, projects the 68 landmark vertices through a 640×480 camera (f = 800
px, head ≈ 55 cm away), adds σ = 2 px noise, and times ``FaceTracker.step`` with a ridge prior.
Prints frames per second for a few settings. Figures are noisy when other jobs share the CPU.

    .venv/bin/python benchmarks/bench_online.py [--frames 600] [--repeat 3] [--compare-scipy]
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


def make_scene(rig, n_frames: int, noise_px: float, seed: int = 0):
    """Landmarks (T, 68, 2) and times of the test take driving the rig under a moving head."""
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
    args = ap.parse_args()
    data = shared_data_dir() / "rigs/ict_facekit"
    rig = load_rig(data, data / "vertex_indices.json")
    cam, pts, times = make_scene(rig, args.frames, args.noise)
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
    if args.compare_scipy:
        compare_scipy(rig, cam, pts, times)


if __name__ == "__main__":
    main()
