"""Generated tracks: the built-in specs, their shipped maps, and the checks that reject bad curves."""

import dataclasses

import numpy as np
import pytest
from scipy import ndimage

from f1tenth_mj import trackgen
from f1tenth_mj.assets import TRACKS_DIR, builtin_tracks
from f1tenth_mj.maps import load_map
from f1tenth_mj.track import load_track

# (lap length range, width range) in metres, as issue 2 asks of each built-in.
RANGES = {
    "oval_small": ((25.0, 35.0), (1.2, 1.8)),
    "hairpins": ((40.0, 100.0), (1.2, 1.8)),
    "long_circuit": ((100.0, 200.0), (1.5, 2.5)),
    "narrow": ((30.0, 50.0), (1.35, 1.5)),
}


@pytest.fixture(scope="module", params=sorted(trackgen.BUILTIN))
def spec(request):
    return trackgen.BUILTIN[request.param]


def test_every_spec_is_shipped():
    assert set(builtin_tracks()) == set(trackgen.BUILTIN)


def test_lap_length_width_and_radius_in_range(spec):
    (lo, hi), (w_lo, w_hi) = RANGES[spec.name]
    line = spec.centerline()
    assert lo <= line.length <= hi
    assert w_lo <= spec.width <= w_hi
    assert 1.0 / np.abs(line.curvature).max() >= trackgen.MIN_RADIUS
    assert spec.resolution == 0.05


def test_shipped_map_is_the_drawn_spec(spec):
    """The PNG in assets/ is what the spec draws now (rerun scripts/make_tracks.py after editing a spec)."""
    shipped = load_map(TRACKS_DIR / spec.name / "map.yaml")
    free, origin = trackgen.rasterise(spec)
    assert np.array_equal(shipped.free, free)
    assert shipped.origin == pytest.approx(origin)
    assert shipped.resolution == spec.resolution
    assert (TRACKS_DIR / spec.name / "map.png").stat().st_size < 20_000


def test_drawn_map_is_one_closed_ring_of_the_given_width(spec):
    grid = load_map(TRACKS_DIR / spec.name / "map.yaml")
    _, free_regions = ndimage.label(grid.free)
    _, wall_regions = ndimage.label(~grid.free, structure=np.ones((3, 3)))
    assert (free_regions, wall_regions) == (1, 2)  # one ring: the outside and the infield
    assert not grid.free[[0, -1]].any() and not grid.free[:, [0, -1]].any()
    line = spec.centerline()
    assert grid.is_free(line.xy).all()
    # Widest free span across the line: twice the distance from the line to the nearest wall.
    to_wall = ndimage.distance_transform_edt(grid.free) * grid.resolution
    rows, cols = grid.world_to_pixel(line.xy)
    assert 2 * np.median(to_wall[rows, cols]) == pytest.approx(spec.width, abs=2 * grid.resolution)


def test_extracted_track_follows_the_spec(spec):
    track = load_track(spec.name)
    assert track.length == pytest.approx(spec.centerline().length, rel=0.02)
    assert track.start_pose[:2] == pytest.approx((0.0, 0.0), abs=0.05)
    width = track.w_left + track.w_right
    assert np.all(np.abs(width - spec.width) < 3 * spec.resolution)


def test_hairpins_has_half_turns_within_a_few_metres():
    line = trackgen.BUILTIN["hairpins"].centerline()
    window = int(round(2 * np.pi / (line.s[1] - line.s[0])))  # 2*pi m of arc: a half-circle of radius 2 m
    turned = np.convolve(np.r_[line.curvature, line.curvature[:window]], np.ones(window), "valid")[:len(line)]
    turned *= line.s[1] - line.s[0]
    assert turned.max() > 0.9 * np.pi and turned.min() < -0.9 * np.pi  # a left and a right hairpin


def test_tight_or_self_touching_curves_are_rejected():
    circle = [(np.cos(a), np.sin(a)) for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)]
    with pytest.raises(ValueError, match="radius"):
        trackgen.check(trackgen.TrackSpec("tiny", tuple((0.5 * x, 0.5 * y) for x, y in circle), width=0.6))
    # A peanut whose waist is 2 m across: room for a 1.5 m track and a wall, not for a 2 m one.
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    peanut = tuple(zip(6 * np.cos(t), (3.2 - 2.2 * np.sin(t) ** 2) * np.sin(t)))
    spec = trackgen.TrackSpec("peanut", peanut, width=1.5)
    trackgen.check(spec)
    with pytest.raises(ValueError, match="closer"):
        trackgen.check(dataclasses.replace(spec, width=2.0))
    with pytest.raises(ValueError, match="width"):
        trackgen.check(dataclasses.replace(spec, width=-1.0))


def test_write_track_round_trips(tmp_path):
    spec = trackgen.BUILTIN["oval_small"]
    written = trackgen.write_track(spec, tmp_path / "oval" / "map.yaml")
    assert np.array_equal(written.free, trackgen.rasterise(spec)[0])


def test_narrow_holds_the_default_obstacles_and_turns_at_several_radii():
    from f1tenth_mj.sim.base import SimConfig
    from f1tenth_mj.sim.obstacles import obstacle_capacity

    track, config = load_track("narrow"), SimConfig()
    assert obstacle_capacity(track, 10, size=config.obstacle_size) == 10 > max(config.num_obstacles)
    # The tightest radius of each corner (runs of curvature above 0.2 1/m), to the nearest 0.25 m.
    line = trackgen.BUILTIN["narrow"].centerline()
    bend = np.abs(line.curvature) > 0.2
    starts = np.flatnonzero(bend & ~np.roll(bend, 1))
    ends = np.flatnonzero(bend & ~np.roll(bend, -1))
    radii = {round(4 / np.abs(line.curvature[a:b + 1]).max()) / 4 for a, b in zip(starts, ends) if b > a}
    assert len(radii) >= 3
