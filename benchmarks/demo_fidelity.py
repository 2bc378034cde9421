"""The demo against its known truth: bias where a shape is truly 0, peak ratio and lag per shape.

    .venv/bin/python -m sample_scenes.demo --out OUT          # writes OUT/demo.blend + the true weights
    .venv/bin/python benchmarks/demo_fidelity.py OUT          # needs the bpy module

Reads the baked Action of ``OUT/demo.blend`` (evaluated on each frame) and
``OUT/astronaut_take_true_weights.csv``. Per reported shape: the mean solved weight over the frames
where its true weight is 0 (bias at rest), and the solved peak within ±6 frames of the true peak
(ratio, lag in frames). "mean abs error" is the demo's own figure.
"""
import sys
import csv

import numpy as np
import bpy

SHAPES = ("eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "mouthSmileRight", "jawOpen", "browInnerUp",
          "browOuterUpLeft", "browDownLeft")


def fcurves(action):
    try:
        return list(action.fcurves)
    except AttributeError:   # Blender 5 layered Actions
        return [fc for layer in action.layers for strip in layer.strips for bag in strip.channelbags
                for fc in bag.fcurves]


def main(out: str) -> int:
    bpy.ops.wm.open_mainfile(filepath=f"{out}/demo.blend")
    rows = list(csv.reader(open(f"{out}/astronaut_take_true_weights.csv")))
    names = rows[0][2:]
    W = np.array([[float(x) for x in r[2:]] for r in rows[1:]])
    S = np.full_like(W, np.nan)
    for fc in fcurves(bpy.data.actions["astronaut_take"]):
        if fc.data_path.startswith('key_blocks["') and fc.data_path.split('"')[1] in names:
            j = names.index(fc.data_path.split('"')[1])
            S[:, j] = [fc.evaluate(k + 1) for k in range(len(W))]
    print(f"{'shape':16s} {'bias at 0':>9s} {'true peak':>9s} {'solved':>7s} {'ratio':>6s} {'lag':>4s}")
    for n in SHAPES:
        j = names.index(n)
        t, s = W[:, j], S[:, j]
        pk = int(np.argmax(t))
        win = slice(max(pk - 6, 0), pk + 7)
        sp = int(np.nanargmax(s[win])) + win.start
        print(f"{n:16s} {np.nanmean(s[t == 0]):9.2f} {t.max():9.2f} {np.nanmax(s[win]):7.2f} "
              f"{np.nanmax(s[win]) / t.max():6.2f} {sp - pk:+4d}")
    keyed = np.isfinite(S).all(axis=0)     # the rig's shape keys (the CSV also has head-pose columns)
    print(f"mean abs error {np.mean(np.abs(S - W)[:, keyed]):.3f} over {len(W)} frames × {int(keyed.sum())} shapes")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[-1]))
