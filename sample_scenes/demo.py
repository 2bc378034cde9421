"""The whole facecap job in one command, on an embedded default that needs no input.

    .venv/bin/python -m sample_scenes.demo --out out/demo

1. builds the sample head rig (``sample_scenes/sample_rig.py``: 52 ARKit shape keys, 68 landmark
   vertices) and fits its neutral to the face of scikit-image's public-domain ``astronaut`` photo
   (68 landmarks from the dlib detector, a thin-plate warp of the mesh);
2. synthesises a 30 fps take by warping the photo (``solver.evaluation.synth_video``, piecewise-affine) through
   the sample rig's procedural expressions (blinks, talking, smile, brow raise, frown) with a small
   head motion, so the true weights of every frame are known;
3. in Blender (the ``bpy`` module, through the add-on's own operators): loads the take as a Movie
   Clip, trains the 3D prior from a synthetic Live Link CSV of the rig's procedural animation,
   detects the 68 landmarks into the clip's tracks, solves, and bakes shape-key keyframes (and the
   head pose) into new Actions;
4. writes ``demo.blend`` and ``contact_sheet.png`` (the solved face, projected with the solved pose
   and camera, drawn over video frames as feature lines: cyan = the mesh's outline, red = the
   solved landmark contours, green = the detected landmarks; each cell prints the strongest solved
   weights and, for the synthetic take, the true ones beside them) and prints how close the solved
   weights are to the true ones.

With ``../shared/data`` present, ``--rig ict`` does the same for ICT-FaceKit on
``videos/single_face.mp4`` (prior trained on the two Live Link Face ROM takes):

    .venv/bin/python -m sample_scenes.demo --rig ict --out out/demo_ict

``--video FILE`` solves another video (on the sample head fitted to its first face, or with
``--import-rig DIR --landmark-vertices JSON`` on an OBJ-set rig). Bad input ends with one
``facecap demo: error: …`` line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.errors import FacecapError, InputFileError
from solver.evaluation.figures import write_solve_sheet
from solver.settings import ACTOR_CALIBRATIONS, DETECTORS
from solver.paths import PROJECT_ROOT, shared_data_dir


# Shapes whose solved curves are compared with the truth (the ones the procedural take drives most).
REPORT_SHAPES = ("jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "mouthSmileRight",
                 "browInnerUp", "browDownLeft", "mouthFrownLeft")


def log(msg: str) -> None:
    print(f"facecap demo: {msg}", flush=True)


@dataclass
class DemoResult:
    """What the demo wrote and measured (plain values, for tests and the summary)."""

    blend: Path
    contact_sheet: Path
    video: Path
    action: str
    n_frames: int
    n_lost: int
    mean_reprojection_px: float
    shape_keys: list[str]
    weights_mae: float | None = None          # vs the synthetic take's true weights
    correlations: dict[str, float] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)


# ============================================================================ inputs
def astronaut_face(size: tuple[int, int] = (640, 480), iod: float = 110.0):
    """scikit-image's astronaut photo (public domain) framed like a webcam shot + its 68 landmarks."""
    try:
        from skimage import data
    except ImportError:
        raise FacecapError("the demo needs scikit-image for its astronaut photo: "
                           ".venv/bin/pip install scikit-image") from None
    import cv2

    from solver.landmarks.detectors import landmarks_from_image
    from solver.evaluation.synth_video import frame_face

    image = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    points = landmarks_from_image(image, "dlib")
    if points is None:
        raise FacecapError("dlib found no face in the astronaut photo")
    return frame_face(image, points, size=size, iod=iod)


def synthesize_take(out: Path, rig, image, points, n_frames: int, fps: float, seed: int):
    """Warp the photo through the rig's procedural expressions; returns (video, true weights, times)."""
    from sample_scenes.sample_rig import sample_animation
    from solver.retarget.livelink import write_weights_csv
    from solver.evaluation.synth_video import make_expression_video, rig_expression_offsets

    weights = sample_animation(n_frames, fps=fps, seed=seed, names=rig.names)
    offsets = rig_expression_offsets(rig, weights, points)
    video = out / "astronaut_take.mp4"
    _, times = make_expression_video(image, points, video, n_frames, seed=seed, fps=fps,
                                     offsets=offsets, landmarks_csv=out / "astronaut_take_true_landmarks.csv")
    write_weights_csv(out / "astronaut_take_true_weights.csv", rig.names, weights, times)
    return video, weights, times


def write_training_take(path: Path, names: list[str], fps: float, seed: int, seconds: float = 60.0) -> Path:
    """A Live Link Face-layout CSV of the sample rig's procedural animation, to train the prior on."""
    from sample_scenes.sample_rig import sample_animation
    from solver.retarget.livelink import write_weights_csv

    chunks = [sample_animation(int(10 * fps), fps=fps, seed=seed + k, names=names)
              for k in range(max(1, int(seconds // 10)))]
    weights = np.concatenate(chunks)
    write_weights_csv(path, names, weights, np.arange(len(weights)) / fps)
    return path


# ============================================================================ Blender
def _register_addon():
    import facecap_addon

    import bpy
    if not hasattr(bpy.types.Scene, "facecap"):
        facecap_addon.register()


def _run_op(op, **kwargs) -> None:
    """Run an add-on operator; its ERROR report (not a traceback) becomes a FacecapError."""
    import bpy

    try:
        result = op(**kwargs)
    except RuntimeError as exc:           # Blender raises reports of CANCELLED operators
        raise FacecapError(str(exc).replace("Error: ", "").strip()) from None
    if "FINISHED" not in result:
        raise FacecapError(f"{op.idname_py()} did not finish ({', '.join(result)})")
    del bpy


def build_sample_scene(rig):
    from sample_scenes.make_sample_rig import build_scene

    obj = build_scene(rig=rig)
    _register_addon()
    return obj


def build_obj_set_scene(rig_dir: Path, landmark_vertices: Path):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    _register_addon()
    before = set(bpy.data.objects)
    _run_op(bpy.ops.facecap.import_obj_set, directory=str(rig_dir), landmark_file=str(landmark_vertices))
    new = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
    if not new:
        raise FacecapError(f"{rig_dir}: importing the OBJ set made no mesh object")
    return new[0]


def solve_in_blender(obj, video: Path, prior_csvs: list[Path], prior_path: Path, frames: int | None,
                     detector: str | None = None, actor_calibration: str = "off"):
    """Load the clip, train the prior, detect into tracks, solve and bake; returns (job result, bake)."""
    import bpy

    from facecap_addon import operators

    scene = bpy.context.scene
    s = scene.facecap
    s.rig_object = obj
    if detector:
        s.detector = detector
    s.actor_calibration = actor_calibration
    _run_op(bpy.ops.facecap.load_video, filepath=str(video), set_frame_rate=True, set_frame_range=True)
    log(f"loaded {s.clip.name}: {s.clip.size[0]}×{s.clip.size[1]}, {s.clip.frame_duration} frames, "
        f"scene {scene.render.fps / scene.render.fps_base:g} fps, frames {scene.frame_start}–{scene.frame_end}")
    if prior_csvs:
        s.prior_source = "LIVELINK"
        s.prior_inputs = ";".join(str(p) for p in prior_csvs)
        t0 = time.perf_counter()
        _run_op(bpy.ops.facecap.train_prior, filepath=str(prior_path))
        s.use_prior = True
        log(f"prior: {s.prior_summary} ({time.perf_counter() - t0:.1f} s) → {prior_path.name}")
    else:
        s.use_prior = False
    t0 = time.perf_counter()
    _run_op(bpy.ops.facecap.detect_landmarks)
    log(f"detected landmarks into {len(s.clip.tracking.tracks)} clip tracks "
        f"({time.perf_counter() - t0:.1f} s)")
    s.head_pose = "OBJECT"
    t0 = time.perf_counter()
    job = operators.make_solve_job(bpy.context)
    bake = job.run()
    log(f"{s.status} ({time.perf_counter() - t0:.1f} s)")
    return job.result, bake


def save_blend(path: Path) -> None:
    """Save the open file as ``path`` atomically (compressed)."""
    from facecap_addon.scene_io import save_blend_atomic

    save_blend_atomic(path, compress=True)


# ============================================================================ main flow
def run_demo(out: Path, rig_kind: str = "sample", video: Path | None = None,
             import_rig: Path | None = None, landmark_vertices: Path | None = None,
             frames: int = 150, fps: float = 30.0, seed: int = 0, prior: bool = True,
             detector: str | None = None, actor_calibration: str = "off") -> DemoResult:
    """Run the whole job and write ``out/demo.blend`` + ``out/contact_sheet.png``."""
    from facecap_addon import keyframes, scene_io

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    truth = None
    prior_csvs: list[Path] = []
    files: dict[str, Path] = {}

    if rig_kind == "ict" and import_rig is None:
        shared = shared_data_dir()
        import_rig = shared / "rigs" / "ict_facekit"
        landmark_vertices = landmark_vertices or import_rig / "vertex_indices.json"
        video = video or shared / "videos" / "single_face.mp4"
        if not import_rig.is_dir():
            raise InputFileError(f"{import_rig}: ICT-FaceKit not found (needs ../shared/data)")
    if import_rig is not None:
        if video is None:
            raise FacecapError("--import-rig needs --video (the take to solve)")
        if landmark_vertices is None:
            raise FacecapError("--import-rig needs --landmark-vertices JSON (68 vertex indices)")
        video = Path(video)
        if not video.exists():
            raise InputFileError(f"{video}: video not found")
        log(f"importing OBJ-set rig {import_rig}")
        obj = build_obj_set_scene(Path(import_rig), Path(landmark_vertices))
        if prior:
            rom = shared_data_dir() / "captures" / "livelinkface" / "alexdjulin_rom"
            prior_csvs = sorted(rom.glob("*.csv")) if rom.is_dir() else []
        title = f"facecap: {video.name} on {obj.name}"
    else:
        from sample_scenes.sample_rig import fit_rig_to_landmarks, make_sample_rig

        if video is None:
            image, points = astronaut_face()
            log("astronaut photo: 68 landmarks from dlib")
            rig = fit_rig_to_landmarks(make_sample_rig(), points)
            video, truth, _ = synthesize_take(out, rig, image, points, frames, fps, seed)
            log(f"synthesised {video.name}: {frames} frames at {fps:g} fps (true weights known)")
            files["true_weights"] = out / "astronaut_take_true_weights.csv"
        else:
            from solver.landmarks.detectors import iter_video_landmarks

            video = Path(video)
            first = next((p for _, _, p in iter_video_landmarks(video, "dlib", limit=60) if p is not None), None)
            if first is None:
                raise FacecapError(f"{video}: no face in the first 60 frames to fit the sample head to")
            rig = fit_rig_to_landmarks(make_sample_rig(), first)
        obj = build_sample_scene(rig)
        if prior:
            prior_csvs = [write_training_take(out / "sample_rig_training_take.csv", rig.names, fps, seed + 1000)]
        title = f"facecap demo: {video.name} on the sample head"
    files["video"] = Path(video)

    result, bake = solve_in_blender(obj, Path(video), prior_csvs, out / "prior.npz", frames, detector,
                                    actor_calibration)
    rig_solved, key_names = scene_io.rig_for_object(obj)
    if result.actor_rig is not None:
        # the weights were solved on the performer's face: draw that face over the video
        log(result.actor_report.summary())
        rig_solved = result.actor_rig
        title += " (actor rig)"
    action = bake["action"]
    # read the keys back from the Action: the overlay shows what Blender will play
    baked = keyframes.sample_curves(action, key_names, np.asarray(bake["frames"], float),
                                    key=obj.data.shape_keys)
    blend = out / "demo.blend"
    save_blend(blend)
    log(f"wrote {blend} (Action '{action.name}', {len(key_names)} shape keys × {result.n_frames} frames)")
    sheet = out / "contact_sheet.png"
    write_solve_sheet(sheet, Path(video), rig_solved, result, baked, title=title, truth=truth)
    log(f"wrote {sheet}")

    err = result.reprojection_error_px
    res = DemoResult(blend=blend, contact_sheet=sheet, video=Path(video), action=action.name,
                     n_frames=result.n_frames, n_lost=int(result.lost.sum()),
                     mean_reprojection_px=float(np.nanmean(err)) if np.isfinite(err).any() else float("nan"),
                     shape_keys=list(key_names), files=files)
    if truth is not None:
        ok = ~result.lost
        solved = np.nan_to_num(baked)
        res.weights_mae = float(np.abs(solved[ok] - truth[ok]).mean())
        for name in REPORT_SHAPES:
            if name in result.names:
                k = result.names.index(name)
                a, b = truth[ok, k], solved[ok, k]
                if a.std() > 1e-6 and b.std() > 1e-6:
                    res.correlations[name] = float(np.corrcoef(a, b)[0, 1])
        log(f"solved vs true weights: mean abs error {res.weights_mae:.3f} over {ok.sum()} frames × "
            f"{truth.shape[1]} shapes; correlation " +
            ", ".join(f"{n} {c:.2f}" for n, c in res.correlations.items()))
    log(f"{res.n_frames} frames, {res.n_lost} lost, mean reprojection error "
        f"{res.mean_reprojection_px:.2f} px; total {time.perf_counter() - t_start:.1f} s")
    return res


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m facecap_addon.demo",
                                 description="Run the whole facecap job on an embedded default "
                                             "(sample head + synthetic astronaut take).")
    ap.add_argument("--out", type=Path, default=PROJECT_ROOT / "out" / "demo", help="output folder")
    ap.add_argument("--rig", choices=("sample", "ict"), default="sample",
                    help="sample head (default) or ICT-FaceKit from ../shared/data")
    ap.add_argument("--video", type=Path, help="solve this video instead of the synthetic take")
    ap.add_argument("--import-rig", type=Path, metavar="DIR", help="OBJ-set rig folder")
    ap.add_argument("--landmark-vertices", type=Path, metavar="JSON", help="68 landmark vertex indices")
    ap.add_argument("--frames", type=int, default=150, help="length of the synthetic take (default 150)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic take")
    ap.add_argument("--no-prior", action="store_true", help="solve without the 3D prior")
    ap.add_argument("--detector", choices=DETECTORS, default=None,
                    help="landmark source in Blender (default: the add-on's, mediapipe)")
    ap.add_argument("--actor-calibration", choices=ACTOR_CALIBRATIONS, default="off",
                    help="learn the performer's face first: online (first seconds) or take (whole take)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.frames < 2:
        print("facecap demo: error: --frames must be at least 2", file=sys.stderr)
        return 2
    try:
        run_demo(args.out, args.rig, args.video, args.import_rig, args.landmark_vertices,
                 frames=args.frames, seed=args.seed, prior=not args.no_prior, detector=args.detector,
                 actor_calibration=args.actor_calibration)
    except (FacecapError, OSError) as exc:     # the add-on's RigError is a FacecapError too
        print(f"facecap demo: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
