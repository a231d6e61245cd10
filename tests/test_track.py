"""Tracks: extraction on synthetic and real maps, direction and start, center-line CSV, bad input."""

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from conftest import REAL_MAPS
from f1tenth_mj.line import ClosedLine
from f1tenth_mj.maps import MapError, load_map, save_map
from f1tenth_mj.track import Track, load_track, read_centerline_csv

RACE_MAPS = ["f1_aut", "f1_esp", "f1_gbr", "f1_mco",
             "Austin", "Catalunya", "Monza", "Silverstone", "Spielberg"]
RESOLUTION = 0.05
R_IN, R_OUT = 2.0, 3.5
CENTRE = np.array([5.0, 5.0])


def _distance_grid(shape, distance_to):
    """A function of world points evaluated at the cell centres of a grid at RESOLUTION, origin (0, 0)."""
    rows, cols = np.indices(shape)
    xy = np.stack([(cols + 0.5) * RESOLUTION, (shape[0] - rows - 0.5) * RESOLUTION], axis=-1)
    return distance_to(xy)


def _annulus(tmp_path, name="ring", thin_walls=False, origin=(0.0, 0.0, 0.0)):
    """A ring of free cells between radii R_IN and R_OUT; or free space cut by two one-cell circles."""
    r = _distance_grid((200, 200), lambda xy: np.linalg.norm(xy - CENTRE, axis=-1))
    if thin_walls:
        free = (np.abs(r - R_IN) > 0.75 * RESOLUTION) & (np.abs(r - R_OUT) > 0.75 * RESOLUTION)
    else:
        free = (r > R_IN) & (r < R_OUT)
    return save_map(tmp_path / f"{name}.yaml", free, RESOLUTION, origin)


def _stadium(tmp_path):
    """A ring around the segment (4, 5)-(10, 5): two straights of 6 m joined by half circles."""
    def distance(xy):
        t = np.clip((xy[..., 0] - 4.0) / 6.0, 0.0, 1.0)
        return np.hypot(xy[..., 0] - (4.0 + 6.0 * t), xy[..., 1] - 5.0)

    r = _distance_grid((200, 280), distance)
    return save_map(tmp_path / "stadium.yaml", (r > R_IN) & (r < R_OUT), RESOLUTION)


@pytest.fixture(scope="session")
def real_track(shared_maps):
    """The extracted track of a real map by name, extracted once per session."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = Track.from_map(REAL_MAPS[name])
        return cache[name]

    return get


def _signed_area(xy):
    return 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])


@pytest.mark.parametrize("thin_walls", [False, True])
def test_annulus_center_line_and_widths(tmp_path, thin_walls):
    track = Track.from_map(_annulus(tmp_path, thin_walls=thin_walls))
    line = track.centerline
    radius = np.linalg.norm(line.xy - CENTRE, axis=1)
    middle = 0.5 * (R_IN + R_OUT)
    np.testing.assert_allclose(radius, middle, atol=0.5 * RESOLUTION)
    assert track.length == pytest.approx(2 * np.pi * middle, rel=0.01)
    np.testing.assert_allclose(np.diff(line.s), 0.1, rtol=0.02)
    half = 0.5 * (R_OUT - R_IN) - (RESOLUTION if thin_walls else 0.0)
    np.testing.assert_allclose(track.w_left, half, atol=RESOLUTION)
    np.testing.assert_allclose(track.w_right, half, atol=RESOLUTION)
    # Counter-clockwise by default: the left normals point at the centre.
    assert _signed_area(line.xy) > 0
    inward = (CENTRE - line.xy) / radius[:, None]
    assert np.all(np.sum(line.normals * inward, axis=1) > 0.99)
    assert track.name == "ring" and track.map is not None


def test_direction_and_start(tmp_path):
    spec = _annulus(tmp_path)
    ccw = Track.from_map(spec, start=(9.0, 5.0))
    cw = Track.from_map(spec, direction="cw", start=(9.0, 5.0))
    assert _signed_area(cw.centerline.xy) < 0 < _signed_area(ccw.centerline.xy)
    assert cw.length == pytest.approx(ccw.length, rel=1e-3)
    np.testing.assert_allclose(ccw.start_pose, (7.75, 5.0, np.pi / 2), atol=RESOLUTION)
    np.testing.assert_allclose(cw.start_pose[:2], (7.75, 5.0), atol=RESOLUTION)
    assert np.cos(cw.start_pose[2] + np.pi / 2) == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ValueError, match="direction"):
        Track.from_map(spec, direction="left")
    with pytest.raises(ValueError, match="start"):
        Track.from_map(spec, start=(1.0, 2.0, 3.0))


def test_default_start_is_middle_of_longest_straight(tmp_path):
    track = Track.from_map(_stadium(tmp_path))
    x, y, yaw = track.start_pose
    assert x == pytest.approx(7.0, abs=0.2)
    assert abs(y - 5.0) == pytest.approx(2.75, abs=RESOLUTION)
    assert abs(np.sin(yaw)) < 0.02
    assert Track.from_map(_stadium(tmp_path)).start_pose == track.start_pose


def test_default_start_at_world_origin_when_on_track(tmp_path):
    # Shift the map so that the world origin falls on the ring, 2.75 m left of its centre.
    track = Track.from_map(_annulus(tmp_path, origin=(-2.25, -5.0, 0.0)))
    np.testing.assert_allclose(track.start_pose[:2], (0.0, 0.0), atol=RESOLUTION)
    np.testing.assert_allclose(track.start_pose[2], -np.pi / 2, atol=0.02)


def test_ring_cut_by_the_image_border_is_walled_in_by_it(tmp_path):
    # Without its first 2 m of columns the ring's outer edge (x = 1.5 m) leaves the image (x = 2 m).
    free = _annulus(tmp_path).free[:, 40:]
    spec = save_map(tmp_path / "cut.yaml", free, RESOLUTION, origin=(2.0, 0.0, 0.0))
    track = Track.from_map(spec)
    assert spec.is_free(track.centerline.xy).all()
    # On the left the track runs between the border (x = 2 m) and the hole (x = 3 m).
    assert track.centerline.xy[:, 0].min() == pytest.approx(2.5, abs=RESOLUTION)
    assert track.w_right.min() == pytest.approx(0.5, abs=RESOLUTION)


def test_obstacle_in_the_ring_narrows_its_side(tmp_path):
    spec = _annulus(tmp_path)
    free = spec.free.copy()
    rows, cols = spec.world_to_pixel(np.array([8.2, 5.0]))  # 0.45 m outside the center line at angle 0
    free[rows - 1: rows + 2, cols - 1: cols + 2] = False
    track = Track.from_map(save_map(tmp_path / "pillar.yaml", free, RESOLUTION), start=(9.0, 5.0))
    # Driving counter-clockwise the outer wall, and the pillar, are on the right.
    assert track.w_right[0] == pytest.approx(0.45 - 1.5 * RESOLUTION, abs=RESOLUTION)
    assert track.w_left[0] == pytest.approx(0.75, abs=RESOLUTION)
    assert np.median(track.w_right) == pytest.approx(0.75, abs=RESOLUTION)


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_real_map_center_line_is_closed_free_and_widths_match_distance_transform(real_track, name):
    track = real_track(name)
    line, spec = track.centerline, track.map
    beside = REAL_MAPS[name].parent / f"{name}_centerline.csv"
    expected = _signed_area(read_centerline_csv(beside)[0]) if beside.is_file() else 1.0
    assert np.sign(_signed_area(line.xy)) == np.sign(expected)
    spacing = np.diff(np.append(line.s, line.length))
    np.testing.assert_allclose(spacing, spacing.mean(), rtol=0.02)
    assert np.linalg.norm(line.xy[0] - line.xy[-1]) == pytest.approx(spacing.mean(), rel=0.02)
    assert spec.is_free(line.xy).all()
    assert spec.is_free(line.xy + 0.8 * track.w_left[:, None] * line.normals).all()
    assert spec.is_free(line.xy - 0.8 * track.w_right[:, None] * line.normals).all()
    # The nearer wall lies at the distance transform's value, less half a cell to the wall cell's edge.
    rows, cols = spec.world_to_pixel(line.xy)
    nearest = (ndimage.distance_transform_edt(spec.free)[rows, cols] - 0.5) * spec.resolution
    np.testing.assert_allclose(np.minimum(track.w_left, track.w_right), nearest, atol=spec.resolution)


@pytest.mark.parametrize("name", RACE_MAPS)
def test_race_map_matches_shipped_center_line(real_track, name):
    track = real_track(name)
    xy, _, _ = read_centerline_csv(REAL_MAPS[name].parent / f"{name}_centerline.csv")
    shipped = ClosedLine(xy)
    assert track.length == pytest.approx(shipped.length, rel=0.02)
    assert np.abs(shipped.project(track.centerline.xy).offset).mean() < 0.05
    assert np.abs(track.centerline.project(shipped.xy).offset).mean() < 0.05
    # The database puts the start line at the world origin.
    np.testing.assert_allclose(track.start_pose[:2], (0.0, 0.0), atol=0.15)


def test_porto_matches_the_paper_center_line(real_track):
    paper = np.loadtxt(REAL_MAPS["porto"].parent / "porto_std.csv", delimiter=",")
    line = ClosedLine(paper[:, :2])
    track = real_track("porto")
    assert track.length == pytest.approx(line.length, rel=0.02)
    assert np.abs(line.project(track.centerline.xy).offset).mean() < 0.1


def test_centerline_csv_round_trip_and_reversal(tmp_path):
    spec = _annulus(tmp_path)
    track = Track.from_map(spec, start=(9.0, 5.0))
    # Asymmetric widths make a reversal visible.
    skewed = Track(track.name, track.centerline, track.w_left * 0.5, track.w_right, spec)
    path = skewed.write_centerline_csv(tmp_path / "out" / "line.csv")
    assert path.read_text().startswith("# x_m, y_m, w_tr_right_m, w_tr_left_m\n")
    xy, w_right, w_left = read_centerline_csv(path)
    np.testing.assert_allclose(xy, skewed.centerline.xy, atol=1e-6)
    np.testing.assert_allclose(w_left, skewed.w_left, atol=1e-6)
    again = Track.from_map(spec, centerline_csv=path)
    np.testing.assert_allclose(again.centerline.xy, skewed.centerline.xy, atol=1e-5)
    np.testing.assert_allclose(again.w_left, skewed.w_left, atol=1e-5)
    reverse = Track.from_map(spec, centerline_csv=path, direction="cw", start=(9.0, 5.0))
    assert _signed_area(reverse.centerline.xy) < 0
    np.testing.assert_allclose(reverse.w_right, np.median(skewed.w_left), atol=RESOLUTION)
    np.testing.assert_allclose(reverse.w_left, np.median(skewed.w_right), atol=RESOLUTION)


def test_headerless_database_csv_is_read(shared_maps):
    csv = REAL_MAPS["f1_aut"].parent / "f1_aut_centerline.csv"
    xy, w_right, w_left = read_centerline_csv(csv)
    assert xy.shape[1] == 2 and len(xy) == len(w_right) == len(w_left) > 100
    track = Track.from_map(REAL_MAPS["f1_aut"], centerline_csv=csv)
    np.testing.assert_allclose(track.start_pose[:2], xy[0], atol=1e-6)
    assert track.length == pytest.approx(ClosedLine(xy).length, rel=1e-3)


def test_from_centerline_and_width_at():
    angle = np.linspace(0.0, 2 * np.pi, 200, endpoint=False)
    xy = 4.0 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    w_left = 1.0 + 0.5 * np.sin(angle)
    track = Track.from_centerline(xy, w_right=0.8, w_left=w_left, name="circle")
    assert track.map is None and track.name == "circle"
    np.testing.assert_allclose(track.w_right, 0.8)
    left, right = track.width_at(track.centerline.s[50])
    assert left == pytest.approx(w_left[50], abs=1e-3) and right == pytest.approx(0.8)
    left_wrapped, _ = track.width_at(track.centerline.s[50] + 3 * track.length)
    assert left_wrapped == pytest.approx(left)
    assert track.width_at(np.array([0.0, 1.0]))[0].shape == (2,)
    with pytest.raises(ValueError, match="positive"):
        Track.from_centerline(xy, w_right=-1.0, w_left=1.0)
    with pytest.raises(ValueError, match="one width per"):
        Track("bad", track.centerline, track.w_left[:-1], track.w_right)


def test_load_track_by_path_and_map(tmp_path):
    spec = _annulus(tmp_path)
    by_path = load_track(spec.yaml_path, start=(9.0, 5.0))
    by_map = load_track(spec, start=(9.0, 5.0))
    np.testing.assert_allclose(by_path.centerline.xy, by_map.centerline.xy)
    with pytest.raises(ValueError, match="unknown track 'no_such_track'"):
        load_track("no_such_track")


@pytest.mark.parametrize("content, message", [
    (None, "not found"),
    ("1, 2, 3\n4, 5, 6\n", "expected 4 columns"),
    ("x, y, a, b\n", "not a center-line CSV"),
    ("0, 0, 1, 1\n1, 0, -1, 1\n1, 1, 1, 1\n0, 1, 1, 1\n", "widths must be positive"),
])
def test_bad_centerline_csv(tmp_path, content, message):
    path = tmp_path / "line.csv"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ValueError, match="line.csv") as error:
        read_centerline_csv(path)
    assert message in str(error.value)


@pytest.mark.parametrize("kind", ["all_free", "blob", "all_wall"])
def test_map_without_closed_track_is_a_clear_error(tmp_path, kind):
    free = np.zeros((80, 80), bool)
    if kind == "all_free":
        free[:] = True
    elif kind == "blob":
        free[10:70, 10:70] = True
        free[40, 40] = False  # a speck is not a hole a track could go around
    spec = save_map(tmp_path / f"{kind}.yaml", free, RESOLUTION)
    with pytest.raises(MapError, match=f"{kind}.yaml: no closed track found"):
        Track.from_map(spec)


def test_unknown_is_not_drivable(tmp_path):
    spec = _annulus(tmp_path)
    # Grey 205 (unknown) in the ring's lower half cuts it open: nothing closed remains.
    image = np.where(spec.free, 254, 0).astype(np.uint8)
    image[120:, :][spec.free[120:, :]] = 205
    Image.fromarray(image).save(spec.image_path)
    with pytest.raises(MapError, match="no closed track found"):
        Track.from_map(load_map(spec.yaml_path))


def test_a_line_beside_the_map_sets_direction_and_start(tmp_path):
    spec = _annulus(tmp_path, name="circuit_map")
    # A clockwise racing line (TUM format) starting at the left of the ring, where a start line could be.
    angle = np.linspace(np.pi, -np.pi, 90, endpoint=False)
    xy = CENTRE + 2.75 * np.c_[np.cos(angle), np.sin(angle)]
    rows = np.column_stack([np.zeros(len(xy)), xy, np.zeros((len(xy), 4))])
    np.savetxt(tmp_path / "circuit_raceline.csv", rows, delimiter="; ",
               header="s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2")
    track = Track.from_map(spec)
    assert track.name == "circuit" and track.direction == "cw"
    assert track.direction_from == "circuit_raceline.csv"
    np.testing.assert_allclose(track.start_pose[:2], xy[0], atol=RESOLUTION)
    # A center line beside it wins over the racing line; an argument wins over both.
    Track.from_centerline(xy[::-1], 0.7, 0.7).write_centerline_csv(tmp_path / "circuit_centerline.csv")
    assert Track.from_map(spec).direction_from == "circuit_centerline.csv"
    assert Track.from_map(spec).direction == "ccw"
    given = Track.from_map(spec, direction="cw")
    assert (given.direction, given.direction_from) == ("cw", "argument")


def test_database_circuit_is_named_and_driven_as_its_lines(real_track):
    track = real_track("Spielberg")
    assert track.name == "Spielberg"
    assert (track.direction, track.direction_from) == ("cw", "Spielberg_centerline.csv")
    raceline = np.loadtxt(REAL_MAPS["Spielberg"].parent / "Spielberg_raceline.csv", delimiter=";")
    assert np.sign(_signed_area(raceline[:, 1:3])) == np.sign(_signed_area(track.centerline.xy))
