"""Map loading: the real maps, world/pixel conversions, and a clear error for every kind of bad map."""

import numpy as np
import pytest
import yaml
from PIL import Image

from conftest import REAL_MAPS
from f1tenth_mj.maps import MapError, load_map, save_map


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_real_map_loads_with_some_free_and_some_wall(shared_maps, name):
    spec = load_map(REAL_MAPS[name])
    assert spec.resolution > 0 and len(spec.origin) == 3
    assert spec.image.ndim == 2 and spec.image.dtype == np.uint8
    assert 0.01 < spec.free.mean() < 0.999
    assert spec.occupied.any()
    assert not np.any(spec.free & spec.occupied)


def test_porto_unknown_background_is_neither_free_nor_occupied(shared_maps):
    spec = load_map(REAL_MAPS["porto"])
    unknown = spec.image == 205
    assert unknown.mean() > 0.5
    assert not spec.free[unknown].any() and not spec.occupied[unknown].any()
    assert spec.free[spec.image == 254].all()


def test_pixel_world_round_trip_and_row_zero_on_top(tmp_path):
    spec = save_map(tmp_path / "m.yaml", np.ones((20, 30), bool), 0.1, origin=(-1.0, 2.0, 0.3))
    rows, cols = np.meshgrid(np.arange(20), np.arange(30), indexing="ij")
    xy = spec.pixel_to_world(rows, cols)
    back = spec.world_to_pixel(xy)
    np.testing.assert_array_equal(back[0], rows)
    np.testing.assert_array_equal(back[1], cols)
    flat = save_map(tmp_path / "flat.yaml", np.ones((20, 30), bool), 0.1, origin=(-1.0, 2.0, 0.0))
    top, bottom = flat.pixel_to_world(0, 0), flat.pixel_to_world(19, 0)
    assert top[1] > bottom[1]
    np.testing.assert_allclose(flat.pixel_to_world(19, 0), [-0.95, 2.05])


def test_save_map_round_trip_and_is_free(tmp_path):
    free = np.zeros((16, 12), bool)
    free[3:9, 2:7] = True
    spec = save_map(tmp_path / "sub" / "m.yaml", free, 0.05, origin=(1.0, -1.0, 0.0))
    np.testing.assert_array_equal(spec.free, free)
    np.testing.assert_array_equal(spec.occupied, ~free)
    centres = spec.pixel_to_world(*np.nonzero(free))
    assert spec.is_free(centres).all()
    assert not spec.is_free(np.array([[-50.0, 0.0], [1.0 + 0.6, -1.0 + 0.79]])).any()


def test_negate_swaps_free_and_occupied(tmp_path):
    spec = save_map(tmp_path / "m.yaml", np.eye(10, dtype=bool), 0.1)
    meta = yaml.safe_load(spec.yaml_path.read_text())
    meta["negate"] = 1
    spec.yaml_path.write_text(yaml.safe_dump(meta))
    negated = load_map(spec.yaml_path)
    np.testing.assert_array_equal(negated.free, ~np.eye(10, dtype=bool))


def test_extra_yaml_keys_are_ignored(shared_maps):
    assert load_map(REAL_MAPS["porto"]).resolution == pytest.approx(0.05)


@pytest.fixture()
def good_map(tmp_path):
    """A small valid map; tests spoil a copy of its YAML."""
    return save_map(tmp_path / "good.yaml", np.ones((10, 10), bool), 0.1)


def _spoil(spec, **changes):
    """The map's YAML with keys changed (None removes a key), written beside it."""
    meta = yaml.safe_load(spec.yaml_path.read_text())
    for key, value in changes.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    path = spec.yaml_path.with_name("bad.yaml")
    path.write_text(yaml.safe_dump(meta))
    return path


@pytest.mark.parametrize("changes, message", [
    ({"resolution": None}, "missing key 'resolution'"),
    ({"image": None}, "missing key 'image'"),
    ({"resolution": "fine"}, "'resolution' has the wrong type"),
    ({"resolution": True}, "'resolution' has the wrong type"),
    ({"origin": "0 0 0"}, "'origin' has the wrong type"),
    ({"origin": [0.0, 0.0]}, "'origin' must be [x, y, yaw]"),
    ({"resolution": -0.1}, "'resolution' must be positive"),
    ({"free_thresh": 0.9}, "free_thresh < occupied_thresh"),
    ({"image": "nowhere.png"}, "image 'nowhere.png' not found"),
])
def test_bad_yaml_names_file_and_problem(good_map, changes, message):
    path = _spoil(good_map, **changes)
    with pytest.raises(MapError, match="bad.yaml") as error:
        load_map(path)
    assert message in str(error.value)


def test_truncated_yaml_is_a_clear_error(good_map, tmp_path):
    text = good_map.yaml_path.read_text()
    cut = tmp_path / "cut.yaml"
    cut.write_text(text[: text.index("origin") + 10])
    with pytest.raises(MapError, match="cut.yaml"):
        load_map(cut)
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: good.png\nresolution: [0.1\n")
    with pytest.raises(MapError, match="broken.yaml: not valid YAML"):
        load_map(broken)


@pytest.mark.parametrize("content, message", [
    (None, "map file not found"),
    (b"\x89PNG\r\n\x1a\n\xff\xfe\x00binary", "not valid YAML"),
    (b"- just\n- a list\n", "expected a mapping"),
])
def test_missing_or_non_mapping_yaml(tmp_path, content, message):
    path = tmp_path / "odd.yaml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(MapError, match="odd.yaml") as error:
        load_map(path)
    assert message in str(error.value)


def test_unreadable_or_tiny_image(good_map):
    good_map.image_path.write_bytes(b"not an image at all")
    with pytest.raises(MapError, match="cannot be read"):
        load_map(good_map.yaml_path)
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(good_map.image_path)
    with pytest.raises(MapError, match="too small"):
        load_map(good_map.yaml_path)


def test_missing_negate_and_thresholds_take_the_map_server_defaults_and_say_so(good_map, caplog):
    path = _spoil(good_map, negate=None, occupied_thresh=None, free_thresh=None)
    with caplog.at_level("WARNING", logger="f1tenth_mj.maps"):
        spec = load_map(path)
        load_map(path)
    assert (spec.negate, spec.occupied_thresh, spec.free_thresh) == (False, 0.65, 0.196)
    assert spec.defaulted == ("negate", "occupied_thresh", "free_thresh")
    np.testing.assert_array_equal(spec.free, good_map.free)
    notes = [record.getMessage() for record in caplog.records]
    assert len(notes) == 1 and "bad.yaml: no negate, occupied_thresh, free_thresh in the YAML" in notes[0]
    assert "ROS map_server defaults (negate 0, occupied_thresh 0.65, free_thresh 0.196)" in notes[0]
    assert load_map(good_map.yaml_path).defaulted == ()


def test_edited_map_sets_cells_and_keeps_the_file(good_map):
    free, occupied = np.zeros((10, 10), bool), np.zeros((10, 10), bool)
    occupied[2, 3] = True
    edited = good_map.edited(make_free=free, make_occupied=occupied)
    assert not edited.free[2, 3] and edited.occupied[2, 3] and edited.free.sum() == 99
    assert good_map.free.all() and edited.yaml_path == good_map.yaml_path
