"""Jaw-line handling on real footage: reprojection error per ``TrackerSettings.jaw_mode``.

The 17 jaw-line landmarks (iBUG 0–16) that a detector finds lie on the face's silhouette, which
slides over the skin as the head turns and the mouth opens; "fixed" ties them to fixed rig
vertices anyway. This script detects dlib landmarks on ``videos/single_face.mp4`` (via
``solver.landmarks.detectors.iter_video_landmarks``), solves the ICT rig online with each jaw mode and prints:

* jaw→silhouette: distance (px) from each detected jaw landmark to the solved face's projected
  silhouette along that landmark's candidate strip (the same measure for every mode: it uses the
  silhouette of the solved shape and pose, not the mode's own correspondences);
* jaw (own): the jaw landmarks' error against the vertices the mode used;
* inner: error of the 51 inner landmarks (brows, eyes, nose, mouth), whose vertices are fixed in
  every mode — a better jaw model should not make them worse;
* fps of the solve (the detection is not timed).

    .venv/bin/python benchmarks/bench_jawline.py [--video PATH] [--prior-weight 20]
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.geometry.camera import Camera  # noqa: E402
from solver.prior.terms import RidgePrior  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.tracking.pose import project  # noqa: E402
from solver.rig import load_rig  # noqa: E402
from solver.tracking.tracker import JAW_LANDMARKS, FaceTracker, JawContour, TrackerSettings  # noqa: E402

INNER = np.arange(17, 68)


def detect(video: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """dlib landmarks (T, 68, 2) with NaN for lost frames, times (T,), and the image size."""
    from solver.landmarks.detectors import iter_video_landmarks
    from solver.landmarks.video import open_video

    reader = open_video(video)
    size = (reader.width, reader.height)
    pts, times = [], []
    for _idx, t, p in iter_video_landmarks(video, detector="dlib"):
        pts.append(np.full((68, 2), np.nan) if p is None else p)
        times.append(t)
    return np.array(pts), np.array(times), size


def silhouette_error(rig, contour: JawContour, weights, rvec, tvec, K, jaw_pts) -> np.ndarray:
    """Per jaw landmark: pixel distance to its strip's silhouette point on the solved face."""
    idx = contour.select(rig, weights, rvec, tvec, K)
    uv = project(rig.shape(weights)[idx], rvec, tvec, K)
    return np.linalg.norm(uv - jaw_pts, axis=1)


def run_mode(rig, cam, pts, times, settings, prior_weight, contour):
    tracker = FaceTracker(rig, cam, RidgePrior(prior_weight), settings)
    sil, own, inner, n = [], [], [], 0
    t0 = time.process_time()
    results = [tracker.step(None if np.isnan(p).any() else p, t) for p, t in zip(pts, times)]
    fps = len(pts) / max(time.process_time() - t0, 1e-9)
    for p, r in zip(pts, results):
        if r.lost:
            continue
        n += 1
        err = np.linalg.norm(r.landmarks_projected - p, axis=1)
        own.append(err[JAW_LANDMARKS].mean())
        inner.append(err[INNER].mean())
        sil.append(silhouette_error(rig, contour, r.weights, r.rvec, r.tvec, cam.K, p[JAW_LANDMARKS]).mean())
    return np.mean(sil), np.mean(own), np.mean(inner), n, fps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", type=Path, default=shared_data_dir() / "videos/single_face.mp4")
    ap.add_argument("--prior-weight", type=float, default=20.0, help="ridge prior weight (px² per unit²)")
    args = ap.parse_args()
    data = shared_data_dir() / "rigs/ict_facekit"
    rig = load_rig(data, data / "vertex_indices.json")
    pts, times, size = detect(args.video)
    cam = Camera.guess(*size)
    contour = JawContour.from_rig(rig)
    print(f"{args.video.name}: {len(pts)} frames, {int(np.isnan(pts[:, 0, 0]).sum())} without a face, "
          f"{size[0]}x{size[1]}, guessed focal {cam.fx:.0f} px, ridge prior {args.prior_weight:g}")
    print(f"{'jaw mode':28s} {'jaw→silhouette':>15s} {'jaw (own)':>10s} {'inner':>7s}  (mean px)   fps")
    modes = [("fixed", TrackerSettings(jaw_mode="fixed")),
             ("downweight 0.25", TrackerSettings(jaw_mode="downweight", jaw_weight=0.25)),
             ("contour", TrackerSettings(jaw_mode="contour")),
             ("contour, weight 0.5", TrackerSettings(jaw_mode="contour", jaw_weight=0.5)),
             ("contour, 2 passes", TrackerSettings(jaw_mode="contour", contour_passes=2))]
    for name, settings in modes:
        sil, own, inner, n, fps = run_mode(rig, cam, pts, times, settings, args.prior_weight, contour)
        print(f"{name:28s} {sil:15.2f} {own:10.2f} {inner:7.2f}              {fps:5.0f}")


if __name__ == "__main__":
    main()
