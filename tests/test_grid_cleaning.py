"""Grid cleaning: the project's tracks with SLAM-like noise come out as they do clean; no ring is a clear error."""

import json
import re

import numpy as np
import pytest
from PIL import Image

from slam_noise import FREE, OCCUPIED, UNKNOWN, slam_image, write_map
from f1tenth_mj import trackgen
from f1tenth_mj.grid_cleaning import CleaningLimits
from f1tenth_mj.maps import MapError
from f1tenth_mj.plan.mincurv import clearance
from f1tenth_mj.plan.raceline import SAFETY_MARGIN, plan_raceline
from f1tenth_mj.track import Track, load_track
from f1tenth_mj.vehicle import VehicleParams
from f1tenth_mj.walls import connected_free

VEHICLE_WIDTH = VehicleParams().width + 2 * SAFETY_MARGIN


def _noisy(tmp_path, name, beyond, seed=0, **noise):
    """The built-in track `name` drawn with SLAM noise, as a map YAML."""
    spec = trackgen.BUILTIN[name]
    free, origin = trackgen.rasterise(spec)
    image = slam_image(free, np.random.default_rng(seed), spec.resolution, beyond=beyond, **noise)
    return write_map(tmp_path / f"{name}_{beyond}.yaml", image, spec.resolution, origin)


def _follows(track, clean) -> bool:
    """Whether a track's center line lies on the clean one's, at the same length."""
    offset = np.abs(clean.centerline.project(track.centerline.xy).offset)
    return track.length == pytest.approx(clean.length, rel=0.005) and offset.mean() < 0.01 and offset.max() < 0.1


@pytest.mark.parametrize("name, beyond", [("oval_small", "unknown"), ("hairpins", "free"),
                                          ("narrow", "unknown"), ("narrow", "free")])
def test_noisy_track_is_extracted_like_the_clean_one(tmp_path, name, beyond):
    path = _noisy(tmp_path, name, beyond)
    clean, track = load_track(name), Track.from_map(path)
    assert _follows(track, clean)
    width = track.w_left + track.w_right
    assert np.median(width) == pytest.approx(trackgen.BUILTIN[name].width, abs=0.1)
    raceline = plan_raceline(track, vehicle_width=VEHICLE_WIDTH)
    assert clearance(track, raceline.line.xy).min() >= VEHICLE_WIDTH / 2 - 1e-6
    # 30 specks and 10 unknown patches were drawn, 6 spurs and 4 floating lines; 4 gaps join free regions only
    # where free space lies behind the walls.
    cleaning = track.cleaning
    assert cleaning.gaps_closed == (4 if beyond == "free" else 0)
    assert 35 <= cleaning.specks_removed <= 60
    assert 3 <= cleaning.stray_lines_removed <= 10
    json.dumps(cleaning.summary())
    # The cleaned grid is what the walls are built from: the track's free space no longer leaks out.
    region = connected_free(track.map, track.centerline.xy)
    assert region.sum() * track.map.resolution**2 < 1.2 * track.length * trackgen.BUILTIN[name].width
    # Taken as it is, the same grid gives no usable track.
    assert not _usable(path, clean, cleaning=None)


def _usable(path, clean, **kw) -> bool:
    """Whether the map builds a track that follows the clean one and holds a racing line."""
    try:
        track = Track.from_map(path, **kw)
        plan_raceline(track, vehicle_width=VEHICLE_WIDTH)
    except ValueError:
        return False
    return _follows(track, clean)


def _annulus_with_infield(tmp_path, gap: float):
    """A ring (radii 2 and 3.5 m) with one-cell walls, free inside the infield, unknown outside, and a gap of
    `gap` metres in the infield's wall."""
    resolution, centre = 0.05, np.array([5.0, 5.0])
    rows, cols = np.indices((200, 200))
    xy = np.stack([(cols + 0.5) * resolution, (200 - rows - 0.5) * resolution], axis=-1)
    r = np.linalg.norm(xy - centre, axis=-1)
    image = np.full(r.shape, UNKNOWN, np.uint8)
    image[r < 3.5] = FREE
    image[(np.abs(r - 2.0) < 0.5 * resolution) | (np.abs(r - 3.5) < 0.5 * resolution)] = OCCUPIED
    opening = (np.abs(r - 2.0) < 2 * resolution) & (np.abs(xy[..., 1] - 5.0) < gap / 2) & (xy[..., 0] > 5.0)
    image[opening & (image == OCCUPIED)] = FREE
    return write_map(tmp_path / f"gap_{gap}.yaml", image, resolution, (0.0, 0.0, 0.0))


def test_a_gap_in_the_infield_wall_is_closed(tmp_path):
    path = _annulus_with_infield(tmp_path, 0.25)
    track = Track.from_map(path)
    assert track.cleaning.gaps_closed == 1
    assert track.length == pytest.approx(2 * np.pi * 2.75, rel=0.01)
    # The walls are built around the ring alone, not the infield behind the gap.
    ring_area = np.pi * (3.5**2 - 2.0**2)
    assert connected_free(track.map, track.centerline.xy).sum() * 0.05**2 == pytest.approx(ring_area, rel=0.05)
    raw = Track.from_map(path, cleaning=None)
    assert connected_free(raw.map, raw.centerline.xy).sum() * 0.05**2 > 1.3 * ring_area
    # A gap wider than max_gap stays open unless max_gap says otherwise.
    wide = _annulus_with_infield(tmp_path, 0.6)
    assert Track.from_map(wide).cleaning.gaps_closed == 0
    assert Track.from_map(wide, cleaning=CleaningLimits(max_gap=0.7)).cleaning.gaps_closed == 1


@pytest.mark.parametrize("thickness, fails", [(0.05, False), (0.2, True)])
def test_a_wall_across_the_track_is_a_stray_line_when_thin_else_no_ring(tmp_path, thickness, fails):
    path = _annulus_with_infield(tmp_path, 0.0)
    image = np.array(Image.open(path.with_suffix(".pgm")))
    rows, cols = np.indices(image.shape)
    x, y = (cols + 0.5) * 0.05, (image.shape[0] - rows - 0.5) * 0.05
    image[(np.abs(y - 5.0 - 0.025) < thickness / 2) & (x < 3.05) & (x > 1.45) & (image == FREE)] = OCCUPIED
    Image.fromarray(image).save(path.with_suffix(".pgm"))
    if not fails:
        assert Track.from_map(path).cleaning.stray_lines_removed == 1
        return
    with pytest.raises(MapError, match="gap_0.0.yaml: no closed track found") as error:
        Track.from_map(path)
    message = str(error.value)
    assert "\n" not in message and re.search(r"over x 1\.\d\.\.8\.\d m, y 1\.\d\.\.8\.\d m", message)
    assert "after closing 0 gaps in walls up to 0.3 m" in message


def _stadium_grid(tmp_path, name, edit):
    """Free space within 3.5 m of the segment (4, 5)-(10, 5), unknown beyond; `edit(image, xy, r)` draws into it."""
    resolution = 0.05
    rows, cols = np.indices((200, 280))
    xy = np.stack([(cols + 0.5) * resolution, (200 - rows - 0.5) * resolution], axis=-1)
    t = np.clip((xy[..., 0] - 4.0) / 6.0, 0.0, 1.0)
    r = np.hypot(xy[..., 0] - (4.0 + 6.0 * t), xy[..., 1] - 5.0)
    image = np.where(r < 3.5, FREE, UNKNOWN).astype(np.uint8)
    edit(image, xy, r)
    return write_map(tmp_path / f"{name}.yaml", image, resolution, (0.0, 0.0, 0.0))


def _infield(xy):
    """The cells of a line one cell thick along y = 5 m from x = 4 to 10 m."""
    return (np.abs(xy[..., 1] - 5.025) < 0.01) & (xy[..., 0] > 4.0) & (xy[..., 0] < 10.0)


def test_an_infield_drawn_as_one_thin_line_stays_the_infield(tmp_path):
    def line(image, xy, r):
        image[_infield(xy)] = OCCUPIED

    track = Track.from_map(_stadium_grid(tmp_path, "line", line))
    assert track.length == pytest.approx(2 * 6.0 + 2 * np.pi * 1.75, rel=0.02)
    assert track.cleaning.stray_lines_removed == 0


def test_specks_go_pillars_stay(tmp_path):
    def noise(image, xy, r):
        image[_infield(xy)] = OCCUPIED
        near = lambda x, y, half: (np.abs(xy[..., 0] - x) < half) & (np.abs(xy[..., 1] - y) < half)  # noqa: E731
        image[near(7.0, 6.75, 0.05)] = OCCUPIED  # a 2 x 2 speck on the center line
        image[near(7.0, 3.0, 0.1)] = OCCUPIED  # a 4 x 4 pillar, its edge 0.15 m right of the center line below

    track = Track.from_map(_stadium_grid(tmp_path, "pillars", noise), start=(7.0, 3.25))
    assert track.map.is_free(np.array([[7.0, 6.75], [6.98, 6.73]])).all()
    assert not track.map.is_free(np.array([7.0, 3.0]))
    s_top = track.centerline.project(np.array([7.0, 6.75])).s
    assert sum(track.width_at(s_top)) == pytest.approx(3.5 - 0.05, abs=0.06)
    # Driving counter-clockwise along the bottom straight, the outer wall and the pillar are on the right.
    assert track.w_right[0] == pytest.approx(0.15, abs=0.03)


def test_limits_are_checked():
    with pytest.raises(ValueError, match="max_gap must be a non-negative number"):
        CleaningLimits(max_gap=-0.1)
    with pytest.raises(ValueError, match="max_speck_area"):
        CleaningLimits(max_speck_area=float("nan"))
