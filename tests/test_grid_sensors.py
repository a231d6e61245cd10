"""The paper code's point crash test and ray march on a hand-made grid, and in both simulators."""

import numpy as np
import pytest

from f1tenth_mj.maps import save_map
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.sim.grid_sensors import GridSensor
from f1tenth_mj.track import load_track

RES = 0.05


@pytest.fixture
def walled(tmp_path):
    """A 5 m x 5 m grid, free for x < 2.0 m and occupied from there on (row 0 at the top)."""
    free = np.ones((100, 100), dtype=bool)
    free[:, 40:] = False
    return save_map(tmp_path / "wall.yaml", free, RES)


def test_points_crash_within_the_clearance_of_a_wall_off_the_grid_or_in_an_obstacle(walled):
    sensor = GridSensor(walled, clearance=0.1, obstacle_size=0.5)
    # Cell centres 1.975 (0.05 m from the wall's first cell centre) and 1.925 (0.1 m: not within).
    assert sensor.blocked(np.array([[1.96, 2.5], [2.3, 2.5], [-0.01, 2.5], [1.0, 5.2]])).all()
    assert not sensor.blocked(np.array([[1.93, 2.5], [1.0, 1.0]])).any()
    sensor.set_obstacles([[1.0, 1.0, np.pi / 4]])  # a diamond: its corners lie along the axes
    assert sensor.blocked(np.array([[1.0, 1.3], [1.34, 1.0]])).all()
    assert not sensor.blocked(np.array([[1.2, 1.2], [1.0, 1.36]])).any()


def test_the_ray_march_reads_the_first_blocked_sample_by_its_definition(walled):
    sensor = GridSensor(walled, clearance=0.1, obstacle_size=0.5)
    angles = np.array([0.0, np.pi / 2, np.pi])
    # From x = 0.55 straight at the wall, samples lie at 0.55 + 0.2 (j + 1): j = 6 (x = 1.95) is the first
    # within 0.1 m of it, so the reading is 6 / 20 of 4 m. Up (y): nothing within 4 m, the last index, 19 / 20.
    # Backwards (-x): j = 2 (x = -0.05) is off the grid.
    ranges = sensor.march([[0.55, 0.5, 0.0]], angles, max_range=4.0, steps=20)
    np.testing.assert_allclose(ranges, [[4.0 * 6 / 20, 4.0 * 19 / 20, 4.0 * 2 / 20]])
    sensor.set_obstacles([[1.1, 0.5, 0.0]])  # a square over x 0.85..1.35: j = 1 (x = 0.95) is the first inside
    assert sensor.march([[0.55, 0.5, 0.0]], angles, 4.0, 20)[0, 0] == pytest.approx(4.0 * 1 / 20)


def _crash(sim):
    """The state where full left lock at 2 m/s ends, into the wall."""
    state = sim.reset()
    for _ in range(300):
        state = sim.step(2.0, 0.4)
        if state.crashed:
            break
    return state


@pytest.mark.parametrize("simulator", ["kinematic", "mujoco"])
def test_both_simulators_use_the_point_test_and_the_march_when_asked(simulator):
    track = load_track("oval_small")
    config = SimConfig(collision="point", range_finder="march")
    sim = make_simulator(simulator, track, config=config)
    state = sim.reset()
    # Readings on the march's grid of 0.2 m; the same as a sensor's own march from the same pose.
    sensor = GridSensor(track.map, 0.1, config.obstacle_size)
    assert np.allclose(state.ranges / 0.2, np.round(state.ranges / 0.2))
    np.testing.assert_allclose(state.ranges, sensor.march(state.pose, config.beam_angles, 4.0, 20)[0])
    assert not np.allclose(state.ranges, make_simulator(simulator, track).reset().ranges)
    crash = _crash(sim)
    footprint_crash = _crash(make_simulator(simulator, track))
    assert crash.crashed and footprint_crash.crashed
    if simulator == "kinematic":
        # The point crashes once it is within 0.1 m of an occupied cell: later than the car's body would.
        assert sensor.blocked(crash.pose[:2]) and crash.time > footprint_crash.time
    with pytest.raises(ValueError, match="unknown collision 'ghost'"):
        SimConfig(collision="ghost")
    with pytest.raises(ValueError, match="unknown range_finder 'sonar'"):
        SimConfig(range_finder="sonar")


def test_one_point_at_a_time_agrees_with_the_arrays(walled):
    sensor = GridSensor(walled, clearance=0.1, obstacle_size=0.5)
    sensor.set_obstacles([[1.0, 1.0, 0.3], [3.0, 3.0, 0.0]])
    points = np.random.default_rng(0).uniform(-0.5, 5.5, (3000, 2))
    many = sensor.blocked(points)
    assert 0.2 < many.mean() < 0.9
    np.testing.assert_array_equal(many, [sensor.blocked_point(x, y) for x, y in points])
