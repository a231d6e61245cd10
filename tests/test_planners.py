"""Pure pursuit and Follow-the-Gap: their geometry, and closed loops in both simulators."""

import numpy as np
import pytest

from conftest import REAL_MAPS
from f1tenth_mj.evaluation import benchmark
from f1tenth_mj.line import ClosedLine
from f1tenth_mj.envs import load_course
from f1tenth_mj.plan.raceline import Raceline
from f1tenth_mj.planners.follow_the_gap import FollowTheGap
from f1tenth_mj.planners.pure_pursuit import PurePursuit
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.track import load_track
from f1tenth_mj.vehicle import VehicleParams

PARAMS = VehicleParams()
TRACKS = {name: name for name in ("oval_small", "hairpins", "long_circuit")} | {"porto": str(REAL_MAPS["porto"])}


def _state(pose=(0.0, 0.0, 0.0), ranges=None) -> SimState:
    return SimState(time=0.0, pose=np.asarray(pose, float), speed=0.0, lateral_speed=0.0, yaw_rate=0.0,
                    steering=0.0, slip_angle=0.0, ranges=np.asarray(ranges if ranges is not None else []),
                    s=0.0, lateral_offset=0.0, heading_error=0.0, progress=0.0, laps=0, lap_times=(),
                    crashed=False, physics_failure=False)


def _circle_raceline(radius=10.0, speed=3.0) -> Raceline:
    t = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    line = ClosedLine(radius * np.c_[np.cos(t), np.sin(t)])
    return Raceline(line, np.full(len(line), speed), np.zeros(len(line)))


def test_pure_pursuit_steers_on_the_arc_to_the_look_ahead_point():
    radius = 10.0
    follower = PurePursuit(_circle_raceline(radius), PARAMS.wheelbase, lookahead=1.0, speed_scale=0.5)
    # On the circle, heading along it: the arc through the look-ahead point is the circle itself.
    speed, steering = follower(_state((radius, 0.0, np.pi / 2)))
    assert speed == pytest.approx(1.5)
    assert steering == pytest.approx(np.arctan(PARAMS.wheelbase / radius), rel=0.02)
    # Outside the circle the car turns in harder; inside, less.
    assert follower(_state((radius + 0.3, 0.0, np.pi / 2)))[1] > steering
    assert follower(_state((radius - 0.3, 0.0, np.pi / 2)))[1] < steering
    # Pointing at the centre, the goal lies square to the right: the command saturates.
    assert follower(_state((radius, 0.0, np.pi)))[1] == pytest.approx(-follower.max_steering)
    with pytest.raises(ValueError, match="lookahead"):
        PurePursuit(_circle_raceline(), PARAMS.wheelbase, lookahead=0.0)


def test_a_timed_look_ahead_is_the_planned_speeds_reach_never_shorter_than_the_fixed_one():
    offset = _state((10.5, 0.0, np.pi / 2))  # 0.5 m outside the circle, parallel to it: steered back in
    for speed, reach in ((3.0, 1.5), (1.0, 1.0)):  # 0.5 s at 3 m/s is 1.5 m; at 1 m/s, the 1.0 m floor holds
        timed = PurePursuit(_circle_raceline(speed=speed), PARAMS.wheelbase, lookahead=1.0, lookahead_time=0.5)
        fixed = PurePursuit(_circle_raceline(speed=speed), PARAMS.wheelbase, lookahead=reach)
        assert timed(offset) == pytest.approx(fixed(offset))
    # The longer reach pulls the offset car back to the line less.
    assert PurePursuit(_circle_raceline(speed=3.0), PARAMS.wheelbase, lookahead_time=0.5)(offset)[1] < \
        PurePursuit(_circle_raceline(speed=3.0), PARAMS.wheelbase)(offset)[1]
    with pytest.raises(ValueError, match="lookahead_time must be >= 0 s, got -0.1"):
        PurePursuit(_circle_raceline(), PARAMS.wheelbase, lookahead_time=-0.1)


def _drive(sim, planner, every: int, laps: int, time_limit: float):
    state = sim.reset()
    while state.laps < laps and not (state.crashed or state.physics_failure) and state.time < time_limit:
        state = sim.step(*planner(state), n_steps=every)
    return state


@pytest.mark.parametrize("track", list(TRACKS))
@pytest.mark.parametrize("simulator", ["kinematic", "mujoco"])
def test_pure_pursuit_drives_clean_laps_near_the_planned_time(track, simulator):
    # The benchmarks' course (racing line planned at the car's plan_grip), followed at the planner rate.
    course = load_course(TRACKS[track], PARAMS)
    raceline = course.mincurve
    follower = PurePursuit(raceline, PARAMS.wheelbase, lookahead=1.0, max_steering=PARAMS.max_steering)
    sim = make_simulator(simulator, course.track, PARAMS)
    state = _drive(sim, follower, every=sim.config.planner_every, laps=2, time_limit=3 * raceline.lap_time)
    assert not state.crashed and not state.physics_failure and state.laps == 2
    if simulator == "kinematic":
        # The second lap starts at speed, as the plan's closed profile does.
        assert state.lap_times[1] == pytest.approx(raceline.lap_time, rel=0.10)


def test_follow_the_gap_steers_into_the_widest_gap():
    config = SimConfig(num_beams=9, fov=np.pi)
    planner = FollowTheGap(config, PARAMS)
    # Walls close on the right, open on the left: steer left.
    ranges = np.array([0.5, 0.6, 0.8, 1.0, 2.0, 3.5, 4.0, 4.0, 3.0])
    speed, steering = planner(_state(ranges=ranges))
    assert steering > 0
    # The mirror image steers right by the same amount.
    assert planner(_state(ranges=ranges[::-1]))[1] == pytest.approx(-steering)
    # Open road ahead: straight on, fast; walls all round: slow.
    open_road = np.array([1.0, 1.5, 3.0, 4.0, 4.0, 4.0, 3.0, 1.5, 1.0])
    speed, steering = planner(_state(ranges=open_road))
    assert steering == 0.0 and speed > 4.5
    assert planner(_state(ranges=np.full(9, 0.5)))[0] < 2.0
    with pytest.raises(ValueError, match="ranges"):
        planner(_state(ranges=np.ones(4)))
    with pytest.raises(ValueError, match="smoothing"):
        FollowTheGap(config, PARAMS, smoothing=1.0)


def test_follow_the_gap_passes_an_obstacle_on_the_free_side():
    config = SimConfig(num_beams=9, fov=np.pi)
    planner = FollowTheGap(config, PARAMS)
    # A corridor with a post 2 m ahead, a little left of centre: the ±22.5 degree beams see the walls far off,
    # the centre beam the post. The wider side is the right.
    ranges = np.array([0.75, 0.98, 1.96, 4.0, 2.0, 4.0, 1.7, 0.85, 0.65])
    free = planner.free_distances(planner.obstacle_points(ranges))
    assert free[np.abs(planner.headings) < 0.05].max() < 2.0  # the post's bubble blocks straight ahead
    speed, steering = planner(_state(ranges=ranges))
    assert steering < 0
    # Straight ahead is blocked within 2 m: no faster than stopping there allows.
    assert speed < np.sqrt(2 * planner.brake_share * PARAMS.max_decel * 2.0)


def test_follow_the_gap_laps_the_small_track_with_more_beams():
    config = SimConfig(num_beams=61)
    track = load_track("oval_small")
    state = _drive(make_simulator("kinematic", track, PARAMS, config), FollowTheGap(config, PARAMS),
                   every=config.planner_every, laps=1, time_limit=40.0)
    assert not state.crashed and state.laps == 1


@pytest.mark.parametrize("simulator", ["kinematic", "mujoco"])
def test_follow_the_gap_completes_most_laps_with_obstacles_on_the_small_track(simulator):
    # 3-4 obstacles of 0.6 m on a 1.5 m wide track; the paper's Follow-the-Gap completes 84 % on Porto.
    setup = benchmark.Setup("follow_the_gap", "oval_small", simulator, obstacles=True, seed=0)
    episodes = benchmark.evaluate(setup, laps=20, workers=1)
    assert all(e.num_obstacles >= 3 for e in episodes)
    assert sum(e.outcome == "completed" for e in episodes) >= 14


def _modification_planner(speed_rule, **kw):
    from f1tenth_mj.planners.modification import ModificationPlanner

    follower = lambda state: (5.0, 0.1)  # noqa: E731  (a fixed follower: the planner's rule alone is tested)
    return ModificationPlanner(follower, PARAMS, SimConfig(), speed_rule=speed_rule, **kw)


def test_the_steering_speed_rule_slows_the_car_in_proportion_to_the_modified_steering():
    raceline = _modification_planner("raceline")
    assert raceline.references((5.0, 0.1), [0.5]) == pytest.approx((5.0, 0.1 + 0.5 * PARAMS.max_steering))
    rule = _modification_planner("steering", v_max_planner=6.0, f_s=0.9)
    mu = PARAMS.plan_grip * PARAMS.friction
    for action in (0.5, -0.9):
        speed, steering = rule.references((5.0, 0.1), [action])
        assert steering == pytest.approx(np.clip(0.1 + action * PARAMS.max_steering, -0.4, 0.4))
        expected = min(6.0, 0.9 * np.sqrt(mu * 9.81 * PARAMS.wheelbase / np.tan(abs(steering))))
        assert speed == pytest.approx(expected)
        assert speed < 5.0  # these turns are tighter than the racing line allows at its speed
    # Straight ahead the planner's cap holds; the rule is symmetric in the steering's sign.
    assert rule.references((5.0, 0.0), [0.0])[0] == 6.0
    assert rule.references((0.0, 0.2), [0.0])[0] == pytest.approx(rule.references((0.0, -0.2), [0.0])[0])
    assert _modification_planner("steering", v_max_planner=3.0).references((5.0, 0.0), [0.0])[0] == 3.0


def test_unknown_speed_rules_and_bad_planner_settings_are_refused():
    with pytest.raises(ValueError, match="unknown speed_rule 'fast'"):
        _modification_planner("fast")
    with pytest.raises(ValueError, match="f_s must be positive"):
        _modification_planner("steering", f_s=0.0)


def test_the_mirror_layout_gives_the_policy_vector_of_the_mirrored_world(tmp_path):
    """A car on a random grid, and the same car on the grid flipped top to bottom (its pose, steering and
    the square beside it mirrored): mirror_layout turns the first car's network input into the second's."""
    from f1tenth_mj.maps import save_map
    from f1tenth_mj.planners.modification import mirror_layout
    from f1tenth_mj.sim.grid_sensors import GridSensor

    free = np.random.default_rng(0).random((80, 80)) > 0.03
    height = 80 * 0.05
    config = SimConfig(num_beams=60, max_range=3.0)
    vectors = []
    for grid, pose, square, sign in (
        (free, (1.93, 1.37, 0.4), (2.6, 1.9, 0.3), 1.0),
        (free[::-1], (1.93, height - 1.37, -0.4), (2.6, height - 1.9, -0.3), -1.0),
    ):
        sensor = GridSensor(save_map(tmp_path / f"grid{sign:+.0f}.yaml", grid, 0.05), clearance=0.0, obstacle_size=0.5)
        sensor.set_obstacles([square])
        ranges = sensor.march([pose], config.beam_angles, config.max_range, 60)[0] / config.max_range
        vectors.append(np.concatenate([[0.5, sign * 0.3, 0.6, sign * -0.2], ranges]).astype(np.float32))
    assert not np.allclose(vectors[0][4:], vectors[0][:3:-1])  # the scene is not symmetric itself
    order, signs = mirror_layout(len(vectors[0]))
    np.testing.assert_array_equal(vectors[0][order] * signs, vectors[1])
    with pytest.raises(ValueError, match="got 4 entries"):
        mirror_layout(4)
