"""The presets: each builds, differs from the others as declared, and the paper code's pieces behave as defined."""

import dataclasses

import numpy as np
import pytest

import tasks
from f1tenth_mj.envs import load_course
from f1tenth_mj.planners.modification import ModificationPlanner
from f1tenth_mj.planners.pure_pursuit import PurePursuit
from f1tenth_mj.planners.waypoint_follower import WaypointFollower, Waypoints
from f1tenth_mj.presets import PRESETS, Preset, get_preset
from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.sim.obstacles import sample_waypoint_obstacles
from f1tenth_mj.vehicle import VehicleParams

TRACK = "oval_small"


def _state(pose=(0.0, 0.0, 0.0), speed=0.0, steering=0.0) -> SimState:
    return SimState(time=0.0, pose=np.asarray(pose, float), speed=speed, lateral_speed=0.0, yaw_rate=0.0,
                    steering=steering, slip_angle=0.0, ranges=np.zeros(10), s=0.0, lateral_offset=0.0,
                    heading_error=0.0, progress=0.0, laps=0, lap_times=(), crashed=False, physics_failure=False)


def test_the_registry_and_its_errors():
    assert set(PRESETS) == {"testbed", "paper_text", "paper_code"}
    assert get_preset("testbed") == Preset("testbed")  # today's defaults, field by field
    with pytest.raises(ValueError, match="unknown preset 'arcade'"):
        get_preset("arcade")
    with pytest.raises(ValueError, match="unknown follower 'line'"):
        Preset("x", follower="line")
    with pytest.raises(ValueError, match="lookahead must be positive, got -1"):
        get_preset("testbed", {"lookahead": -1})
    with pytest.raises(ValueError, match="speed_scale must be positive, got 0"):
        get_preset("testbed", {"speed_scale": 0})
    with pytest.raises(ValueError, match="lookahead_time 0.3 is pure pursuit's"):
        get_preset("paper_code", {"lookahead_time": 0.3})
    with pytest.raises(ValueError, match="unknown preset 'arcade'"):
        tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", preset="arcade")


def test_presets_differ_as_declared():
    testbed, text, code = (PRESETS[name] for name in ("testbed", "paper_text", "paper_code"))
    differences = {name: {f.name for f in dataclasses.fields(Preset)
                          if getattr(PRESETS[name], f.name) != getattr(testbed, f.name)} - {"name"}
                   for name in PRESETS}
    assert differences["testbed"] == set()
    assert differences["paper_text"] == {"obstacle_min_gap"}
    assert differences["paper_code"] == {"vehicle", "sim", "follower", "lookahead", "speed_scale", "speed_rule",
                                         "obstacle_rule", "range_noise", "lap_rule", "time_limit"}
    assert code.vehicle.wheelbase == pytest.approx(0.328) and code.vehicle.max_accel == 8.0
    assert (code.sim.collision, code.sim.range_finder, code.sim.obstacle_size) == ("point", "march", 0.55)
    # The sensor the paper states is every preset's: 10 beams over 180 degrees to 4 m; 3-4 squares of 0.6 m.
    for preset in (testbed, text, code):
        assert (preset.sim.num_beams, preset.sim.fov, preset.sim.max_range) == (10, np.pi, 4.0)
    assert (text.sim.num_obstacles, text.sim.obstacle_size) == ((3, 4), 0.6)
    assert code.to_dict()["sim"]["collision"] == "point"


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_builds_a_task_that_runs(name):
    preset = PRESETS[name]
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=1, preset=name)
    task = env.task
    assert task.preset is preset and env.physics.sim.config == preset.sim
    follower = task.planner.path_follower
    assert isinstance(follower, WaypointFollower if preset.follower == "waypoints" else PurePursuit)
    assert task.planner.speed_rule == preset.speed_rule
    assert task.time_limit == (preset.time_limit or 3.0 * task.course.mincurve.lap_time + 5.0)
    timestep = env.reset()
    for _ in range(20):
        if timestep.last():
            break
        timestep = env.step(np.zeros(1, np.float32))
    for value in timestep.observation.values():
        assert np.all(np.isfinite(value))


def test_testbed_is_the_default_and_unchanged():
    def episode(**kw):
        env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=3, **kw)
        env.reset()
        return env.task.obstacle_positions.copy(), [env.step(np.full(1, 0.1, np.float32)).reward for _ in range(10)]

    default, testbed = episode(), episode(preset="testbed")
    np.testing.assert_array_equal(default[0], testbed[0])
    assert default[1] == testbed[1]
    # A keyword still overrides the preset's choice.
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", preset="paper_code", speed_rule="raceline",
                     num_beams=20)
    assert env.task.planner.speed_rule == "raceline" and env.physics.sim.config.num_beams == 20
    assert env.physics.sim.config.collision == "point"


def test_the_waypoint_follower_steers_to_the_start_of_the_nearest_segment():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 1.0], [2.0, 2.0]])
    follower = WaypointFollower(Waypoints(xy, np.full(5, 4.0), closed=False), wheelbase=0.33, lookahead=1.5,
                                speed_scale=0.9, grip=0.523)
    # Beside segment 1 (from (1, 0)), 0.2 m to its left: the target (1, 0) lies 0.2 m to the car's right.
    speed, steering = follower(_state((1.5, 0.2, 0.0)))
    assert follower.nearest_segment((1.5, 0.2)) == 1 and speed == pytest.approx(3.6)
    assert steering == pytest.approx(np.arctan(2 * 0.33 * -0.2 / 1.5**2))
    # Fast, the steering is held to the friction limit at the faster of the planned and the car's speed.
    _, steering = follower(_state((1.5, 1.0, 0.0), speed=6.0))
    assert steering == pytest.approx(-np.arctan(0.523 * 9.81 * 0.33 / 36.0))
    # An open path has no segment from the last waypoint back to the first.
    assert follower.nearest_segment((1.0, 1.9)) != 4


def test_the_lateral_accel_rule_caps_the_speed_only_when_the_agent_steers_harder():
    params = VehicleParams(plan_grip=0.523)
    planner = ModificationPlanner(lambda s: (5.0, 0.1), params, SimConfig(), speed_rule="lateral_accel")
    state = _state(speed=4.0, steering=0.05)
    assert planner.references((5.0, 0.1), [-0.1], state) == pytest.approx((5.0, 0.1 - 0.04))
    speed, steering = planner.references((5.0, 0.1), [0.5], state)
    yaw_rate = 4.0 / params.wheelbase * np.tan(0.3)
    assert steering == pytest.approx(0.3) and speed == pytest.approx(0.5 * 0.523 * 9.81 / yaw_rate)
    with pytest.raises(ValueError, match="needs the car's state"):
        planner.references((5.0, 0.1), [0.5])


def test_the_paper_obstacle_rule_keeps_one_to_six_squares_on_the_path():
    n = 38
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    waypoints = np.c_[10 + 4 * np.cos(t), 10 + 3 * np.sin(t)]
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(2000):
        squares = sample_waypoint_obstacles(waypoints, rng, size=0.55, first=3)
        counts.append(len(squares))
        corners = squares[:, :2] - 0.275
        index = np.argmin(np.hypot(*(waypoints[None] - corners[:, None]).transpose(2, 0, 1)), axis=1)
        np.testing.assert_allclose(waypoints[index], corners, atol=1e-12)  # lower-left corner on a waypoint
        steps = (index - 3) % n  # counted from the start waypoint: never within 5 of it
        assert np.all((steps >= 5) & (steps < n - 5)) and np.all(np.diff(np.sort(steps)) > 4)
        assert np.all(squares[:, 2] == 0.0)
    counts = np.array(counts)
    assert counts.min() >= 1 and counts.max() <= 6
    assert counts.mean() == pytest.approx(2.73, abs=0.1)  # the authors' Porto path: 2.78 over 1000 laps


def test_paper_obstacles_snap_to_grid_cells_and_stay_clear_of_a_random_start():
    course = load_course(TRACK, PRESETS["paper_code"].vehicle)
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=2, preset="paper_code", start="random")
    grid = course.track.map
    for _ in range(5):
        env.reset()
        squares = env.task.obstacle_positions
        corners = squares[:, :2] - 0.275
        np.testing.assert_allclose(corners / grid.resolution, np.round(corners / grid.resolution), atol=1e-6)
        assert not env.physics.state.crashed
        assert np.all(np.hypot(*(squares[:, :2] - env.task.start_pose[:2]).T) > 1.0)


def test_the_near_start_lap_rule_and_range_noise():
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=0, preset="paper_code", obstacles=False)
    task = env.task
    first = env.reset().observation["ranges"]
    # The range noise: the march's readings (multiples of 1/20) plus Gaussian noise of 0.01.
    assert 0.002 < np.std(first * 20 - np.round(first * 20)) / 20 < 0.03
    state = env.physics.state
    assert not task._lap_complete(state)  # at the start, but before 5 s
    later = dataclasses.replace(state, time=5.2)
    assert task._lap_complete(later) and task._lap_time(later) == 5.2
    away = dataclasses.replace(later, pose=state.pose + np.array([0.7, 0.0, 0.0]))
    task._xy_before = away.pose[:2] + np.array([0.3, 0.0])  # the step before, from further away
    assert not task._lap_complete(away)
    # A step that passes the start within the radius between two decisions completes the lap too.
    task._xy_before = state.pose[:2] - np.array([0.5, 0.3])
    assert task._lap_complete(dataclasses.replace(later, pose=state.pose + np.array([0.5, -0.3, 0.0])))


def test_the_paper_codes_point_car_is_refused_by_mujoco():
    # Its centre of gravity sits on the rear axle: a MuJoCo car built so could not load its front wheels.
    with pytest.raises(ValueError, match="centre of gravity between its axles"):
        tasks.load("cth_mincurve", track=TRACK, simulator="mujoco", preset="paper_code")


def test_a_rung_between_presets_changes_only_what_it_names_and_trains_and_evaluates_as_declared():
    from f1tenth_mj.rl.config import EnvConfig, TrainConfig

    changes = {"obstacle_rule": "passable", "sim.num_obstacles": [3, 4], "vehicle.max_accel": 5.0}
    rung = get_preset("paper_code", changes)
    code = PRESETS["paper_code"]
    assert (rung.obstacle_rule, rung.sim.num_obstacles, rung.vehicle.max_accel) == ("passable", (3, 4), 5.0)
    assert dataclasses.replace(rung, obstacle_rule=code.obstacle_rule, sim=code.sim, vehicle=code.vehicle) == code
    for bad in ({"sim.no_such_field": 1}, {"colour": "red"}, {"name": "testbed"}):
        with pytest.raises(ValueError, match="unknown preset setting"):
            get_preset("paper_code", bad)
    # A run records the changes in config.json; its task (and so its evaluation) is built with them.
    config = TrainConfig.from_dict(TrainConfig(env=EnvConfig(preset="paper_code", preset_changes=changes)).to_dict())
    env = tasks.load("cth_mincurve", **{**config.env.task_options(), "track": TRACK, "simulator": "kinematic"})
    assert env.task.preset == rung and env.physics.sim.config.num_obstacles == (3, 4)


def test_range_proximity_reads_near_ranges_spread_and_is_refused_with_range_noise():
    ranges = np.array([0.25, 0.3, 0.35, 2.0, 4.0])
    planner = ModificationPlanner(lambda state: (1.0, 0.0), VehicleParams(), SimConfig(num_beams=5), range_proximity=0.25)
    read = planner.observe(dataclasses.replace(_state(), ranges=ranges), (1.0, 0.0))["ranges"]
    np.testing.assert_allclose(read, 0.25 / (ranges + 0.25), rtol=1e-6)
    assert read[0] == pytest.approx(0.5)
    # 5 cm at a close pass reads three times as far apart as in r / max_range (0.0125).
    assert read[1] - read[2] > 3 * 0.05 / 4.0
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=0,
                     preset=get_preset("testbed", {"range_proximity": 0.25}))
    observed = env.reset().observation["ranges"]
    np.testing.assert_allclose(observed, 0.25 / (env.physics.state.ranges + 0.25), rtol=1e-6)
    with pytest.raises(ValueError, match="range_noise 0.04 .* needs range_proximity 0"):
        get_preset("paper_code", {"range_proximity": 0.25})
    with pytest.raises(ValueError, match="range_proximity must be >= 0 m, got -1"):
        Preset("x", range_proximity=-1)


def test_a_crash_is_rewarded_by_the_presets_crash_reward_and_a_positive_one_is_refused():
    for crash_reward in (-1.0, -5.0):
        env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=0, obstacles=False,
                         preset=get_preset("testbed", {"crash_reward": crash_reward}))
        env.reset()
        for _ in range(100):
            timestep = env.step(np.ones(1, np.float32))  # full lock to one side: into a wall
            if timestep.last():
                break
        assert env.physics.state.crashed and timestep.discount == 0.0 and timestep.reward == crash_reward
    assert PRESETS["testbed"].crash_reward == -1.0  # the paper's
    for bad in (1, float("nan"), -1e9, "x"):
        with pytest.raises(ValueError, match=r"crash_reward must be a number in \(-1e6, 0\], got "):
            get_preset("testbed", {"crash_reward": bad})
