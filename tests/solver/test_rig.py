import json

import numpy as np
import pytest

from solver.errors import InputFileError
from solver.names import default_region, map_shape_names, shape_key
from solver.rig import Rig, load_landmark_vertices, load_rig


def write_obj(path, verts, faces=((1, 2, 3),)):
    lines = [f"v {x} {y} {z}" for x, y, z in verts] + ["f " + " ".join(map(str, f)) for f in faces]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def obj_set(tmp_path):
    base = np.random.default_rng(0).normal(size=(80, 3))
    (tmp_path / "expressions").mkdir()
    write_obj(tmp_path / "neutral.obj", base)
    write_obj(tmp_path / "expressions" / "jawOpen.obj", base + [0, -1, 0])
    write_obj(tmp_path / "expressions" / "eyeBlink_L.obj", base + [0, 0, 0.5])
    return tmp_path, base


def test_obj_folder_round_trip(obj_set, tmp_path):
    folder, base = obj_set
    rig = load_rig(folder, np.arange(68), use_cache=False)
    assert rig.names == ["eyeBlink_L", "jawOpen"]
    assert rig.regions == ["upper", "lower"]
    np.testing.assert_allclose(rig.shape([0, 1]), base + [0, -1, 0], atol=1e-6)
    rig.save(tmp_path / "rig.npz")
    again = Rig.load(tmp_path / "rig.npz")
    assert again.names == rig.names and again.regions == rig.regions
    np.testing.assert_array_equal(again.deltas, rig.deltas)
    np.testing.assert_array_equal(again.landmark_vertices, np.arange(68))


def test_mismatched_vertex_count_is_a_clear_error(obj_set):
    folder, base = obj_set
    write_obj(folder / "expressions" / "bad.obj", base[:10])
    with pytest.raises(InputFileError, match="identical topology"):
        load_rig(folder, use_cache=False)


def test_landmark_vertex_file_forms(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps(list(range(68))))
    (tmp_path / "b.json").write_text(json.dumps({"idx_to_landmark_verts": list(range(68))}))
    assert load_landmark_vertices(tmp_path / "a.json", 100).tolist() == list(range(68))
    assert load_landmark_vertices(tmp_path / "b.json", 100).tolist() == list(range(68))
    (tmp_path / "c.json").write_text(json.dumps(list(range(60))))
    with pytest.raises(InputFileError, match="expected 68"):
        load_landmark_vertices(tmp_path / "c.json", 100)
    with pytest.raises(InputFileError, match="out of range"):
        load_landmark_vertices(tmp_path / "a.json", 50)
    (tmp_path / "d.json").write_text("{nope")
    with pytest.raises(InputFileError, match="not valid JSON"):
        load_landmark_vertices(tmp_path / "d.json")


def test_shape_keys_across_schemes():
    assert shape_key("eyeBlinkLeft") == shape_key("EyeBlinkLeft") == shape_key("eyeBlink_L")
    assert shape_key("JawLeft") == ("jawleft", "") == shape_key("jawLeft")
    assert shape_key("MouthRight") == ("mouthright", "")
    assert default_region("BrowDownLeft") == "upper"
    assert default_region("cheekSquint_R") == "upper"
    assert default_region("cheekPuff") == "lower"


def test_one_source_drives_two_targets_and_unknowns_reported():
    m = map_shape_names(["BrowInnerUp", "JawLeft", "MouthSmileRight", "TongueOut"],
                        ["browInnerUp_L", "browInnerUp_R", "jawLeft", "mouthSmile_R", "extra"])
    w = m.apply([0.5, 0.2, 0.7, 1.0])
    np.testing.assert_allclose(w, [0.5, 0.5, 0.2, 0.7, 0.0])
    assert m.unmapped_sources == ["TongueOut"]
    assert m.unmapped_targets == ["extra"]


def test_split_source_to_single_target_averages():
    m = map_shape_names(["cheekPuff_L", "cheekPuff_R"], ["CheekPuff"])
    np.testing.assert_allclose(m.apply([0.2, 0.6]), [0.4])


def test_ict_rig_maps_all_live_link_face_channels(ict_rig):
    from solver.names import ARKIT_NAMES

    m = map_shape_names([n[0].upper() + n[1:] for n in ARKIT_NAMES], ict_rig.names)
    assert m.unmapped_sources == ["TongueOut"]
    assert m.unmapped_targets == []
    assert ict_rig.landmark_vertices.shape == (68,)
