"""Non-finite and out-of-world states: each ends the episode as a flagged physics failure, never an exception,
with finite observations and the crash reward, in both simulators."""

import math

import numpy as np
import pytest

import tasks
from f1tenth_mj import rewards
from f1tenth_mj.envs import load_course
from f1tenth_mj.planners.modification import SPEED_RULES, ModificationPlanner
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig, in_world, world_bounds
from f1tenth_mj.sim.kinematic import BatchedKinematic
from f1tenth_mj.vehicle import VehicleParams

TRACK = "oval_small"
SIMULATORS = ("mujoco", "kinematic")
NON_FINITE = (math.nan, math.inf, -math.inf)


@pytest.fixture(scope="module")
def track():
    return load_course(TRACK).track


@pytest.fixture(scope="module", params=SIMULATORS)
def env(request):
    return tasks.load("distance_centerline", track=TRACK, simulator=request.param, obstacles=False, seed=0)


def _move_car(sim, x, y):
    """Put the car's centre of gravity at (x, y) behind the simulator's back, as a diverged or edited state would."""
    if hasattr(sim, "data"):
        root = sim.model.joint("car/chassis").qposadr[0]
        sim.data.qpos[root:root + 2] = x, y
    else:
        sim.batch._x[0, :2] = x, y


def _assert_flagged_failure(timestep):
    observation = timestep.observation
    assert timestep.last() and timestep.discount == 0.0
    assert observation["physics_failure"][0] == 1.0 and observation["lap_complete"][0] == 0.0
    assert timestep.reward == rewards.CRASH_REWARD
    for key, value in observation.items():
        assert np.all(np.isfinite(value)), key


def _drive(env, steps=3):
    """A reset and a few straight decisions, so that the car is moving when its state is spoilt."""
    env.reset()
    for _ in range(steps):
        timestep = env.step(np.zeros(1, np.float32))
    assert not timestep.last()


@pytest.mark.parametrize("action", NON_FINITE)
def test_a_non_finite_action_is_a_flagged_physics_failure(env, action):
    _drive(env)
    timestep = env.step(np.full(1, action, np.float32))
    _assert_flagged_failure(timestep)
    assert timestep.observation["crashed"][0] == 0.0


@pytest.mark.parametrize("value", NON_FINITE)
def test_a_non_finite_car_position_is_a_flagged_physics_failure(env, value):
    _drive(env)
    _move_car(env.physics.sim, value, 1.0)
    _assert_flagged_failure(env.step(np.zeros(1, np.float32)))


@pytest.mark.parametrize("distance", [1.0, 1e6, 1e10])
def test_a_car_out_of_the_world_is_a_flagged_physics_failure(env, track, distance):
    _drive(env)
    x_min, y_min, x_max, y_max = world_bounds(track)
    _move_car(env.physics.sim, x_max + distance, 0.5 * (y_min + y_max))
    _assert_flagged_failure(env.step(np.zeros(1, np.float32)))


def test_the_nearby_walls_take_non_finite_positions():
    sim = make_simulator("mujoco", load_course(TRACK).track)
    walls = sim.car._walls
    for x, y in [(math.nan, 0.0), (0.0, math.nan), (math.inf, -math.inf), (-1e300, 1e300)]:
        walls.update(sim.model, sim.data, x, y)  # the cell of an edge, or of NaN: no ValueError, no OverflowError


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_a_reset_outside_the_world_names_the_pose(track, simulator):
    sim = make_simulator(simulator, track)
    x_min, _, _, y_max = world_bounds(track)
    with pytest.raises(ValueError, match=r"pose \(-1000.0, 1.0, 0.0\) lies outside the map"):
        sim.reset(pose=(-1000.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="outside the map"):
        sim.reset(pose=(x_min + 1.0, y_max + 0.01, 0.0))
    assert not sim.reset().physics_failure


def test_the_world_is_the_map_image(track):
    grid = track.map
    x0, y0, _ = grid.origin
    rows, cols = grid.shape
    assert world_bounds(track) == pytest.approx((x0, y0, x0 + cols * grid.resolution, y0 + rows * grid.resolution))
    x, y = track.centerline.xy.T
    assert in_world(x, y, world_bounds(track)).all()
    x_min, y_min, x_max, y_max = world_bounds(track)
    outside = np.array([[x_min - 0.01, y_min], [x_max + 0.01, y_max], [x_min, y_max + 0.01], [math.nan, y_min]])
    assert not in_world(outside[:, 0], outside[:, 1], world_bounds(track)).any()


def test_a_point_crash_off_the_grid_stays_a_crash(track):
    """The paper code's crash test counts a car off the grid as crashed: that is not a physics failure."""
    sim = make_simulator("kinematic", track, config=SimConfig(collision="point"))
    sim.reset()
    _move_car(sim, world_bounds(track)[2] + 1.0, 0.0)
    state = sim.step(1.0, 0.0, 10)
    assert state.crashed and not state.physics_failure


def test_only_the_batched_car_out_of_the_world_fails(track):
    batch = BatchedKinematic(track, 3)
    batch._x[1, 0] = 1e10
    state = batch.step(1.0, 0.0, 10)
    assert state.physics_failure.tolist() == [False, True, False]
    assert not state.crashed.any() and np.isfinite(state.ranges).all() and np.isfinite(state.s).all()
    stopped = state.pose[1].copy()
    state = batch.step(1.0, 0.0, 10)
    assert state.physics_failure.tolist() == [False, True, False] and (state.speed[[0, 2]] > 0.5).all()
    assert np.array_equal(state.pose[1], stopped)


@pytest.mark.parametrize("speed_rule", SPEED_RULES)
def test_the_planner_turns_a_non_finite_action_into_nan_references(env, speed_rule):
    planner = ModificationPlanner(None, VehicleParams(), SimConfig(), speed_rule=speed_rule)
    state = env.physics.sim.reset()
    for action in NON_FINITE:
        speed, steering = planner.references((2.0, 0.1), np.array([action], np.float32), state)
        assert math.isnan(speed) and math.isnan(steering), action
    speed, steering = planner.references((2.0, 0.1), np.array([1e30], np.float32), state)
    assert steering == VehicleParams().max_steering and math.isfinite(speed)  # a finite action is still clipped
