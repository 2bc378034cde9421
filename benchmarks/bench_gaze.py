"""Gaze accuracy and cost (issue 19): drawn eyes with known angles, and the two iris sources on real video.

1. **Drawn eyes** (``tests/solver/synthetic_eyes.py``): iris and pupil discs turned by known yaw /
   pitch (yaw ±30°, pitch ±20°, 11 gazes) under three head poses, 60 px wide eyes, grey-level noise
   σ = 3; pupils located by Timm & Barth (:func:`solver.landmarks.eyes.eyes_from_image`) and solved
   on the eyeball model (:func:`solver.tracking.gaze.solve_gaze`): mean and worst angle error, and
   the pupil search's CPU time per frame (both eyes).
2. **single_face.mp4** (640×360, eyes ~26 px wide), solved on ICT-FaceKit with gaze on through
   each detector: how far dlib + Timm & Barth's pupil is from MediaPipe's iris point (two independent
   methods), and how far the two sessions' calibrated gaze angles are apart. The clip has no gaze
   labels; the performer mostly looks at the camera.

    .venv/bin/python benchmarks/bench_gaze.py [--no-video]
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
cv2.setNumThreads(1)

from solver.landmarks.eyes import eyes_from_image  # noqa: E402
from solver.paths import shared_data_dir  # noqa: E402
from solver.tracking.gaze import EyeModel, solve_gaze  # noqa: E402
from tests.solver.synthetic_eyes import K, render  # noqa: E402

GRID = [(0, 0), (15, 0), (-15, 0), (0, 10), (0, -10), (20, 12), (-25, -8), (10, -15), (30, 0), (0, 20), (0, -20)]
HEADS = [(0, 0), (20, 0), (-15, 10)]


def drawn_eyes() -> None:
    errs, cpu = [], []
    for g in GRID:
        for h in HEADS:
            img, pts, rvec, tvec, L = render([g, g], h)
            c0 = time.process_time()
            eyes = eyes_from_image(img, pts)
            cpu.append(time.process_time() - c0)
            got = np.degrees(solve_gaze(EyeModel.from_corners(L), eyes, pts, rvec, tvec, K)[:, :2])
            errs.append(np.abs(got - np.array([g, g])))
    e = np.array(errs)
    print(f"drawn eyes, {len(errs)} frames × 2 eyes: mean |error| yaw {e[..., 0].mean():.2f}°, pitch "
          f"{e[..., 1].mean():.2f}°; worst yaw {e[..., 0].max():.2f}°, pitch {e[..., 1].max():.2f}°; "
          f"Timm & Barth {np.median(cpu) * 1e3:.1f} ms CPU per frame (both eyes)")


def real_video() -> None:
    from solver.rig import load_rig
    from solver.session import CaptureSession
    from solver.settings import CaptureSettings
    from solver.take import TakeSource, build_prior, resolve_camera

    data = shared_data_dir()
    rig = load_rig(data / "rigs/ict_facekit", data / "rigs/ict_facekit/vertex_indices.json")
    video = data / "videos/single_face.mp4"
    out = {}
    for det in ("mediapipe", "dlib"):
        settings = CaptureSettings(detector=det, prior_method="ridge")
        take = TakeSource.from_video(video, det, eyes=True)
        result = CaptureSession(rig, resolve_camera(None, take.image_size), build_prior(rig, None, settings),
                                settings).run(take)
        out[det] = (take.eyes, result)
    (me, mr), (de, dr) = out["mediapipe"], out["dlib"]
    d, width = [], []
    for k, f in enumerate(mr.frames):
        f = int(f)
        if f in me and f in de and not (mr.lost[k] or dr.lost[k]):
            for e in range(2):
                if np.isfinite(me[f][e]).all() and np.isfinite(de[f][e]).all():
                    d.append(np.linalg.norm(me[f][e, :2] - de[f][e, :2]))
                    width.append(np.linalg.norm(dr.landmarks[k, 36 + 6 * e] - dr.landmarks[k, 39 + 6 * e]))
    d, width = np.array(d), np.array(width)
    print(f"single_face.mp4: {len(d)} eye pairs; dlib+Timm&Barth vs MediaPipe iris: median {np.median(d):.2f} px "
          f"({np.median(d / width) * 100:.1f} % of the {np.median(width):.1f} px eye width), 90th pct {np.percentile(d, 90):.2f} px")
    from solver.landmarks.io import eyes_rows
    from solver.tracking.gaze import calibration_offset, raw_gaze

    for det, (eyes, res) in out.items():
        raw = raw_gaze(EyeModel.from_rig(rig), eyes_rows(res.frames, eyes), None, res.rvecs, res.tvecs,
                       res.camera.K, res.lost)
        before = np.degrees(calibration_offset(raw))
        print(f"  {det}: offset of the rig's own eyeballs (yaw R/L, pitch) {before[0, 0]:.1f}°/{before[1, 0]:.1f}°, "
              f"{before[0, 1]:.1f}°; left after moving them: {np.degrees(np.abs(res.gaze_offset)).max():.1f}° at most")
    a, b = np.degrees(mr.gaze), np.degrees(dr.gaze)
    diff = np.abs(a - b)
    r = [np.corrcoef(a[:, e, i], b[:, e, i])[0, 1] for i in range(2) for e in range(2)]
    print(f"  gaze of the two sessions: mean |difference| yaw {np.nanmean(diff[..., 0]):.2f}°, pitch "
          f"{np.nanmean(diff[..., 1]):.2f}°; correlation yaw {r[0]:.2f}/{r[1]:.2f}, pitch {r[2]:.2f}/{r[3]:.2f} "
          f"(right/left eye); spread (5–95 %) of MediaPipe's yaw {np.subtract(*np.nanpercentile(a[..., 0], [95, 5])):.1f}°, "
          f"pitch {np.subtract(*np.nanpercentile(a[..., 1], [95, 5])):.1f}°")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()
    drawn_eyes()
    if args.video:
        real_video()


if __name__ == "__main__":
    main()
