"""Headless batch solve: videos × face rigs → baked shape-key Actions in a .blend.

Inside Blender::

    blender -b rig.blend -P facecap_addon/batch.py -- --video take.mp4 --rig-object Face \\
        [--prior prior.npz] --out result.blend

With the ``bpy`` module (no Blender install)::

    python -m facecap_addon.batch --blend rig.blend --video a.mp4 b.mp4 --rig-object FaceA FaceB \\
        --out result.blend
    python -m facecap_addon.batch --import-rig ../shared/data/rigs/ict_facekit \\
        --landmark-vertices ../shared/data/rigs/ict_facekit/vertex_indices.json \\
        --video ../shared/data/videos/single_face.mp4 --out ict_take.blend

Every take is solved on every rig; each (take, rig) pair gets a new Action named after the take
(``<take>_<rig>`` when there are several rigs) on the rig's shape keys; existing Actions are never
overwritten unless ``--replace``. ``--apply-to OBJ …`` retargets each take, as solved on the first
rig, onto further meshes without solving them (through their shape mappings: no landmark vertices
needed; Action ``<take>_<OBJ>``); ``--fit-actor`` first fits the performer's face on each take
(:func:`solver.actor.calibration.fit_actor_from_landmarks`) and bakes onto a new actor copy of each rig,
``<rig> <take> Actor``, the rig itself untouched; ``--apply-mapping JSON|PRESET …`` (one for all or one per
``--apply-to`` object) sets their retarget rules first. ``--export-llf DIR`` also writes every
solved take as a Live Link Face CSV, ``DIR/<take>_<rig>.csv`` (from its Action, as the panel's
Export does; atomic; rows at the app's 60 per second, ``--llf-fps FPS|source`` to
choose). Each video is also loaded as a Movie Clip with the 68 landmark
tracks. ``--camera``, ``--aam``, ``--prior`` and ``--landmarks`` pass through to the solver, and
every capture setting has a flag (the same table as ``python -m solver solve``: ``--detector``,
``--jaw-mode``, ``--prior-scale``, … see ``--help``); each take runs through the one capture session
(:class:`solver.session.CaptureSession`). Progress goes to stdout as ``facecap: …`` lines; bad input ends with one
``facecap batch: error: …`` line on stderr and exit code 2 — checked before the first take: the
.blend, every take's video, name and landmark file (against its video: size, length, rate), and every
file the run will write (:func:`plan_outputs`: the .blend, each take's quality report and
``--export-llf`` CSV — writable, not an input, not each other, inside their folders). The reports
and exports are staged and renamed into place after the .blend is saved; a failure leaves none. Warnings (frames rejected, a take with no face: nothing baked) are ``facecap batch:
warning: …`` lines. The output .blend is written to a temporary file beside it and renamed into
place; Ctrl-C or SIGTERM leave no temporary file and the old output intact (exit 130 / 143).

``--start``/``--end`` solve (and detect) only those video frames (counted from 0), at their true
times; ``--keys-on-scene-frames`` keys whole scene frames (interpolated) instead of each video
frame's true time, ``--reduce-keys TOL`` drops keys linear interpolation reproduces within TOL, and
``--controls`` also keys the weights as ARKit-named properties of a "FaceCap Controls" empty that
drivers can read.

``--manifest jobs.json`` runs a job manifest instead, one fresh process per take, resumable
(:mod:`facecap_addon.batch_manifest`, :mod:`solver.jobs`).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import os
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    # Run as a script (blender -P …/batch.py, python …/batch.py): import the add-on package this
    # file belongs to, so the relative imports below work in a checkout and in an installed extension.
    _here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, os.path.dirname(_here))
    __package__ = os.path.basename(_here)
    importlib.import_module(__package__)

import bpy  # noqa: E402

from solver.commands import add_version_argument, use_plain_help  # noqa: E402
from solver.errors import FacecapError, one_line, print_warnings_as_lines  # noqa: E402
from solver.fileio import (Terminated, check_output_path, exit_code, interrupts_as_exceptions,  # noqa: E402
                           release_after_interrupt)
from solver.landmarks.io import read_landmarks  # noqa: E402
from solver.cli import OneLineParser  # noqa: E402
from solver.landmarks.native_logs import quiet_native_logs  # noqa: E402
from solver.options import add_arguments, number, parse_frame_list, settings_from_args  # noqa: E402
from solver.rig import load_landmark_vertices  # noqa: E402
from solver.progress import run_steps  # noqa: E402
from solver.retarget.livelink import add_llf_fps_argument  # noqa: E402
from solver.session import CaptureSession  # noqa: E402
from solver.prior.default import prior_label  # noqa: E402
from solver.take import TakeSource, build_prior, detect_steps, open_video_checked, resolve_camera  # noqa: E402
from solver.validate import check_track_for_video  # noqa: E402

from . import livelink_io, retarget_io, rig_io, scene_io  # noqa: E402
from .bake import bake_result, driven_warning  # noqa: E402
from .controls import CONTROLS_NAME  # noqa: E402


class BatchError(FacecapError):
    """Bad batch input: printed as one line, exit code 2."""


class BatchParser(OneLineParser):
    """Flag errors as one ``facecap batch: error: …`` line, like every other batch error."""

    error_prefix = "facecap batch: error: "


def build_parser() -> argparse.ArgumentParser:
    ap = BatchParser(
        prog="facecap batch", description="Solve videos onto face rigs and bake shape-key Actions.")
    ap.add_argument("--blend", help="open this .blend first (not needed under 'blender -b file.blend')")
    ap.add_argument("--video", nargs="+", required=True, help="one or more takes (video or image folder)")
    ap.add_argument("--rig-object", nargs="+", default=[], metavar="NAME",
                    help="mesh object(s) with shape keys to animate")
    ap.add_argument("--import-rig", metavar="DIR", help="build the rig object from an OBJ-set folder")
    ap.add_argument("--landmark-vertices", metavar="JSON",
                    help="68 landmark vertex indices for --import-rig (or to override the object's)")
    ap.add_argument("--rig-scale", type=number("--rig-scale"), default=0.01,
                    help="object scale for --import-rig (0.01: centimetre OBJs; default)")
    ap.add_argument("--prior", nargs="+", default=[], metavar="NPZ",
                    help="trained prior: one for all rigs or one per rig (default: facecap's bundled "
                         "prior from the Live Link Face ROM takes, mapped onto each rig's shape names)")
    ap.add_argument("--no-prior", action="store_true", help="solve without a prior (a plain bounded fit)")
    ap.add_argument("--camera", metavar="JSON", help="camera intrinsics (default: guessed per video)")
    ap.add_argument("--aam", metavar="NPZ", help="AAM to refine detected landmarks")
    ap.add_argument("--landmarks", nargs="+", default=[], metavar="FILE",
                    help="precomputed landmark files, one per video (skips detection)")
    ap.add_argument("--take-name", nargs="+", default=[], help="Action names, one per video "
                    "(default: the video file's stem)")
    ap.add_argument("--neutral-frames", nargs="+", default=[], metavar="FRAMES",
                    help="each video's frames (0-based, e.g. '0-15, 240') where the performer's face is at "
                         "rest: one list per video, or one for all; neutral calibration takes them as the "
                         "rig's neutral (default: the rest is found)")
    ap.add_argument("--rest-take", metavar="FILE",
                    help="another take of the same performer, with the same detector and camera (a landmark "
                         "file, or a video to detect): its resting face is every video's rest, for takes "
                         "that never rest (default: each take's rest is found in the take)")
    ap.add_argument("--rest-frames", metavar="FRAMES",
                    help="with --rest-take: its frames (0-based) where the face is at rest (default: found)")
    ap.add_argument("--replace", action="store_true",
                    help="overwrite existing Actions of the same name (default: keep them)")
    ap.add_argument("--head-pose", choices=["none", "object", "camera"], default="none",
                    help="also key the head pose on the rig object or on the camera")
    ap.add_argument("--keys-on-scene-frames", action="store_true",
                    help="key every whole scene frame, interpolated from the solve (default: a key at "
                         "each video frame's true time, between scene frames when the rates differ)")
    ap.add_argument("--reduce-keys", type=float, default=0.0, metavar="TOL",
                    help="drop keys that linear interpolation between the kept ones reproduces within "
                         "TOL (a weight, e.g. 0.005; default 0: keep every key)")
    ap.add_argument("--controls", action="store_true",
                    help="also key the weights as ARKit-named custom properties of an empty 'FaceCap "
                         "Controls' ('FaceCap Controls <rig>' with several rigs) for drivers")
    ap.add_argument("--match-scene", action="store_true",
                    help="set the scene frame rate, range and render resolution from the first video, "
                         "and with --head-pose make the FaceCap camera the scene camera (a new scene, "
                         "made when no --blend is given, always takes them)")
    ap.add_argument("--no-clips", action="store_true", help="do not add the videos as Movie Clips")
    ap.add_argument("--no-quality", action="store_true",
                    help="do not write the per-frame quality report of each take (<take>.quality.csv and "
                         ".png beside the output .blend; <take>_<rig>.quality.* with several rigs)")
    ap.add_argument("--apply-to", nargs="+", default=[], metavar="OBJ",
                    help="also retarget each take (as solved on the first rig) onto these meshes "
                         "through their shape mappings, without solving them")
    ap.add_argument("--apply-mapping", nargs="+", default=[], metavar="JSON|PRESET",
                    help="retarget rules for --apply-to: a mapping JSON or a preset (arkit52, "
                         "livelinkface, ict-facekit), one for all targets or one per target")
    ap.add_argument("--export-llf", metavar="DIR",
                    help="also write each solved take as a Live Link Face CSV, DIR/<take>_<rig>.csv")
    add_llf_fps_argument(ap)
    ap.add_argument("--fit-actor", action="store_true",
                    help="fit the performer's face on each take before solving it (actor calibration "
                         "on the whole take) and bake onto a new actor copy of each rig, '<rig> <take> "
                         "Actor'; the rigs themselves are left untouched")
    ap.add_argument("--out", required=True, help="output .blend (written atomically)")
    add_arguments(ap)
    add_version_argument(ap)
    use_plain_help(ap)
    return ap


def _argv(argv):
    if argv is not None:
        return list(argv)
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]


def log(msg: str) -> None:
    print(f"facecap: {msg}", flush=True)


def warn(msg: str) -> None:
    print(f"facecap batch: warning: {one_line(msg)}", file=sys.stderr, flush=True)


def _ensure_registered() -> None:
    if not hasattr(bpy.types.Object, "facecap"):
        importlib.import_module(__package__).register()


def _check_args(args) -> None:
    for v in args.video:
        if not os.path.exists(v):
            raise BatchError(f"{v}: video not found")
    if not args.rig_object and not args.import_rig:
        raise BatchError("give --rig-object NAME (objects in the .blend) or --import-rig DIR")
    if args.landmarks and len(args.landmarks) != len(args.video):
        raise BatchError(f"--landmarks needs one file per video ({len(args.video)}), "
                         f"got {len(args.landmarks)}")
    if args.take_name and len(args.take_name) != len(args.video):
        raise BatchError("--take-name needs one name per video")
    if len(args.neutral_frames) not in (0, 1, len(args.video)):
        raise BatchError(f"--neutral-frames needs one frame list per video ({len(args.video)}) or one for "
                         f"all, got {len(args.neutral_frames)}")
    for text in args.neutral_frames:
        parse_frame_list(text, "--neutral-frames")
    if args.rest_take and args.neutral_frames:
        raise BatchError("--neutral-frames marks each take's own rest and --rest-take takes it from another "
                         "take; give one of them")
    if args.rest_frames and not args.rest_take:
        raise BatchError("--rest-frames marks the rest take's frames at rest; give the take with --rest-take")
    if args.rest_frames:
        parse_frame_list(args.rest_frames, "--rest-frames")
    if args.rest_take and not os.path.exists(args.rest_take):
        raise BatchError(f"{args.rest_take}: rest take not found")
    names = _take_names(args)
    if any(not n.strip() for n in names):
        raise BatchError("--take-name: a take name is empty; give every take a name")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BatchError(f"two takes are named {dup[0]!r} (their Actions and reports would collide); "
                         "give each a name with --take-name")
    if args.apply_mapping and not args.apply_to:
        raise BatchError("--apply-mapping needs --apply-to OBJ (the meshes to retarget onto)")
    if args.apply_mapping and len(args.apply_mapping) not in (1, len(args.apply_to)):
        raise BatchError(f"--apply-mapping needs one mapping or one per --apply-to object "
                         f"({len(args.apply_to)}), got {len(args.apply_mapping)}")
    if not args.reduce_keys >= 0:
        raise BatchError(f"--reduce-keys needs a tolerance ≥ 0 (a weight, e.g. 0.005), got {args.reduce_keys}")
    if args.export_llf and Path(args.export_llf).exists() and not Path(args.export_llf).is_dir():
        raise BatchError(f"{args.export_llf}: --export-llf needs a folder, this is a file")
    if args.blend:
        check_blend_file(args.blend)
    check_output_path(args.out, _inputs(args), "--out", (".blend",))


#: First bytes of a .blend: plain, gzip- or zstd-compressed.
BLEND_MAGIC = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")


def check_blend_file(path) -> None:
    """``path`` is a regular file that starts like a .blend (else Blender's open raises a bare
    RuntimeError after printing its own lines)."""
    from solver.fileio import MAX_NPZ_BYTES, check_input_file

    path = check_input_file(path, ".blend file", 4 * MAX_NPZ_BYTES)
    with open(path, "rb") as fh:
        head = fh.read(8)
    if not head.startswith(BLEND_MAGIC):
        raise BatchError(f"{path}: not a .blend file (it does not start with Blender's header); "
                         "give a file saved by Blender")


def _neutral_frames(args, i: int) -> list[int] | None:
    """Video ``i``'s marked neutral frames (``--neutral-frames``: one list per video or one for all)."""
    if not args.neutral_frames:
        return None
    text = args.neutral_frames[i if len(args.neutral_frames) > 1 else 0]
    return parse_frame_list(text, "--neutral-frames")


def _rest_take(args, settings):
    """The ``--rest-take`` of every video (its landmarks read or detected once), or None."""
    from solver.take import rest_take_from_path

    if not args.rest_take:
        return None
    rest = rest_take_from_path(args.rest_take, settings.detector, args.aam, args.rest_frames, "--rest-frames")
    rest.frames = list(rest.frames)     # detected once, solved with every take and rig
    found = sum(pts is not None for _, _, pts in rest.frames)
    log(f"rest take {args.rest_take}: {len(rest.frames)} frames, face found on {found}")
    return rest


def _take_names(args) -> list[str]:
    """Each video's take name: ``--take-name`` or the video file's stem."""
    return list(args.take_name) if args.take_name else [Path(v).stem for v in args.video]


def _inputs(args) -> list:
    """Every file the run reads (no output may be one of them, by any spelling or link)."""
    return [args.blend, bpy.data.filepath, *args.video, *args.landmarks, *args.prior, args.camera, args.aam,
            args.import_rig, args.landmark_vertices, *args.apply_mapping, args.rest_take]


def plan_outputs(args, rig_names: list[str]) -> tuple:
    """Every file the run will write, checked before the first take: the .blend, each (take, rig)
    quality report beside it (``<Action>.quality.csv``/``.png``, unless ``--no-quality``) and each
    ``--export-llf`` CSV. Returns ``(plan, {(take, rig): {"quality": path, "llf": path}})``;
    a take name that would write outside the output folders (``../x``) is refused here."""
    from solver.evaluation.quality import quality_path
    from solver.fileio import OutputPlan

    plan = OutputPlan(_inputs(args))
    plan.add(args.out, "--out", (".blend",))
    folder = Path(os.path.abspath(args.out)).parent
    paths = {}
    for i, take_name in enumerate(_take_names(args)):
        for k, rig_name in enumerate(rig_names):
            name = take_name if len(rig_names) == 1 else f"{take_name}_{rig_name}"
            entry = {}
            if not args.no_quality:
                report = quality_path(folder / f"{name}.csv")
                what = f"take {take_name!r}: its quality report"
                entry["quality"] = plan.add(report, what, within=folder)
                plan.add(report.with_suffix(".png"), what, within=folder)
            if args.export_llf:
                solved = f"{rig_name} {take_name} Actor" if args.fit_actor else rig_name
                entry["llf"] = plan.add(Path(args.export_llf) / f"{take_name}_{solved}.csv",
                                        f"take {take_name!r}: --export-llf", (".csv",), within=args.export_llf)
            paths[(i, k)] = entry
    return plan, paths


def check_takes(args) -> dict:
    """Every take's inputs, checked before the first take runs: the video opens and, with
    ``--landmarks``, its landmark file reads and fits the video (size, length, rate). Returns the
    landmark tracks read, by take."""
    tracks = {}
    for i, video in enumerate(args.video):
        reader = open_video_checked(video)
        if args.landmarks:
            track = read_landmarks(args.landmarks[i])
            check_track_for_video(track, reader.width, reader.height, reader.frame_count,
                                  reader.fps if reader.is_video else None, not reader.is_video,
                                  args.landmarks[i], video)
            tracks[i] = track
    return tracks


def _rig_objects(args) -> list:
    objs = []
    if args.import_rig:
        if not args.landmark_vertices:
            raise BatchError("--import-rig needs --landmark-vertices JSON (68 vertex indices)")
        log(f"importing rig {args.import_rig}")
        obj = rig_io.import_obj_set(args.import_rig, args.landmark_vertices, scale=args.rig_scale)
        log(f"rig {obj.name}: {len(obj.data.vertices)} vertices, "
            f"{len(rig_io.shape_key_names(obj))} shape keys")
        objs.append(obj)
    for name in args.rig_object:
        obj = bpy.data.objects.get(name)
        if obj is None:
            meshes = [o.name for o in bpy.data.objects if o.type == "MESH"]
            raise BatchError(f"no object named {name!r} in the .blend (meshes: {', '.join(meshes) or 'none'})")
        if args.landmark_vertices and not args.import_rig:
            lmv = load_landmark_vertices(args.landmark_vertices, len(obj.data.vertices))
            rig_io.set_landmark_vertices(obj, lmv)
        objs.append(obj)
    return objs


def _apply_targets(args, solved) -> list:
    """The ``--apply-to`` meshes, their ``--apply-mapping`` rules applied (checked before any solve)."""
    from solver.retarget.mapping import load_mapping

    objs = []
    for k, name in enumerate(args.apply_to):
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH" or not rig_io.shape_key_names(obj):
            meshes = [o.name for o in bpy.data.objects if o.type == "MESH" and rig_io.shape_key_names(o)]
            raise BatchError(f"--apply-to: no mesh with shape keys named {name!r} "
                             f"(meshes with shape keys: {', '.join(meshes) or 'none'})")
        if obj in solved:
            raise BatchError(f"--apply-to {name}: this rig is already solved (--rig-object); "
                             "retarget onto other meshes")
        if args.apply_mapping:
            spec = args.apply_mapping[min(k, len(args.apply_mapping) - 1)]
            matched, _ = retarget_io.apply_mapping(obj, load_mapping(spec))
            log(f"{name}: mapping {spec} set the rules of {len(matched)} shape keys")
        objs.append(obj)
    return objs


def _retarget_and_export(args, scene, take_name: str, baked: list, targets: list, plan=None, paths=None) -> None:
    """Retarget the take solved on the first rig onto ``targets``; write the ``--export-llf`` CSVs."""
    if targets:
        _k, obj, action = baked[0]
        take = livelink_io.take_from_action(action, obj, scene)
        take.label = take_name
        for o in retarget_io.retarget_onto(take, targets, replace=args.replace):
            log(f"{take_name} retargeted: {o.summary()}")
    if args.export_llf:
        for k, obj, action in baked:
            path = paths[k]["llf"]           # planned before the first take (the run's output plan)
            take, _ = livelink_io.export_livelink_csv(action, plan.staged(path), obj, scene, fps=args.llf_fps)
            rate = "at the take's rate" if args.llf_fps is None else f"at {args.llf_fps:g} rows/s"
            log(f"{take_name} → {obj.name}: wrote {take.n_frames} frames as a Live Link Face take {rate} to {path}")


def _progress_logger(label: str):
    """A progress callback that prints at most once a second (and at the end)."""
    last = [0.0]

    def progress(p):
        now = time.perf_counter()
        if now - last[0] > 1.0 or p.done == p.total:
            last[0] = now
            log(f"{label} {p.done}/{p.total or '?'}")
    return progress


def _landmarks_for(args, i: int, video: str, settings, tracks: dict):
    """The landmark track of video ``i``: from its file (read and checked by :func:`check_takes`)
    or detected."""
    if args.landmarks:
        track = tracks[i]
        log(f"{Path(video).name}: {len(track)} landmark frames from {args.landmarks[i]}")
        return track
    # only the frames to solve are detected (--start/--end)
    steps = detect_steps(video, settings.detector, args.aam, 1, settings.frame_start, settings.frame_end,
                         eyes=settings.gaze, scores=settings.uses_network_scores)
    track = run_steps(steps,
                      _progress_logger(f"{Path(video).name}: detecting"))
    log(f"{Path(video).name}: {len(track)} frames, face found on {len(track) - int(track.lost.sum())}")
    return track


def _settings(args):
    """The capture settings of the flags; ``--fit-actor`` is actor calibration on the whole take."""
    import dataclasses

    settings = settings_from_args(args)
    if args.fit_actor:
        if settings.actor_calibration not in ("off", "take"):
            raise BatchError(f"--fit-actor fits the actor on the whole take; it cannot go with "
                             f"--actor-calibration {settings.actor_calibration}")
        settings = dataclasses.replace(settings, actor_calibration="take")
    return settings


def _solve_target(args, scene, obj, keys, result, take_name: str):
    """Where a solved take is baked: with ``--fit-actor`` a new actor copy of the rig, else the rig."""
    if not args.fit_actor or result.actor_rig is None:
        return obj
    from . import actor_io

    actor = actor_io.create_actor_object(scene, obj, result.actor_rig, keys, f"{obj.name} {take_name} Actor")
    log(f"{take_name} → {obj.name}: {result.actor_report.summary()}; actor object '{actor.name}'")
    return actor


def run(args) -> int:
    _check_args(args)
    settings = _settings(args)
    if args.blend:
        try:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
        except RuntimeError as exc:
            raise BatchError(f"{args.blend}: Blender cannot open it ({str(exc).strip()[:120]})") from None
    new_scene = not args.blend and not bpy.data.filepath
    if new_scene:
        # No .blend at all: start from an empty scene rather than the default cube, light and camera;
        # it takes the first video's frame rate and range (a user's own scene only with --match-scene).
        bpy.ops.wm.read_homefile(use_empty=True)
    _ensure_registered()
    scene = bpy.context.scene
    objs = _rig_objects(args)
    rigs = []
    for obj in objs:
        rig, keys = scene_io.rig_for_object(obj)
        rigs.append((obj, rig, keys))
    if args.prior and len(args.prior) not in (1, len(objs)):
        raise BatchError(f"--prior needs one file or one per rig ({len(objs)})")
    if args.prior and args.no_prior:
        raise BatchError("--prior and --no-prior exclude each other")
    prior_paths = [args.prior[min(k, len(args.prior) - 1)] if args.prior else None for k in range(len(rigs))]
    priors = [build_prior(rig, path, settings, default=not args.no_prior)
              for path, (_o, rig, _k) in zip(prior_paths, rigs)]
    for path, (obj, _r, _k) in zip(prior_paths, rigs):
        log(f"{obj.name}: {prior_label(path, settings.prior_method, not args.no_prior)}")
    targets = _apply_targets(args, objs)
    tracks = check_takes(args)
    plan, paths = plan_outputs(args, [o.name for o in objs])
    with plan:   # the .blend saved last; the reports and exports renamed into place after it, or none
        _solve_takes(args, scene, settings, rigs, priors, targets, tracks, new_scene, plan, paths)
        try:
            scene_io.save_blend_atomic(args.out)
        except OSError as exc:
            raise BatchError(str(exc)) from None
    log(f"wrote {args.out}" + (f" and {len(plan.written)} reports/exports" if plan.written else ""))
    return 0


def _solve_takes(args, scene, settings, rigs, priors, targets, tracks, new_scene, plan, paths) -> None:
    """Solve every take on every rig, bake it, stage its report and exports in ``plan``."""
    rest_take = _rest_take(args, settings)
    for i, video in enumerate(args.video):
        reader = open_video_checked(video)
        take_name = _take_names(args)[i]
        log(f"take {i + 1}/{len(args.video)} {take_name}: {reader.width}x{reader.height}, "
            f"{reader.fps:.3f} fps, ~{reader.frame_count} frames")
        size = (int(reader.width), int(reader.height))
        camera = resolve_camera(args.camera, size)
        track = _landmarks_for(args, i, video, settings, tracks)
        clip = None
        if not args.no_clips:
            clip = scene_io.load_clip(os.path.abspath(video), scene)
            scene_io.write_landmark_tracks(clip, track.frames, track.points)
            scene_io.store_track_times(clip, track.times)
            if track.eyes is not None:
                scene_io.write_iris_tracks(clip, track.frames, track.eyes)
        if i == 0 and (args.match_scene or new_scene):
            n_frames = clip.frame_duration if clip is not None else len(track)
            scene_io.match_scene_to_video(scene, float(reader.fps), n_frames, size)
            if clip is not None:
                clip.frame_start = scene.frame_start
            log(f"scene set to {scene.render.fps / scene.render.fps_base:.3f} fps, "
                f"frames {scene.frame_start}-{scene.frame_end}")
        baked = []
        for k, (obj, rig, keys) in enumerate(rigs):
            name = take_name if len(rigs) == 1 else f"{take_name}_{obj.name}"
            take = TakeSource.from_arrays(track.points, track.times, track.frames, size, float(reader.fps), name)
            take.eyes = track.eyes_by_frame()      # iris centres (detected, or the file's columns)
            take.scores = track.scores             # the detector's blendshape scores (likewise)
            take.neutral_frames = _neutral_frames(args, i)
            take.rest_take = rest_take
            t0 = time.perf_counter()
            take_settings = settings
            if getattr(track, "smoothed", None) and settings.smooth_landmarks:  # no double smoothing
                take_settings = dataclasses.replace(settings, smooth_landmarks=False)
                if k == 0:
                    log(f"{take_name}: its landmark file is already smoothed ({track.smoothed}): not smoothed again")
            result = CaptureSession(rig, camera, priors[k], take_settings).run(
                take, _progress_logger(f"{take_name} → {obj.name}: solving"))
            for line in result.warnings:
                warn(line)
            if result.neutral_source is not None:
                log(f"{take_name} → {obj.name}: neutral calibration, the performer's rest from "
                    f"{result.rest_summary()}")
            if result.n_lost == result.n_frames:
                warn(f"{take_name} → {obj.name}: nothing baked (no frame solved)")
                continue
            obj = _solve_target(args, scene, obj, keys, result, take_name)
            cam_obj = None
            if args.head_pose != "none":
                # the scene's camera and render size only where the scene takes the video's settings
                cam_obj = scene_io.setup_blender_camera(scene, camera, clip,
                                                        set_scene=args.match_scene or new_scene)
            controls = None
            if args.controls:
                controls = CONTROLS_NAME if len(rigs) == 1 else f"{CONTROLS_NAME} {obj.name}"
            out = bake_result(scene, obj, keys, result, name, args.replace, "LINEAR",
                              args.head_pose.upper(), cam_obj, clip if len(rigs) == 1 else None,
                              "SCENE_FRAMES" if args.keys_on_scene_frames else "TRUE_TIME",
                              args.reduce_keys, controls)
            for line in driven_warning(obj, out["skipped_driven"]):
                warn(f"{take_name} → {line}")
            if not args.no_quality:   # named after the take (planned up front), not the Action's final name
                staged = plan.staged(paths[(i, k)]["quality"])          # …/NAME.quality.csv
                result.write_quality(staged.with_name(staged.name[: -len(".quality.csv")] + ".csv"))
            flagged = result.flagged_frames()
            if len(flagged):
                log(f"{take_name} → {obj.name}: {len(flagged)} frames flagged by the quality check "
                    f"(frames {', '.join(map(str, result.frames[flagged][:8]))}{' …' if len(flagged) > 8 else ''})")
            f = out["frames"]
            log(f"{take_name} → {obj.name}: baked {result.n_frames} frames into Action "
                f"'{out['action'].name}' (scene frames {f[0]:.2f}-{f[-1]:.2f}, "
                f"{result.n_lost} lost, mean reprojection {result.mean_reprojection_px:.2f} px, "
                f"{time.perf_counter() - t0:.1f} s)")
            baked.append(((i, k), obj, out["action"]))
        _retarget_and_export(args, scene, take_name, baked, targets, plan, paths)


def main(argv=None) -> int:
    argv = _argv(argv)
    if "--manifest" in argv:   # many takes × rigs as resumable jobs (facecap_addon/batch_manifest.py)
        from .batch_manifest import main as manifest_main

        return manifest_main(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with interrupts_as_exceptions(), print_warnings_as_lines("facecap batch: warning: "):
            return run(args)
    except (FacecapError, OSError) as exc:
        print(f"facecap batch: error: {one_line(exc)}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: the .blend's temporary file is gone
        print(f"facecap batch: {'terminated' if isinstance(exc, Terminated) else 'interrupted'}; "
              "nothing written", file=sys.stderr, flush=True)
        code = exit_code(exc)
    release_after_interrupt()       # the traceback and its frames are gone now: free them
    return code


if __name__ == "__main__":
    quiet_native_logs()            # MediaPipe/TFLite/OpenCV log lines off (MediaPipe loads lazily)
    sys.exit(main())               # under blender -b … -P this also sets Blender's exit code
