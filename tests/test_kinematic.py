"""The kinematic bicycle model: its motion, crashes, laps, failures, and batched == single."""

import math

import numpy as np
import pytest

from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.sim.kinematic import BatchedKinematic, KinematicSim, kinematic_step
from f1tenth_mj.track import load_track
from f1tenth_mj.vehicle import VehicleParams
from conftest import REAL_MAPS

PARAMS = VehicleParams()


@pytest.fixture(scope="module")
def porto():
    return load_track(REAL_MAPS["porto"])


@pytest.fixture(scope="module")
def sim(porto):
    return KinematicSim(porto)


def _run(x, refs, steps, dt=0.01):
    states = []
    for _ in range(steps):
        x = kinematic_step(*x, *refs, PARAMS, dt)
        states.append(x)
    return np.array(states)


def test_straight_line_speed_tracking():
    states = _run((0.0, 0.0, 0.5, 0.0, 0.0), (0.5, 0.0), 300)
    # Unclipped, the speed loop is a first-order lag: u_n = ref (1 - (1 - gain dt)^n).
    n = np.arange(1, 301)
    np.testing.assert_allclose(states[:, 3], 0.5 * (1 - (1 - 0.1) ** n), atol=1e-12)
    travelled = np.cumsum(states[:, 3]) * 0.01
    np.testing.assert_allclose(states[:, 0], travelled * math.cos(0.5), atol=1e-12)
    np.testing.assert_allclose(states[:, 1], travelled * math.sin(0.5), atol=1e-12)
    assert np.all(states[:, 2] == 0.5)


def test_acceleration_and_steering_rate_limits():
    states = _run((0.0, 0.0, 0.0, 0.0, 0.0), (7.0, 0.4), 3)
    np.testing.assert_allclose(states[:, 3], PARAMS.max_accel * 0.01 * np.arange(1, 4))
    np.testing.assert_allclose(states[:, 4], PARAMS.max_steering_rate * 0.01 * np.arange(1, 4))


@pytest.mark.parametrize("delta", [0.1, 0.25, 0.4])
def test_steady_state_turning_radius(delta):
    xy = _run((0.0, 0.0, 0.0, 1.0, delta), (1.0, delta), 1000)[:, :2]
    # The centre of gravity circles at R = sqrt(lr^2 + (L / tan delta)^2): fit x^2 + y^2 + a x + b y + c = 0.
    (a, b, c), *_ = np.linalg.lstsq(np.column_stack([xy, np.ones(len(xy))]), -(xy**2).sum(axis=1), rcond=None)
    center = -0.5 * np.array([a, b])
    expected = math.hypot(PARAMS.lr, PARAMS.wheelbase / math.tan(delta))
    np.testing.assert_allclose(np.linalg.norm(xy - center, axis=1), expected, rtol=1e-9)


def test_reset_state(sim, porto):
    state = sim.reset()
    np.testing.assert_allclose(state.pose, porto.start_pose)
    assert state.speed == 0 and state.steering == 0 and state.time == 0
    assert state.s == pytest.approx(0.0, abs=1e-9) or state.s == pytest.approx(porto.length, abs=1e-9)
    assert state.ranges.shape == (10,) and not state.crashed and not state.physics_failure


def _follow(sim, porto, state, speed, steps=10):
    """A pure-pursuit step toward the center line 1 m ahead."""
    target = porto.centerline.point_at(state.s + 1.0)
    dx, dy = target - state.pose[:2]
    alpha = math.atan2(dy, dx) - state.pose[2]
    steering = math.atan(2 * PARAMS.wheelbase * math.sin(alpha) / math.hypot(dx, dy))
    return sim.step(speed, steering, steps)


def test_a_lap_around_porto_counts_once(sim, porto):
    state = sim.reset()
    while state.laps == 0 and state.time < 20:
        state = _follow(sim, porto, state, 4.0)
    assert not state.crashed and state.laps == 1
    assert state.progress == pytest.approx(porto.length, abs=0.5)
    assert len(state.lap_times) == 1 and state.lap_times[0] == pytest.approx(state.time)


def test_driving_into_the_wall_is_a_crash(sim, porto):
    x, y, yaw = porto.start_pose
    state = sim.reset((x, y, yaw + math.pi / 2))
    distance = state.ranges[len(state.ranges) // 2]
    for _ in range(300):
        state = sim.step(3.0, 0.0)
        if state.crashed:
            break
    assert state.crashed
    # The nose (half a length ahead of the centre of gravity) has just reached the wall.
    travelled = math.hypot(*(state.pose[:2] - (x, y)))
    assert travelled == pytest.approx(distance - PARAMS.length / 2, abs=0.04)
    # Once crashed, the car stays put.
    assert np.array_equal(sim.step(3.0, 0.0).pose, state.pose)


def test_an_obstacle_ahead_is_a_crash(sim, porto):
    ahead = porto.centerline.point_at(1.5)
    state = sim.reset(obstacles=[[*ahead, 0.0]])
    assert state.ranges[3:7].min() < 1.5
    for _ in range(100):
        state = sim.step(2.0, 0.0)
    assert state.crashed
    assert not sim.reset().crashed


def test_a_crash_margin_makes_a_near_pass_a_crash(porto):
    x, y, yaw = porto.start_pose
    # A square 5 cm beside the body: clear of the body, inside a 10 cm margin.
    offset = PARAMS.width / 2 + 0.05 + SimConfig().obstacle_size / 2
    square = [[x - offset * math.sin(yaw), y + offset * math.cos(yaw), yaw]]
    assert not KinematicSim(porto).reset(obstacles=square).crashed
    assert KinematicSim(porto, config=SimConfig(crash_margin=0.1)).reset(obstacles=square).crashed
    assert not KinematicSim(porto, config=SimConfig(crash_margin=0.04)).reset(obstacles=square).crashed
    with pytest.raises(ValueError, match="crash_margin 0.1 needs the footprint"):
        SimConfig(crash_margin=0.1, collision="point")
    with pytest.raises(ValueError, match="crash_margin must be"):
        SimConfig(crash_margin=-0.1)


def test_nan_reference_is_a_physics_failure(sim):
    sim.reset()
    state = sim.step(float("nan"), 0.0)
    assert state.physics_failure and not state.crashed
    assert sim.step(1.0, 0.0).physics_failure
    assert not sim.reset().physics_failure


def test_same_actions_same_trajectory(porto):
    runs = []
    for _ in range(2):
        sim = make_simulator("kinematic", porto)
        rng = np.random.default_rng(7)
        poses = [sim.step(rng.uniform(0, 3), rng.uniform(-0.1, 0.1), 5).pose for _ in range(30)]
        runs.append(np.array(poses))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_batched_equals_single(porto):
    config = SimConfig(num_beams=15, fov=1.5 * np.pi)
    batch = BatchedKinematic(porto, 3, config=config)
    single = KinematicSim(porto, config=config)
    x, y, yaw = porto.start_pose
    poses = np.array([[x, y, yaw], [x, y, yaw + 0.2], [x, y, yaw + math.pi / 2]])
    speeds, steers = np.array([2.0, 3.0, 1.5]), np.array([0.05, -0.1, 0.0])
    batch.reset(poses)
    for _ in range(20):
        batch_state = batch.step(speeds, steers, 5)
    for i in range(3):
        single.reset(poses[i])
        for _ in range(20):
            state = single.step(speeds[i], steers[i], 5)
        car = batch_state.car(i)
        # One car runs on Python floats (math), many on numpy arrays: the same to rounding.
        np.testing.assert_allclose(car.pose, state.pose, rtol=0, atol=1e-9)
        np.testing.assert_allclose(car.ranges, state.ranges, atol=1e-12)
        assert car.crashed == state.crashed
        # One car is projected by the single-point search, many by the batch search: the same to rounding.
        assert car.progress == pytest.approx(state.progress, abs=1e-9)
        assert abs((car.s - state.s + porto.length / 2) % porto.length - porto.length / 2) < 1e-9
    assert batch_state.crashed[2] and not batch_state.crashed.all()


def test_a_car_placed_with_another_cars_motion_drives_on_as_it_would(porto):
    """What the search oracle relies on: a copy reset to a car's pose, speed and steering has the same future."""
    car, copy = KinematicSim(porto), BatchedKinematic(porto, 2)
    car.reset()
    for _ in range(8):
        state = car.step(3.0, 0.15, 5)
    placed = copy.reset(poses=state.pose, motion=(state.speed, state.steering))
    assert placed.speed.tolist() == [state.speed] * 2 and placed.steering.tolist() == [state.steering] * 2
    for _ in range(6):
        state, predicted = car.step(3.5, -0.1, 5), copy.step(3.5, -0.1, 5)
    np.testing.assert_allclose(predicted.pose, [state.pose] * 2, rtol=0, atol=1e-9)
    assert copy.reset(poses=state.pose).speed.tolist() == [0.0, 0.0]  # without motion: at rest


def test_batched_partial_reset(porto):
    batch = BatchedKinematic(porto, 4)
    batch.step(np.full(4, 2.0), np.zeros(4), 20)
    state = batch.reset(cars=[1])
    assert state.time[1] == 0 and np.all(state.time[[0, 2, 3]] > 0)
    np.testing.assert_allclose(state.pose[1], porto.start_pose)


def test_unknown_simulator_name(porto):
    with pytest.raises(ValueError, match="kinematic"):
        make_simulator("bullet", porto)
