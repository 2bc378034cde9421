"""Re-run the commands behind the README's pictures and quoted figures and rewrite them in place.

    python tools/make_docs.py                  # every entry (the slow ones take minutes)
    python tools/make_docs.py demo_sheet bpy_size
    python tools/make_docs.py --list

Each entry below runs real commands (printed as ``$ …`` lines with what they print, so every
figure in the README is one a command printed) and returns the new text of its README block,
which sits between marker comments::

    <!-- make_docs:NAME -->…<!-- /make_docs:NAME -->

(a block on its own lines, or inline inside a sentence or a table cell). Pictures are written
under ``docs/``. README.md is rewritten atomically (``solver.fileio.atomic_write_text``) once all
the requested entries have run; a failed entry changes nothing. Text outside the markers is never
touched. ``tests/packaging/test_readme_commands.py`` checks that every marker has an entry here
and every entry a marker.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
SHARED = ROOT.parent / "shared" / "data"
MARKER = re.compile(r"<!-- make_docs:(?P<name>[\w-]+) -->(?P<body>.*?)<!-- /make_docs:(?P=name) -->", re.DOTALL)
OPEN = re.compile(r"<!-- (/?)make_docs:([\w-]+) -->")


# ---------------------------------------------------------------------------------- markers
class MarkerError(ValueError):
    """README markers that do not pair up, or a name with no block."""


def marker_names(text: str) -> list[str]:
    """Names of the marker blocks in ``text``, in order; unpaired or nested markers are an error.

    >>> marker_names("a <!-- make_docs:x -->1<!-- /make_docs:x --> b")
    ['x']
    """
    names, open_name = [], None
    for m in OPEN.finditer(text):
        closing, name = m.group(1) == "/", m.group(2)
        if not closing:
            if open_name is not None:
                raise MarkerError(f"marker {name!r} opens inside {open_name!r}")
            open_name = name
        else:
            if open_name != name:
                raise MarkerError(f"marker /{name} closes {open_name!r}" if open_name else
                                  f"marker /{name} closes nothing")
            names.append(name)
            open_name = None
    if open_name is not None:
        raise MarkerError(f"marker {open_name!r} is never closed")
    if len(set(names)) != len(names):
        raise MarkerError(f"a marker name is used twice: {names}")
    return names


def rewrite(text: str, blocks: dict[str, str]) -> str:
    """``text`` with the body of each named marker block replaced (a block that spans lines keeps
    its own lines: the new body is put between newlines).

    >>> rewrite("x <!-- make_docs:n -->old<!-- /make_docs:n --> y", {"n": "new"})
    'x <!-- make_docs:n -->new<!-- /make_docs:n --> y'
    """
    present = marker_names(text)
    missing = sorted(set(blocks) - set(present))
    if missing:
        raise MarkerError(f"README has no marker block for {missing}")

    def sub(m: re.Match) -> str:
        name, body = m.group("name"), m.group("body")
        if name not in blocks:
            return m.group(0)
        new = blocks[name].strip("\n")
        if body.startswith("\n"):
            new = f"\n{new}\n"
        return f"<!-- make_docs:{name} -->{new}<!-- /make_docs:{name} -->"
    return MARKER.sub(sub, text)


# ---------------------------------------------------------------------------------- running commands
@dataclass
class Context:
    """Where entries run: a scratch folder, shared intermediate files (a trained prior, …)."""

    work: Path
    python: str = sys.executable
    cache: dict = field(default_factory=dict)

    def run(self, *args, cwd: Path | None = None) -> str:
        """Run a command (``python`` → this Python) from the project root, echo it and what it
        prints, return its stdout + stderr; a failing command stops make_docs."""
        cmd = [self.python if a == "python" else str(a) for a in args]
        shown = " ".join(str(a) for a in args).replace(str(ROOT) + "/", "").replace(str(self.work), "$WORK")
        print(f"$ {shown}", flush=True)
        env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        proc = subprocess.run(cmd, cwd=cwd or ROOT, env=env, capture_output=True, text=True)
        out = proc.stdout + proc.stderr
        for line in out.splitlines():
            print(f"    {line}")
        if proc.returncode != 0:
            raise RuntimeError(f"{shown} exited with {proc.returncode}")
        return out


def _shared(*parts: str) -> Path:
    path = SHARED.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"{path}: needs ../shared/data")
    return path


def _write_jpeg(src: Path, dst: Path, max_width: int, quality: int = 85) -> None:
    import cv2

    from solver.fileio import atomic_write_bytes

    img = cv2.imread(str(src))
    if img is None:
        raise RuntimeError(f"{src}: not an image")
    if img.shape[1] > max_width:
        img = cv2.resize(img, (max_width, round(img.shape[0] * max_width / img.shape[1])),
                         interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError(f"{dst}: could not encode")
    atomic_write_bytes(dst, buf.tobytes())


def _ict_prior(ctx: Context) -> Path:
    """The ICT-FaceKit prior trained on the two Live Link Face ROM takes (as the ICT demo does)."""
    if "ict_prior" not in ctx.cache:
        rig = _shared("rigs", "ict_facekit")
        rom = sorted(_shared("captures", "livelinkface", "alexdjulin_rom").glob("*.csv"))
        out = ctx.work / "ict_prior.npz"
        ctx.run("python", "-m", "solver", "train-prior", "--rig", rig, "--landmark-vertices",
                rig / "vertex_indices.json", "--captures", *rom, "--out", out)
        ctx.cache["ict_prior"] = out
    return ctx.cache["ict_prior"]


def _solve_ict(ctx: Context, video: str, *extra: str) -> Path:
    rig = _shared("rigs", "ict_facekit")
    out = ctx.work / f"{Path(video).stem}{'_'.join([''] + [e.strip('-') for e in extra])}.csv"
    ctx.run("python", "-m", "solver", "solve", "--rig", rig, "--landmark-vertices", rig / "vertex_indices.json",
            "--video", _shared("videos", video), "--prior", _ict_prior(ctx), *extra, "--out", out)
    return out


def _weights(path: Path) -> tuple[list[str], list[list[float]]]:
    """Shape names and rows (NaN for empty cells) of a facecap weights CSV."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    skip = {"Timecode", "BlendShapeCount", "BlendshapeCount", "frame", "HeadYaw", "HeadPitch", "HeadRoll"}
    cols = [i for i, h in enumerate(head) if h not in skip]
    values = [[float(r[i]) if r[i] else float("nan") for i in cols] for r in rows[1:]]
    return [head[i] for i in cols], values


# ---------------------------------------------------------------------------------- the entries
def bpy_size(ctx: Context) -> str:
    """Installed size of the bpy module (the ``dev`` extra's biggest download)."""
    out = ctx.run("python", "-c", "import importlib.util, pathlib; p = pathlib.Path(importlib.util.find_spec('bpy')"
                  ".submodule_search_locations[0]); import bpy; print(bpy.app.version_string, "
                  "sum(f.stat().st_size for f in p.rglob('*') if f.is_file()) / 1e6)")
    version, mb = out.strip().splitlines()[-1].rsplit(" ", 1)
    return f"{float(mb):.0f} MB installed (bpy {version.split()[0]})"     # MB = 10⁶ bytes, as the zip sizes


def zip_linux_py311(ctx: Context) -> str:
    """Size of the Linux zip with Python 3.11 wheels only (the wheel cache makes it offline once filled)."""
    out_dir = ctx.work / "dist"
    cache = Path.home() / ".cache" / "facecap" / "wheel-cache"
    ctx.run("python", "tools/build_extension.py", "--out", out_dir, "--platforms", "linux-x64",
            "--python", "3.11", "--cache", cache)
    zips = sorted(out_dir.glob("facecap-*-linux_x64.zip"))
    if len(zips) != 1:
        raise RuntimeError(f"expected one Linux zip in {out_dir}, found {zips}")
    mb = zips[0].stat().st_size / 1e6
    print(f"    {zips[0].name}: {mb:.1f} MB")
    return f"{mb:.1f} MB"


def demo_sheet(ctx: Context) -> str:
    """The demo's contact sheet (docs/demo_contact_sheet.jpg) and the figures its log prints."""
    out = ctx.run("python", "-m", "sample_scenes.demo", "--out", ctx.work / "demo")
    _write_jpeg(ctx.work / "demo" / "contact_sheet.png", DOCS / "demo_contact_sheet.jpg", 1440)
    m = re.search(r"mean abs error ([\d.]+) over (\d+) frames", out)
    r = re.search(r"(\d+) frames, (\d+) lost, mean reprojection error ([\d.]+) px", out)
    text = "![demo contact sheet](docs/demo_contact_sheet.jpg)\n\n"
    if m and r:
        text += (f"(`python -m sample_scenes.demo` printed: {r.group(1)} frames, {r.group(2)} lost, mean "
                 f"reprojection error {r.group(3)} px; solved vs true weights: mean absolute error "
                 f"{m.group(1)} over {m.group(2)} frames.)")
    return text


def demo_detectors(ctx: Context) -> str:
    """The demo's 60-frame take with each landmark source: mean absolute weight error."""
    errs = {}
    for det in ("mediapipe", "dlib"):
        out = ctx.run("python", "-m", "sample_scenes.demo", "--frames", "60", "--detector", det,
                      "--out", ctx.work / f"demo60_{det}")
        m = re.search(r"mean abs error ([\d.]+) over (\d+) frames", out)
        if not m:
            raise RuntimeError("the demo printed no weight error")
        errs[det] = (float(m.group(1)), m.group(2))
    closer = "closer to" if errs["dlib"][0] < errs["mediapipe"][0] else "no closer to"
    return (f"dlib's landmarks solve {closer} the truth, mean absolute weight error {errs['dlib'][0]:.3f} vs "
            f"{errs['mediapipe'][0]:.3f} with MediaPipe over {errs['dlib'][1]} frames")


def first_frames(ctx: Context) -> str:
    """The strongest solved weights on the first frame of the two real videos (ICT-FaceKit, default
    prior; ``--end 0`` solves that frame alone, exactly as the whole take's first frame)."""
    found = []
    for video in ("single_face.mp4", "face_noface.mov"):
        names, rows = _weights(_solve_ict(ctx, video, "--end", "0"))
        first = rows[0]
        top = sorted(zip(first, names), reverse=True)[:2]
        found.append(top)
    a, b = found
    return (f"{a[0][1]} {a[0][0]:.2f}, {a[1][1]} {a[1][0]:.2f} on `single_face.mp4`; "
            f"{b[0][1]} {b[0][0]:.2f}, {b[1][1]} {b[1][0]:.2f} on `face_noface.mov`")


def quality_plot(ctx: Context) -> str:
    """single_face.mp4's quality plot (docs/single_face_quality.png) and its resting weights."""
    out_csv = _solve_ict(ctx, "single_face.mp4")
    shutil.copyfile(out_csv.with_suffix(".quality.png"), ctx.work / "q.png")
    from solver.fileio import atomic_write_bytes

    atomic_write_bytes(DOCS / "single_face_quality.png", (ctx.work / "q.png").read_bytes())
    names, rows = _weights(out_csv)
    import numpy as np

    w = np.array(rows, float)
    low = np.nanpercentile(w, 10, axis=0)          # what the weight never (or rarely) drops below
    held = [k for k in np.argsort(-low) if low[k] > 0.2]
    shown = ", ".join(f"{names[k]} {low[k]:.2f}" for k in held) or "none"
    return ("`python -m solver train-prior --rig ICT --landmark-vertices LMV --captures "
            "alexdjulin_rom/*.csv --out P.npz`, then `python -m solver solve --rig ICT --landmark-vertices LMV "
            "--video …/single_face.mp4 --prior P.npz --out single_face.csv`:\n\n"
            "![quality report of single_face.mp4](docs/single_face_quality.png)\n\n"
            f"Weights held through the whole take (their 10th percentile above 0.2): {shown}.")


ENTRIES: dict[str, Callable[[Context], str]] = {
    "bpy_size": bpy_size,
    "zip_linux_py311": zip_linux_py311,
    "demo_sheet": demo_sheet,
    "demo_detectors": demo_detectors,
    "first_frames": first_frames,
    "quality_plot": quality_plot,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help="entries to run (default: all)")
    ap.add_argument("--list", action="store_true", help="list the entries and exit")
    ap.add_argument("--work", type=Path, help="keep the commands' outputs in this folder (default: a temporary one)")
    args = ap.parse_args(argv)
    if args.list:
        for name, fn in ENTRIES.items():
            print(f"{name:18s} {(fn.__doc__ or '').strip().splitlines()[0]}")
        return 0
    unknown = [n for n in args.names if n not in ENTRIES]
    if unknown:
        ap.error(f"no entry {unknown} (see --list)")
    text = README.read_text(encoding="utf-8")
    marker_names(text)                               # malformed markers: stop before any work
    sys.path.insert(0, str(ROOT))
    from solver.fileio import atomic_write_text

    with tempfile.TemporaryDirectory(prefix="make_docs_") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        ctx = Context(work)
        blocks = {}
        for name in args.names or list(ENTRIES):
            print(f"== {name}", flush=True)
            blocks[name] = ENTRIES[name](ctx)
            print(f"-> {blocks[name]}")
    text = README.read_text(encoding="utf-8")      # again: edits made while the commands ran are kept
    new = rewrite(text, blocks)
    if new != text:
        atomic_write_text(README, new)
    changed = [n for n in blocks if rewrite(text, {n: blocks[n]}) != text]
    print(f"README.md: {len(changed)} of {len(blocks)} blocks changed"
          + (f" ({', '.join(changed)})" if changed else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
