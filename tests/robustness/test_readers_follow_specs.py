"""Readers follow their formats' specs and refuse what they cannot tell (issue 18): OBJ relative
face indices count the vertices read so far, ``v`` lines may carry a colour on some vertices only,
non-finite coordinates are refused with their line; an OpenFace CSV is never re-timed because one
timestamp is missing; a Live Link CSV with a column twice is refused; the rig cache keys on the
files' bytes, not on their sizes and times."""

from __future__ import annotations

import os

import numpy as np
import pytest

from solver.errors import InputFileError
from solver.landmarks.io import LandmarkTrack, read_landmarks, write_openface_csv
from solver.retarget.livelink import read_livelink_csv
from solver.rig import load_rig, read_obj

SQUARE = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


def _obj(path, text):
    path.write_text(text)
    return path


# ------------------------------------------------------------------ OBJ
def test_negative_face_indices_count_the_vertices_read_so_far(tmp_path):
    # Two quads, each written as "4 vertices then f -4 -3 -2 -1" (as exporters that stream groups
    # do): relative to the vertices above each face, not to the file's 8.
    lines = []
    for dz in (0.0, 5.0):
        lines += [f"v {x} {y} {z + dz}" for x, y, z in SQUARE]
        lines.append("f -4 -3 -2 -1")
    verts, (fi, fo) = read_obj(_obj(tmp_path / "a.obj", "\n".join(lines) + "\n"))
    assert fo.tolist() == [0, 4, 8]
    assert fi.tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
    assert verts.shape == (8, 3)


def test_relative_index_before_its_vertex_is_refused_with_the_line(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 1 1 0\n"
    with pytest.raises(InputFileError, match=r"line 3: face corner -3"):
        read_obj(_obj(tmp_path / "a.obj", text))


def test_vertex_colours_on_some_vertices_only_keep_the_coordinates(tmp_path):
    text = ("v 0 0 0\nv 1 0 0 0.5 0.25 1.0\nv 1 1 0\nv 0 1 0 1 1 1\nv 2 2 2 1.0\n"
            "f 1 2 3\nf 1 3 4 5\n")
    verts, (fi, fo) = read_obj(_obj(tmp_path / "a.obj", text))
    np.testing.assert_array_equal(verts, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 2, 2]])
    assert fo.tolist() == [0, 3, 7]


@pytest.mark.parametrize("bad", ["inf", "nan", "-inf", "1e999"])
def test_non_finite_vertex_is_refused_with_its_line(tmp_path, bad):
    text = f"# scan\nv 0 0 0\nv 1 {bad} 0\nv 1 1 0\nf 1 2 3\n"
    with pytest.raises(InputFileError, match=r"line 3: a vertex coordinate is not finite"):
        read_obj(_obj(tmp_path / "a.obj", text))


@pytest.mark.parametrize("line, what", [("v 1 2", "found 2 values"), ("v 1 2 3 4 5", "found 5 values"),
                                        ("v 1 x 3", "not a number"), ("v 1 2 3 0.5 red 1", "not a number")])
def test_malformed_vertex_line_is_named(tmp_path, line, what):
    with pytest.raises(InputFileError, match=f"line 2: .*{what}"):
        read_obj(_obj(tmp_path / "a.obj", f"v 0 0 0\n{line}\nv 1 1 1\n"))


def test_scan_with_inf_is_refused_by_the_scan_reader(tmp_path):
    from solver.actor.scan import read_scan

    with pytest.raises(InputFileError, match="line 2"):
        read_scan(str(_obj(tmp_path / "s.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n")))


# ------------------------------------------------------------------ rig cache
def test_rig_cache_keys_on_content_not_size_and_mtime(tmp_path, monkeypatch):
    """Two equal-size expression files swapped, sizes and mtimes restored (as archive extraction
    leaves them): the rig loads the new shapes, not the cached old ones."""
    monkeypatch.setenv("FACECAP_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "rig"
    (folder / "expressions").mkdir(parents=True)
    faces = "f 1 2 3\nf 1 3 4\n"

    def write(path, dz):
        path.write_text("".join(f"v {x:.3f} {y:.3f} {z + dz:.3f}\n" for x, y, z in SQUARE) + faces)

    write(folder / "neutral.obj", 0.0)
    a, b = folder / "expressions" / "a.obj", folder / "expressions" / "b.obj"
    write(a, 1.0)
    write(b, 2.0)
    stamp = (1_700_000_000, 1_700_000_000)
    for p in (a, b):
        os.utime(p, stamp)
    first = load_rig(folder)
    assert first.names == ["a", "b"] and np.allclose(first.deltas[:, :, 2], [[1.0], [2.0]])
    ta, tb = a.read_bytes(), b.read_bytes()
    assert len(ta) == len(tb)
    a.write_bytes(tb)
    b.write_bytes(ta)
    for p in (a, b):
        os.utime(p, stamp)
    again = load_rig(folder)
    np.testing.assert_allclose(again.deltas[:, :, 2], [[2.0] * 4, [1.0] * 4])


# ------------------------------------------------------------------ OpenFace
def _openface(path, n=5, times=None):
    pts = np.random.default_rng(0).uniform(100, 300, (n, 68, 2))
    track = LandmarkTrack(np.arange(n), np.arange(n) / 25.0 if times is None else times, pts)
    write_openface_csv(path, track)
    return path


@pytest.mark.parametrize("cell", ["nan", "", "inf"])
def test_openface_missing_timestamp_is_refused_not_retimed(tmp_path, cell):
    path = _openface(tmp_path / "of.csv")
    lines = path.read_text().splitlines()
    header = [h.strip() for h in lines[0].split(",")]
    t = header.index("timestamp")
    row = lines[3].split(",")
    row[t] = cell
    lines[3] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"line 4: .*timestamp"):
        read_landmarks(path)


def test_openface_keeps_its_own_clock(tmp_path):
    track = read_landmarks(_openface(tmp_path / "of.csv"))
    np.testing.assert_allclose(np.diff(track.times), 1 / 25.0)


def test_openface_duplicated_column_is_refused(tmp_path):
    path = _openface(tmp_path / "of.csv")
    lines = path.read_text().splitlines()
    lines = [ln + "," + ln.split(",")[-1] for ln in lines]   # the last column once more
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match="more than once"):
        read_landmarks(path)


# ------------------------------------------------------------------ Live Link
@pytest.mark.parametrize("twice", ["JawOpen", "jawopen"])
def test_livelink_duplicated_column_is_refused(tmp_path, twice):
    path = tmp_path / "take.csv"
    path.write_text("Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft," + twice + "\n"
                    "00:00:00:00.000,3,0.1,0.2,0.9\n00:00:00:01.000,3,0.1,0.2,0.9\n")
    with pytest.raises(InputFileError, match="appears 2 times"):
        read_livelink_csv(path)
