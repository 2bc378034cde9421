"""Benchmark: retarget a 10,000-frame × 52-shape take Action onto three rigs in Blender, Actions included.

Run: ``.venv/bin/python benchmarks/bench_retarget_blender.py [--frames 10000] [--repeat 3] [--no-copy]``
(``bpy`` module, headless). The source is an Action on a 52-shape ARKit rig (keys at 30 fps in a
24 fps scene, plus the 9 Live Link head/eye channels); the targets are an ICT-FaceKit-named rig
(53 shapes, split brows and cheeks), an ARKit rig with per-shape gains/offsets and a "toon" rig
whose 30 shapes merge (max/sum), split and reshape (curves) the channels. One run = read the
source Action (``livelink_io.take_from_action``) + ``retarget_io.retarget_onto`` for the three
targets (compile the mappings, apply, write three new Actions with every channel). Prints the best
and median wall time of a run, its parts and its CPU time (on a machine shared with other jobs the
wall time is longer; the CPU time is close to the wall time of an idle machine); target < 1 s.
``--no-copy`` adds and types every F-curve's keys instead of copying the first curve
(``compat.copy_fcurve``), to show what the copy saves.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import facecap_addon  # noqa: E402
from facecap_addon import compat, keyframes, livelink_io, retarget_io, rig_io, scene_io  # noqa: E402
from solver.retarget.livelink import EYE_COLUMNS, HEAD_COLUMNS  # noqa: E402
from solver.retarget.mapping import load_mapping  # noqa: E402
from solver.names import ARKIT_NAMES  # noqa: E402
from solver.rig import Rig  # noqa: E402

TOON_RULES = {  # key: (sources, combine, gain, offset, curve)
    "Smile": ("mouthSmileLeft, mouthSmileRight", "MAX", 1.0, 0.0, "LINEAR"),
    "Frown": ("mouthFrownLeft, mouthFrownRight", "MEAN", 1.2, 0.0, "EASE"),
    "Wide": ("mouthStretchLeft, mouthStretchRight", "SUM", 0.8, 0.05, "LINEAR"),
    "Jaw": ("jawOpen", "MEAN", 1.5, 0.0, "EASE_OUT"),
    "Blink": ("eyeBlinkLeft, eyeBlinkRight", "MAX", 1.0, 0.0, "EASE_IN"),
    "Brows": ("browInnerUp, browOuterUpLeft, browOuterUpRight", "MAX", 1.0, 0.0, "LINEAR"),
}


def _mesh(names, name):
    rng = np.random.default_rng(len(names))
    rig = Rig(rng.normal(size=(50, 3)), rng.normal(size=(len(names), 50, 3)) * 0.1, list(names))
    obj = rig_io.object_from_rig(rig, name)
    scene_io.refresh_mapping(obj)
    return obj


def build(frames: int):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    facecap_addon.register()
    scene = bpy.context.scene
    scene.render.fps = 24
    src = _mesh(ARKIT_NAMES, "Source")
    rng = np.random.default_rng(0)
    w = rng.uniform(0, 1, (frames, len(ARKIT_NAMES)))
    channels = {n: rng.uniform(-0.3, 0.3, frames) for n in HEAD_COLUMNS + EYE_COLUMNS}
    at = keyframes.scene_frames(scene, np.arange(frames) / 30.0)          # 30 fps keys in a 24 fps scene
    keyframes.bake_shape_keys(src.data.shape_keys, ARKIT_NAMES, w, at, "take", channels=channels)
    ict = _mesh(load_mapping("ict").targets, "ICT")
    arkit = _mesh(ARKIT_NAMES, "ARKit")
    for k, row in enumerate(arkit.facecap.mapping):
        row.gain, row.offset = 0.8 + 0.01 * k, 0.02 * (k % 3)
    toon_names = list(TOON_RULES) + [f"{n}_{s}" for n in ("cheekSquint", "noseSneer", "eyeWide", "eyeSquint",
                                                         "mouthDimple", "mouthPress", "mouthUpperUp",
                                                         "mouthLowerDown", "browDown", "eyeLookUp",
                                                         "eyeLookDown", "eyeLookIn") for s in "LR"]
    toon = _mesh(toon_names, "Toon")
    for row in toon.facecap.mapping:
        if row.key_name in TOON_RULES:
            row.sources, row.combine, row.gain, row.offset, row.curve = TOON_RULES[row.key_name]
    return scene, src, [ict, arkit, toon]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-copy", action="store_true", help="do not copy F-curves (the pre-5.0 path)")
    args = ap.parse_args(argv)
    if args.no_copy:
        compat.COPY_FCURVE = (999, 0, 0)
    scene, src, targets = build(args.frames)
    action = src.data.shape_keys.animation_data.action
    runs, parts, cpu = [], [], []
    for r in range(args.repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        take = livelink_io.take_from_action(action, src, scene)
        t1 = time.perf_counter()
        outcomes = retarget_io.retarget_onto(take, targets, action_name=f"{{take}}_{{target}}_{r}")
        t2 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        runs.append(t2 - t0)
        parts.append((t1 - t0, t2 - t1))
    keys = sum(len(o.keyed) + len(take.channels) for o in outcomes) * args.frames
    best = int(np.argmin(runs))
    copy = "off" if args.no_copy else "on" if compat.COPY_FCURVE <= compat.running_version() else "unavailable"
    print(f"bench_retarget_blender: Blender {bpy.app.version_string}, {args.frames} frames x "
          f"{len(take.names)} shapes (+{len(take.channels)} head/eye channels) onto "
          f"{len(targets)} rigs ({', '.join(f'{o.obj.name} {len(o.keyed)}' for o in outcomes)} keyed shapes), "
          f"{keys} keys written, F-curve copy {copy}")
    print(f"  best run {runs[best]:.3f} s (read source Action {parts[best][0]:.3f} s, retarget + write "
          f"3 Actions {parts[best][1]:.3f} s), median {statistics.median(runs):.3f} s over {len(runs)} runs; "
          f"CPU time best {min(cpu):.3f} s, median {statistics.median(cpu):.3f} s")
    print(f"  target < 1 s: wall {'PASS' if runs[best] < 1.0 else 'FAIL'}, CPU {'PASS' if min(cpu) < 1.0 else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
