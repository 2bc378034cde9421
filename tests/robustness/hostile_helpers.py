"""A small, complete solve case on disk, and helpers to check that bad input ends cleanly: one
line on stderr, exit 2, every file as it was, no temporary file left behind. Shared by
``test_hostile_inputs.py`` (the regression corpus) and ``test_fuzz_inputs.py`` (Hypothesis)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np

from solver.landmarks.io import LandmarkTrack, write_landmarks_csv
from solver.retarget.livelink import write_weights_csv
from solver.tracking.pose import project
from solver.rig import Rig

NAMES = ["jawOpen", "mouthSmileLeft", "mouthSmileRight", "browInnerUp", "eyeBlinkLeft", "mouthClose"]
K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
FRONTAL = np.diag([1.0, -1.0, -1.0])
T = 30
FPS = 30.0
JAW = 0.05  # the take's jawOpen, constant: a solve that goes astray shows at once
NOT_UTF8 = b"\xff\xfe{\"fx\": 8\xe900}\x81\n"


def make_rig(seed: int = 7) -> Rig:
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, size=(200, 2))
    neutral = np.c_[7 * u[:, 0], 9 * u[:, 1], 3 * np.cos(1.5 * u[:, 0]) * np.cos(u[:, 1])]
    deltas = rng.normal(0, 0.5, (len(NAMES), 200, 3))
    return Rig(neutral, deltas, NAMES, np.arange(68) * 2 + 10)


def take_points(rig: Rig, n: int = T, noise: float = 0.5, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(weights (n, N), landmarks (n, 68, 2)) of a gently moving head, 640x480, f = 800 px."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    W = np.clip(0.4 + 0.35 * np.sin(t[:, None] * 4 + np.arange(len(NAMES))), 0, 1)
    W[:, 0] = JAW
    pts = np.empty((n, 68, 2))
    for k in range(n):
        rvec = cv2.Rodrigues(FRONTAL @ cv2.Rodrigues(np.array([0.05 * np.cos(k / 7), 0.15 * np.sin(k / 6), 0.02]))[0])[0]
        pts[k] = project(rig.shape(W[k])[rig.landmark_vertices], rvec.ravel(), np.array([0.5, -0.3, 55.0]), K)
    return W, pts + rng.normal(0, noise, pts.shape)


def make_case(d: Path) -> Path:
    """rig.npz, lmv.json, cam.json, lm.csv (30 frames, 640x480), train.csv (a capture in the rig's
    names), prior.npz in ``d``."""
    from solver.prior.kde import KDEPrior

    d.mkdir(parents=True, exist_ok=True)
    rig = make_rig()
    rig.save(d / "rig.npz")
    (d / "lmv.json").write_text(json.dumps(rig.landmark_vertices.tolist()))
    (d / "cam.json").write_text(json.dumps(dict(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)))
    _, pts = take_points(rig)
    write_landmarks_csv(d / "lm.csv", LandmarkTrack(np.arange(T), np.arange(T) / FPS, pts, 640, 480))
    train = np.clip(np.random.default_rng(1).beta(0.6, 2.0, (300, len(NAMES))), 0, 1)
    write_weights_csv(d / "train.csv", NAMES, train, np.arange(300) / FPS)
    KDEPrior().fit(train, NAMES).save(d / "prior.npz")
    return d


def solve_argv(d: Path, out: str = "w.csv", **replace) -> list[str]:
    """``solve`` on the case with a ridge prior; keyword arguments replace a flag's value
    (``landmarks=…``) or, with None, drop it."""
    flags = {"rig": d / "rig.npz", "landmark-vertices": d / "lmv.json", "landmarks": d / "lm.csv",
             "camera": d / "cam.json", "out": d / out}
    for k, v in replace.items():
        flags[k.replace("_", "-")] = v
    argv = ["solve", "--prior-method", "ridge", "--quiet", "--no-quality"]   # readers under test, not the report
    for k, v in flags.items():
        if v is not None:
            argv += [f"--{k}", str(v)]
    return argv


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: sha1} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_one_line_error(code: int, err: str, *fragments: str, prefix: str = "error: ") -> str:
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("warning: ")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(prefix), err
    assert "Traceback" not in err, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def assert_untouched(folder: Path, before: dict[str, str], new_ok: tuple[str, ...] = ()) -> None:
    """Every file as in ``before``; no new file except ``new_ok``; no temporary file."""
    after = snapshot(folder)
    for name, digest in before.items():
        assert after.get(name) == digest, f"{name} changed or vanished"
    extra = set(after) - set(before) - set(new_ok)
    assert not extra, f"new files: {sorted(extra)}"


def write_track(path, pts, size=(640, 480), frames=None, times=None):
    """A solver landmark CSV of ``pts`` (T, 68, 2) at 30 fps; ``size`` None: no size line."""
    n = len(pts)
    frames = np.arange(n) if frames is None else frames
    times = np.arange(n) / 30.0 if times is None else times
    write_landmarks_csv(path, LandmarkTrack(frames, times, pts, *(size or (None, None))))
    return path


def write_flat_video(path: Path, n_frames: int, size: tuple[int, int] = (160, 120)) -> Path:
    """A 30 fps mp4 of ``n_frames`` flat grey ``size`` (w, h) frames: no face in it, decodes anywhere."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
    for _ in range(n_frames):
        writer.write(np.full((size[1], size[0], 3), 90, np.uint8))
    writer.release()
    return path
