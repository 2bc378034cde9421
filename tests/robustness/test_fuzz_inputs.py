"""Fuzzing every reader and the CLI entry points with Hypothesis: random bytes, valid-looking CSV /
JSON / .npz with wrong shapes and extreme numbers. Each input must end in a
:class:`~solver.errors.FacecapError` (CLI: one line on stderr, exit 2) or be read fine — never
another exception — and no existing file may change.

Deterministic and bounded for CI (``derandomize``, no example database, a few dozen examples per
target, ``deadline=None``): about 25 s of CPU. ``-m fuzz`` runs just these;
``FACECAP_FUZZ_SCALE=20`` multiplies the examples for a deep local run.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.robustness.hostile_helpers import (assert_one_line_error, assert_untouched, make_case, snapshot, solve_argv,
                                              write_flat_video)
from solver.errors import FacecapError
from solver.landmarks.io import SOLVER_COLUMNS

pytestmark = pytest.mark.fuzz


#: Multiplies every target's example count: ``FACECAP_FUZZ_SCALE=20`` for a deep local run.
SCALE = float(os.environ.get("FACECAP_FUZZ_SCALE", "1"))


def fuzz(n: int):
    return settings(derandomize=True, database=None, max_examples=max(1, int(n * SCALE)), deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large, HealthCheck.filter_too_much])


# ----------------------------------------------------------------------------- strategies
EXTREME = st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 1e-308, 5e-324, 1e308, -1e308, 1e9, 1e300, 3.4e38,
                           float("nan"), float("inf"), float("-inf"), 2**63, -2**63, 2**64, 10**30])
NUMBER = st.one_of(EXTREME, st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**70, 2**70),
                   st.floats(-1000, 1000))
CELL = st.one_of(NUMBER.map(repr), NUMBER.map(str), st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "NaN",
                                                                    "0x10", "1_000", "١٢", "\u00a0", "\"", "#"]),
                 st.text(max_size=6))
JSON_SCALAR = st.one_of(st.none(), st.booleans(), NUMBER, st.text(max_size=5))
JSON_VALUE = st.recursive(JSON_SCALAR, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                          max_leaves=12)


def json_text(value) -> str:
    return json.dumps(value, allow_nan=True)


@st.composite
def csv_text(draw, headers, n_rows=4, width=None):
    header = draw(headers)
    lines = [",".join(header)]
    for _ in range(draw(st.integers(0, n_rows))):
        n = len(header) + draw(st.sampled_from([0, 0, 0, -1, 1, -len(header) + 1]))
        lines.append(",".join(draw(st.lists(CELL, min_size=max(n, 0), max_size=max(n, 0)))))
    if width is not None and draw(st.booleans()):
        lines.insert(0, f"# width={draw(st.sampled_from(['640', '0', '-3', '99999999', 'x', '1e3']))} "
                        f"height={draw(st.sampled_from(['480', '0', '7', '']))}")
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n\n"]))


def _mutated(columns):
    return st.lists(st.sampled_from(columns), min_size=1, max_size=len(columns)).map(list) | st.just(list(columns))


LANDMARK_CSV = csv_text(st.one_of(st.just(SOLVER_COLUMNS), _mutated(SOLVER_COLUMNS[:8]),
                                  st.just(["frame", "face_id", "timestamp", "success"]
                                          + [f"x_{i}" for i in range(68)] + [f"y_{i}" for i in range(68)])),
                        width=True)
LANDMARK_JSON = st.one_of(
    st.lists(st.lists(NUMBER, min_size=0, max_size=3), min_size=66, max_size=69),
    st.fixed_dictionaries({"width": JSON_SCALAR, "height": JSON_SCALAR,
                           "frames": st.lists(st.fixed_dictionaries({
                               "frame": JSON_SCALAR, "time": JSON_SCALAR,
                               "points": st.one_of(st.none(), st.lists(st.lists(NUMBER, min_size=2, max_size=2),
                                                                       min_size=67, max_size=68))}), max_size=3)}),
    JSON_VALUE).map(json_text)
CAMERA_JSON = st.one_of(
    st.fixed_dictionaries({k: NUMBER for k in ("fx", "fy", "cx", "cy", "width", "height")},
                          optional={"dist": st.lists(NUMBER, max_size=15)}),
    st.dictionaries(st.sampled_from(["fx", "fy", "cx", "cy", "width", "height", "dist"]), JSON_VALUE),
    JSON_VALUE).map(json_text)
LMV_JSON = st.one_of(st.lists(st.one_of(st.integers(-5, 250), NUMBER, st.booleans()), min_size=66, max_size=70),
                     st.fixed_dictionaries({"idx_to_landmark_verts": st.lists(st.integers(-2, 300), min_size=67,
                                                                              max_size=68),
                                            "idx_to_fitting_verts": JSON_VALUE}),
                     JSON_VALUE).map(json_text)
TIMECODE = st.one_of(st.sampled_from(["00:00:00:00.000", "13:13:04:31.652", "23:59:59:59.999", "99:99:99:99",
                                      "1:2:3:4", ""]), CELL)
LIVELINK_CSV = csv_text(st.lists(st.sampled_from(["Timecode", "BlendShapeCount", "jawOpen", "EyeBlinkLeft",
                                                  "mouthClose", "HeadYaw", "LeftEyePitch", "frame", "foo"]),
                                 min_size=1, max_size=7, unique=True))
MARKER_CSV = csv_text(st.lists(st.sampled_from(["frame", "time_s", "a_x", "a_y", "a_z", "b_x", "b_y", "b_z", "c_x"]),
                               min_size=1, max_size=8, unique=True))
MARKER_MAP = st.one_of(st.dictionaries(st.text(max_size=4), JSON_SCALAR, max_size=4), JSON_VALUE).map(json_text)
OBJ_TEXT = st.lists(st.one_of(st.builds(lambda a, b, c: f"v {a} {b} {c}", CELL, CELL, CELL),
                              st.builds(lambda a, b, c: f"f {a} {b} {c}", CELL, CELL, CELL),
                              st.text(max_size=10)), max_size=8).map("\n".join)


@st.composite
def npz_bytes(draw, names):
    """A real zip of .npy members under the names a loader looks for, with random small arrays."""
    buf = io.BytesIO()
    arrays = {}
    for name in draw(st.lists(st.sampled_from(names), unique=True, max_size=len(names))):
        kind = draw(st.sampled_from(["f8", "f4", "i8", "U3", "b1", "c16"]))
        shape = draw(st.sampled_from([(), (0,), (3,), (68,), (68, 2), (2, 3), (1, 200, 3), (6, 200, 3), (200, 3)]))
        if kind == "U3":
            arr = np.full(shape, draw(st.sampled_from(["jaw", "up", "facecap-rig-1"]))[:3])
        else:
            fill = draw(NUMBER.filter(lambda v: not isinstance(v, int) or abs(v) < 2**62))
            with np.errstate(all="ignore"):
                arr = np.full(shape, fill).astype(kind)
        arrays[name] = arr
    np.savez(buf, **arrays)
    return buf.getvalue()


@st.composite
def damaged(draw, valid: bytes):
    """``valid`` truncated, with bytes flipped, or both."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(0, 4))):
        k = draw(st.integers(0, len(data) - 1))
        data[k] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return bytes(data)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = make_case(tmp_path_factory.mktemp("fuzz"))
    from solver.landmarks.aam import AAM

    rng = np.random.default_rng(0)
    base = np.c_[np.cos(np.linspace(0, 6, 68)) * 30 + 80, np.sin(np.linspace(0, 6, 68)) * 36 + 60]
    images = [rng.integers(0, 255, (120, 160, 3), dtype=np.uint8) for _ in range(3)]
    AAM().fit(images, np.stack([base + rng.normal(0, 1, base.shape) for _ in images])).save(d / "aam.npz")
    return d


def check_reader(read, path: Path, data: bytes | str) -> None:
    path.write_bytes(data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data)
    before = path.read_bytes()
    try:
        read(path)
    except FacecapError:
        pass
    assert path.read_bytes() == before


def _readers(case):
    from solver.landmarks.aam import AAM
    from solver.geometry.camera import load_camera
    from solver.prior.kde import KDEPrior
    from solver.landmarks.io import read_landmarks
    from solver.retarget.livelink import read_livelink_csv
    from solver.retarget.mapping import load_mapping
    from solver.prior.markers import load_marker_map, read_markers_csv
    from solver.rig import Rig, load_landmark_vertices, load_rig, read_obj
    from solver.landmarks.video import open_video, read_image

    return {
        "landmarks.csv": read_landmarks, "landmarks.json": read_landmarks, "landmarks.pts": read_landmarks,
        "camera.json": load_camera, "lmv.json": lambda p: load_rig(case / "rig.npz", p),
        "lmv_plain.json": lambda p: load_landmark_vertices(p, 200), "capture.csv": read_livelink_csv,
        "markers.csv": read_markers_csv, "map.json": lambda p: load_marker_map(p, 200),
        "mapping.json": load_mapping, "rig.npz": Rig.load, "prior.npz": KDEPrior.load, "aam.npz": AAM.load,
        "mesh.obj": read_obj, "image.png": read_image, "video.mp4": lambda p: list(open_video(p).frames(limit=2)),
    }


# ----------------------------------------------------------------------------- readers: random bytes
@pytest.mark.parametrize("name", ["landmarks.csv", "landmarks.json", "landmarks.pts", "camera.json", "lmv.json",
                                  "capture.csv", "markers.csv", "map.json", "mapping.json", "rig.npz", "prior.npz",
                                  "aam.npz", "mesh.obj", "image.png", "video.mp4"])
@fuzz(25)
@given(data=st.one_of(st.binary(max_size=600), st.text(max_size=300)))
def test_reader_random_bytes(case, tmp_path_factory, name, data):
    work = tmp_path_factory.getbasetemp() / "fuzz_bytes"
    work.mkdir(exist_ok=True)
    check_reader(_readers(case)[name], work / name, data)


def test_c3d_random_bytes(tmp_path):
    pytest.importorskip("c3d")
    from solver.prior.markers import read_c3d

    @fuzz(40)
    @given(data=st.binary(max_size=2000))
    def inner(data):
        check_reader(read_c3d, tmp_path / "m.c3d", b"\x02\x50" + data)
    inner()


# ----------------------------------------------------------------------------- readers: valid-looking text
@pytest.mark.parametrize("name, strategy", [
    ("landmarks.csv", LANDMARK_CSV), ("landmarks.json", LANDMARK_JSON), ("camera.json", CAMERA_JSON),
    ("lmv.json", LMV_JSON), ("lmv_plain.json", LMV_JSON), ("capture.csv", LIVELINK_CSV),
    ("markers.csv", MARKER_CSV), ("map.json", MARKER_MAP), ("mapping.json", JSON_VALUE.map(json_text)),
    ("mesh.obj", OBJ_TEXT),
])
@fuzz(40)
@given(data=st.data())
def test_reader_structured_text(case, tmp_path_factory, name, strategy, data):
    work = tmp_path_factory.getbasetemp() / "fuzz_text"
    work.mkdir(exist_ok=True)
    check_reader(_readers(case)[name], work / name, data.draw(strategy))


# ----------------------------------------------------------------------------- readers: .npz
NPZ_KEYS = {
    "rig.npz": ["format", "neutral", "deltas", "names", "regions", "face_indices", "face_offsets",
                "landmark_vertices", "region_face"],
    "prior.npz": ["format", "shape_names", "regions", "mean", "cov", "rest", "n_frames", "kernel",
                  "log_density_median", "params", "upper_index", "upper_means", "upper_chol", "upper_counts",
                  "upper_h"],
    "aam.npz": ["format", "n_shape", "n_shape_is_int", "n_appearance", "n_appearance_is_int", "ref_iod", "scales",
                "n_iter", "shape_prior", "max_shape_sd", "blur", "mean_shape", "shape_basis", "shape_sd",
                "triangles", "n_train", "appearance_mean_0", "appearance_basis_0"],
}


@pytest.mark.parametrize("name", list(NPZ_KEYS))
@fuzz(40)
@given(data=st.data())
def test_npz_wrong_arrays_and_damaged_files(case, tmp_path_factory, name, data):
    work = tmp_path_factory.getbasetemp() / "fuzz_npz"
    work.mkdir(exist_ok=True)
    valid = (case / name).read_bytes()
    blob = data.draw(st.one_of(npz_bytes(NPZ_KEYS[name]), damaged(valid), _replace_member(valid)))
    check_reader(_readers(case)[name], work / name, blob)


@st.composite
def _replace_member(draw, valid: bytes):
    """The real file with one member dropped or its array replaced by a wrong one (shape, dtype,
    non-finite or huge values)."""
    src = zipfile.ZipFile(io.BytesIO(valid))
    members = src.namelist()
    victim = draw(st.sampled_from(members))
    how = draw(st.sampled_from(["nan", "shape", "dtype", "huge", "empty", "drop"]))
    arr = np.load(io.BytesIO(src.read(victim)), allow_pickle=False)
    with np.errstate(all="ignore"):
        if how == "nan" and arr.dtype.kind == "f" and arr.size:
            arr = arr.copy()
            arr.flat[draw(st.integers(0, arr.size - 1))] = draw(EXTREME)
        elif how == "shape":
            arr = arr.reshape(-1)[: max(arr.size - 1, 0)]
        elif how == "dtype":
            arr = arr.astype("U8") if arr.dtype.kind != "U" else np.zeros(3)
        elif how == "huge" and arr.dtype.kind in "fi":
            arr = arr * 1e30 if arr.dtype.kind == "f" else np.full(arr.shape, 2**40)
        elif how == "empty":
            arr = arr.reshape(-1)[:0]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as dst:
        for m in members:
            if m != victim:
                dst.writestr(m, src.read(m))
            elif how != "drop":
                buf = io.BytesIO()
                np.save(buf, arr)
                dst.writestr(victim, buf.getvalue())
    return out.getvalue()


# ----------------------------------------------------------------------------- the CLI
def cli_case(case, tmp_path_factory, sub: str) -> Path:
    d = tmp_path_factory.getbasetemp() / f"fuzz_cli_{sub}"
    if not d.exists():
        shutil.copytree(case, d)
    return d


def check_cli(d: Path, argv, fuzz_file: Path, content, out: str, capsys) -> None:
    from solver.cli import main

    fuzz_file.write_bytes(content.encode("utf-8", "surrogatepass") if isinstance(content, str) else content)
    (d / out).unlink(missing_ok=True)
    before = snapshot(d)
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    if code == 0:
        assert_untouched(d, before, new_ok=(out,))
    else:
        assert_one_line_error(code, err)
        assert_untouched(d, before)


@pytest.mark.parametrize("flag, suffix, strategy", [
    ("landmarks", ".csv", LANDMARK_CSV), ("landmarks", ".json", LANDMARK_JSON), ("camera", ".json", CAMERA_JSON),
    ("landmark-vertices", ".json", LMV_JSON),
])
@fuzz(30)
@given(data=st.data())
def test_cli_solve(case, tmp_path_factory, capsys, flag, suffix, strategy, data):
    d = cli_case(case, tmp_path_factory, "solve")
    bad = d / f"fuzz_{flag}{suffix}"
    check_cli(d, solve_argv(d, **{flag: bad}), bad, data.draw(strategy), "w.csv", capsys)


@pytest.mark.parametrize("name", ["rig.npz", "prior.npz"])
@fuzz(25)
@given(data=st.data())
def test_cli_solve_npz(case, tmp_path_factory, capsys, name, data):
    d = cli_case(case, tmp_path_factory, "solve_npz")
    bad = d / f"fuzz_{name}"
    blob = data.draw(st.one_of(npz_bytes(NPZ_KEYS[name]), damaged((case / name).read_bytes()),
                               _replace_member((case / name).read_bytes())))
    argv = solve_argv(d, **{name[:-4]: bad})
    if name == "prior.npz":
        argv = [a for a in argv if a not in ("--prior-method", "ridge")]
    check_cli(d, argv, bad, blob, "w.csv", capsys)


@fuzz(30)
@given(content=st.one_of(LIVELINK_CSV, st.binary(max_size=300)))
def test_cli_train_prior(case, tmp_path_factory, capsys, content):
    d = cli_case(case, tmp_path_factory, "prior")
    argv = ["train-prior", "--rig", d / "rig.npz", "--captures", d / "fuzz.csv", "--out", d / "p.npz"]
    check_cli(d, argv, d / "fuzz.csv", content, "p.npz", capsys)


@fuzz(30)
@given(content=st.one_of(LANDMARK_CSV, st.binary(max_size=300)))
def test_cli_train_aam_landmarks(case, tmp_path_factory, capsys, content):
    d = cli_case(case, tmp_path_factory, "aam")
    video = d / "v.mp4"
    if not video.exists():
        write_flat_video(video, 6)
    argv = ["train-aam", "--video", video, "--landmarks", d / "fuzz.csv", "--n-frames", "3", "--out", d / "m.npz"]
    check_cli(d, argv, d / "fuzz.csv", content, "m.npz", capsys)


@pytest.mark.parametrize("command", ["retarget", "calibrate", "landmarks"])
@fuzz(15)
@given(content=st.one_of(LIVELINK_CSV, st.binary(max_size=400)))
def test_cli_other_commands(case, tmp_path_factory, capsys, command, content):
    d = cli_case(case, tmp_path_factory, command)
    argv = {"retarget": ["retarget", "--weights", d / "fuzz.bin", "--mapping", "ict", "--out", d / "o.csv"],
            "calibrate": ["calibrate", "--video", d / "fuzz.bin", "--out", d / "o.csv"],
            "landmarks": ["landmarks", "--video", d / "fuzz.bin", "--no-cnn", "--out", d / "o.csv"]}[command]
    check_cli(d, argv, d / "fuzz.bin", content, "o.csv", capsys)


def test_fuzz_leaves_no_temporary_files(tmp_path_factory):
    """Runs last in this module: no ``.tmp`` file anywhere in the fuzz folders."""
    base = tmp_path_factory.getbasetemp()
    stray = [p for p in base.glob("fuzz*/**/*") if ".tmp" in p.name or p.name.startswith(".facecap-probe")]
    assert not stray, stray
    assert os.path.isdir(base)
