"""Shared helpers for the job-manifest tests (no tests here): tiny synthetic takes on two tiny rigs
and a manifest listing them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.addon.test_addon_helpers import H, W, make_landmarks, make_rig


def make_takes(folder, n_takes: int = 3, n_frames: int = 6, corrupt: tuple[int, ...] = (),
               outputs=("weights", "llf", "quality")) -> Path:
    """``folder/jobs.json``: ``n_takes`` landmark CSVs × 2 rigs (``rigA``, ``rigB`` .npz); the takes
    in ``corrupt`` are damaged files (not a landmark CSV). Called again on the same folder it rewrites
the takes with the same bytes (and repairs those no longer in ``corrupt``). Returns the manifest's path."""
    from solver.landmarks.io import LandmarkTrack, write_landmarks_csv

    folder = Path(folder)
    (folder / "rigs").mkdir(parents=True, exist_ok=True)
    (folder / "takes").mkdir(exist_ok=True)
    rig = make_rig(seed=0)
    for k, name in enumerate(("rigA", "rigB")):
        if not (folder / "rigs" / f"{name}.npz").exists():   # an .npz holds its write time: keep it
            make_rig(seed=k).save(folder / "rigs" / f"{name}.npz")
    (folder / "rigs" / "lmv.json").write_text(json.dumps(list(range(68))))
    takes = []
    for i in range(n_takes):
        path = folder / "takes" / f"t{i:02d}.csv"
        if i in corrupt:
            path.write_bytes(b"frame,time,x0\n1,garbage,\x01\x02\n")
        else:
            _, pts, _ = make_landmarks(rig, n_frames, seed=i + 1)
            pts[2] = np.nan   # a lost frame in every take
            write_landmarks_csv(path, LandmarkTrack(np.arange(n_frames), np.arange(n_frames) / 30.0, pts, W, H))
        takes.append({"landmarks": f"takes/{path.name}"})
    rigs = [{"name": n, "rig": f"rigs/{n}.npz", "landmark_vertices": "rigs/lmv.json"} for n in ("rigA", "rigB")]
    manifest = {"output_dir": "out", "defaults": {"rigs": rigs, "prior": "ridge", "outputs": list(outputs),
                                                  "options": {"jaw_mode": "fixed"}},
                "takes": takes}
    path = folder / "jobs.json"
    path.write_text(json.dumps(manifest, indent=1))
    return path
