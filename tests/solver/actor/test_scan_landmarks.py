"""Scan landmark files: menpo ljson (iBUG and menpo3d group orders), JSON lists, and units."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.errors import FacecapError
from solver.actor.scan_landmarks import IBUG_MIRROR, read_scan_landmarks, scan_units

GROUPS = [("jaw", range(0, 17)), ("right_eyebrow", range(17, 22)), ("left_eyebrow", range(22, 27)),
          ("nose", range(27, 36)), ("right_eye", range(36, 42)), ("left_eye", range(42, 48)),
          ("mouth", range(48, 68))]


def _ibug_points():
    """68 points whose groups sit on the right sides (x < 0: the subject's right)."""
    rng = np.random.default_rng(0)
    p = rng.normal(scale=0.2, size=(68, 3))
    p[0:17, 0] += np.linspace(-6, 6, 17)
    p[17:22, 0] -= 3
    p[22:27, 0] += 3
    p[36:42, 0] -= 3
    p[42:48, 0] += 3
    return p


def test_ljson_v2_in_ibug_order_is_kept(tmp_path):
    pts = _ibug_points()
    data = {"version": 2, "landmarks": {"points": pts.tolist()},
            "labels": [{"label": n, "mask": list(r)} for n, r in GROUPS]}
    (tmp_path / "a.ljson").write_text(json.dumps(data))
    assert np.array_equal(read_scan_landmarks(tmp_path / "a.ljson"), pts)


def test_ljson_v3_in_menpo3d_group_order_is_reordered(tmp_path):
    """james.ljson's layout: chin, eye, eye, brow, nose, brow, mouth."""
    pts = _ibug_points()
    order = [*range(0, 17), *range(36, 42), *range(42, 48), *range(17, 22), *range(27, 36),
             *range(22, 27), *range(48, 68)]
    sizes = [("chin", 17), ("leye", 6), ("reye", 6), ("leyebrow", 5), ("nose", 9),
             ("reyebrow", 5), ("mouth", 20)]
    labels, start = [], 0
    for name, n in sizes:
        labels.append({"label": name, "mask": list(range(start, start + n))})
        start += n
    data = {"version": 3, "groups": {"LJSON": {"landmarks": {"points": pts[order].tolist()},
                                               "labels": labels}}}
    (tmp_path / "b.ljson").write_text(json.dumps(data))
    assert np.array_equal(read_scan_landmarks(tmp_path / "b.ljson"), pts)


def test_json_lists_and_errors(tmp_path):
    pts = _ibug_points()
    (tmp_path / "p.json").write_text(json.dumps(pts.tolist()))
    assert np.allclose(read_scan_landmarks(tmp_path / "p.json"), pts)
    (tmp_path / "null.json").write_text(json.dumps([None] + pts[1:].tolist()))
    with pytest.raises(FacecapError, match="NaN"):
        read_scan_landmarks(tmp_path / "null.json")
    (tmp_path / "bad.json").write_text("[1, 2,")
    with pytest.raises(FacecapError, match="not valid JSON"):
        read_scan_landmarks(tmp_path / "bad.json")
    with pytest.raises(FacecapError, match="out of range"):
        read_scan_landmarks(list(range(60, 128)), np.zeros((100, 3)))
    with pytest.raises(FacecapError, match="not found"):
        read_scan_landmarks(tmp_path / "missing.ljson")


def test_mirror_table_is_an_involution():
    assert np.array_equal(IBUG_MIRROR[IBUG_MIRROR], np.arange(68))
    assert sorted(IBUG_MIRROR) == list(range(68))


@pytest.mark.parametrize("scale, unit", [(0.093, 0.1), (1.1, 1.0), (85.0, 100.0), (2.4, 2.54)])
def test_units_snap(scale, unit):
    assert scan_units(scale)[0] == unit


def test_units_unknown_keep_the_similarity():
    scale, sentence = scan_units(0.33)
    assert scale == 0.33 and "units unknown" in sentence
