"""Obstacle placement: inside the track, clear of the start, passable, apart, repeatable from the seed; capacity."""

import hashlib

import numpy as np
import pytest

from f1tenth_mj import trackgen
from f1tenth_mj.sim.obstacles import check_capacity, obstacle_capacity, sample_obstacles
from f1tenth_mj.track import Track, load_track
from conftest import REAL_MAPS

SIZE = 0.6


@pytest.fixture(scope="module", params=["porto", "narrow"])
def porto(request):
    """The paper's Porto and the built-in narrow track: both about 1.4 m wide at their narrowest."""
    return load_track(REAL_MAPS.get(request.param, request.param))


@pytest.fixture(scope="module")
def samples(porto):
    return [sample_obstacles(porto, np.random.default_rng(seed), 4, size=SIZE) for seed in range(20)]


def _corners(obstacle, size=SIZE):
    x, y, yaw = obstacle
    unit = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * size / 2
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([x, y]) + unit @ np.array([[c, s], [-s, c]])


def test_squares_lie_inside_the_track(porto, samples):
    for obstacles in samples:
        assert obstacles.shape == (4, 3)
        for obstacle in obstacles:
            projection = porto.centerline.project(_corners(obstacle))
            w_left, w_right = porto.width_at(projection.s)
            assert np.all(projection.offset < w_left) and np.all(projection.offset > -w_right)


def test_start_is_clear(porto, samples):
    length = porto.length
    for obstacles in samples:
        s = porto.centerline.project(obstacles[:, :2]).s
        ahead = np.minimum(s, length - s) * np.where(s < length / 2, 1, -1)
        assert np.all((ahead > 3.0 + SIZE / 2) | (ahead < -1.0 - SIZE / 2))


def test_yaw_follows_the_track(porto, samples):
    for obstacles in samples:
        heading = porto.centerline.project(obstacles[:, :2]).heading
        assert np.allclose(np.angle(np.exp(1j * (obstacles[:, 2] - heading))), 0, atol=0.15)


def test_squares_are_apart_and_always_leave_a_gap(porto, samples):
    for obstacles in samples:
        projection = porto.centerline.project(obstacles[:, :2])
        for i in range(len(obstacles)):
            others = np.delete(obstacles[:, :2], i, axis=0)
            assert np.all(np.linalg.norm(others - obstacles[i, :2], axis=1) >= SIZE * np.sqrt(2) - 1e-9)
            # Squares near each other along the line, together, still leave a passage of at least the car's width + 0.4 m.
            ds = np.abs((projection.s - projection.s[i] + porto.length / 2) % porto.length - porto.length / 2)
            near = np.sort(projection.offset[ds < SIZE + 0.58])
            w_left, w_right = porto.width_at(projection.s[i])
            gaps = np.concatenate([near - SIZE / 2, [w_left]]) - np.concatenate([[-w_right], near + SIZE / 2])
            assert gaps.max() >= 0.31 + 0.4 - 1e-9


def test_same_seed_same_obstacles_other_seed_others(porto, samples):
    again = sample_obstacles(porto, np.random.default_rng(3), 4, size=SIZE)
    np.testing.assert_array_equal(again, samples[3])
    assert not np.allclose(samples[3], samples[4])


# Digests of the layouts of seeds 0-29 (3 or 4 squares), rounded to a micrometre: every committed evaluation
# raced among these, so a faster draw must give exactly them.
LAYOUT_DIGESTS = {"porto": "f1a0a096819f8bd1", "narrow": "f29a65dd26ae2389"}


def test_layouts_are_those_the_committed_evaluations_raced_among(porto):
    layouts = [sample_obstacles(porto, np.random.default_rng(seed), 3 + seed % 2) for seed in range(30)]
    digest = hashlib.sha256(np.round(np.concatenate(layouts), 6).tobytes()).hexdigest()[:16]
    assert digest == LAYOUT_DIGESTS[porto.name]


def test_no_obstacles_and_bad_requests(porto):
    assert sample_obstacles(porto, np.random.default_rng(0), 0).shape == (0, 3)
    with pytest.raises(ValueError, match="count"):
        sample_obstacles(porto, np.random.default_rng(0), -1)


def _circle(width, wide_stretch=None):
    """A circle of radius 10 m, `width` wide; 1.6 m wide over `wide_stretch` metres of it, if given."""
    angle = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    half = np.full(len(angle), width / 2)
    if wide_stretch is not None:
        half[np.abs(angle - np.pi) * 10 < wide_stretch / 2] = 0.8
    return Track.from_centerline(np.column_stack([10 * np.cos(angle), 10 * np.sin(angle)]), half, half, name="circle")


def test_a_track_too_narrow_is_a_clear_error():
    narrow = _circle(1.0)
    with pytest.raises(ValueError, match="too narrow"):
        sample_obstacles(narrow, np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match="track 'circle' holds at most 0 obstacles of 0.6 m that leave the car a 0.71 m gap"):
        check_capacity(narrow, 3)


@pytest.mark.parametrize("width, fits", [(1.35, 0), (1.38, 4)])
def test_passable_places_are_found_on_a_track_barely_wide_enough(width, fits):
    # A 0.6 m square beside a 0.71 m gap needs 1.31 m, plus 0.05 m margin: 1.36 m; at 1.38 m it has 1 cm to move.
    track = _circle(width)
    assert obstacle_capacity(track, 4) == fits
    if fits:
        for seed in range(5):
            assert len(sample_obstacles(track, np.random.default_rng(seed), 4)) == 4


def test_capacity_names_the_largest_count_that_fits():
    # Only a 2.5 m stretch is wide enough: squares need 0.85 m between centres, so three fit.
    track = _circle(1.3, wide_stretch=2.5)
    assert obstacle_capacity(track, 10) == 3
    check_capacity(track, 3)
    with pytest.raises(ValueError, match="holds at most 3 obstacles"):
        check_capacity(track, 4)
    for seed in range(5):
        obstacles = sample_obstacles(track, np.random.default_rng(seed), 2)
        assert np.all(np.abs(np.angle(obstacles[:, 0] + 1j * obstacles[:, 1])) > np.pi - 0.2)


def test_the_task_is_refused_when_built_not_mid_training(tmp_path):
    from f1tenth_mj.envs import make_environment
    from f1tenth_mj.rewards import distance

    spec = trackgen.TrackSpec("thin_oval", trackgen.BUILTIN["oval_small"].control_points, width=1.3)
    path = trackgen.write_track(spec, tmp_path / "thin_oval" / "map.yaml").yaml_path
    with pytest.raises(ValueError, match="track 'thin_oval' holds at most 0 obstacles"):
        make_environment(distance, "centerline", track=str(path), simulator="kinematic", obstacles=True)
    make_environment(distance, "centerline", track=str(path), simulator="kinematic", obstacles=False)
