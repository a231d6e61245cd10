"""Checks run over every registered task, as dm_control's suite_test does."""

import dm_env
import numpy as np
import pytest

import tasks
from f1tenth_mj.envs import STATUS_KEYS
from f1tenth_mj.planners.modification import POLICY_KEYS

TRACK = "oval_small"
CASES = [(task, sim) for task in tasks.ALL_TASKS for sim in tasks.SIMULATORS]


def run_episode(env, policy, max_steps=400):
    timesteps = [env.reset()]
    while not timesteps[-1].last() and len(timesteps) <= max_steps:
        timesteps.append(env.step(policy(timesteps[-1])))
    return timesteps


def straight_on(timestep):
    return np.zeros(1, np.float32)


def test_registry_has_the_papers_six_signals():
    assert set(tasks.ALL_TASKS) == {
        "no_racing", "distance_centerline", "distance_mincurve", "cth_centerline", "cth_mincurve", "min_steering",
    }
    assert set(tasks.tagged("mincurve")) == {"distance_mincurve", "cth_mincurve"}


def test_unknown_task_and_simulator_are_refused():
    with pytest.raises(ValueError, match="unknown task 'fastest'"):
        tasks.load("fastest")
    with pytest.raises(ValueError, match="unknown simulator 'bullet'"):
        tasks.load("no_racing", simulator="bullet")


@pytest.mark.parametrize("task,simulator", CASES)
def test_observations_match_spec_and_are_finite(task, simulator):
    env = tasks.load(task, track=TRACK, simulator=simulator, seed=0)
    spec = env.observation_spec()
    assert tuple(spec) == POLICY_KEYS + STATUS_KEYS
    rng = np.random.default_rng(0)
    timesteps = run_episode(env, lambda _: rng.uniform(-1, 1, 1).astype(np.float32), max_steps=60)
    for timestep in timesteps:
        for key, value in timestep.observation.items():
            spec[key].validate(value)
            assert np.all(np.isfinite(value)), key
        assert timestep.first() or np.isfinite(timestep.reward)
    # Observations do not share memory between steps.
    assert timesteps[0].observation["ranges"] is not timesteps[1].observation["ranges"]


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_same_seed_same_episode_and_other_seeds_other_obstacles(simulator):
    def episode(seed):
        env = tasks.load("cth_mincurve", track=TRACK, simulator=simulator, seed=seed)
        rng = np.random.default_rng(1)
        steps = run_episode(env, lambda _: rng.uniform(-0.3, 0.3, 1).astype(np.float32), max_steps=40)
        return env.task.obstacle_positions.copy(), [t.observation for t in steps], [t.reward for t in steps[1:]]

    obstacles_a, observations_a, rewards_a = episode(3)
    obstacles_b, observations_b, rewards_b = episode(3)
    np.testing.assert_array_equal(obstacles_a, obstacles_b)
    assert rewards_a == rewards_b
    for a, b in zip(observations_a, observations_b):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    obstacles_c, _, _ = episode(4)
    assert obstacles_a.shape != obstacles_c.shape or not np.allclose(obstacles_a, obstacles_c)


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_a_crash_is_minus_one_and_terminal(simulator):
    env = tasks.load("distance_centerline", track=TRACK, simulator=simulator, obstacles=False, seed=0)
    timesteps = run_episode(env, lambda _: np.ones(1, np.float32))  # full left lock: into the wall
    last = timesteps[-1]
    assert last.step_type == dm_env.StepType.LAST
    assert last.observation["crashed"][0] == 1.0
    assert last.reward == -1.0 and last.discount == 0.0


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_a_completed_lap_is_plus_one_and_terminal(simulator):
    env = tasks.load("cth_centerline", track=TRACK, simulator=simulator, obstacles=False, seed=0)
    timesteps = run_episode(env, straight_on, max_steps=1000)
    last = timesteps[-1]
    assert last.observation["lap_complete"][0] == 1.0, "pure pursuit alone should finish the lap"
    assert last.reward == 1.0 and last.discount == 0.0
    assert last.observation["lap_time"][0] > 0
    # The lap is counted once: no other step reports it.
    assert sum(t.observation["lap_complete"][0] for t in timesteps) == 1.0


def test_the_time_limit_truncates():
    env = tasks.load("min_steering", track=TRACK, simulator="kinematic", obstacles=False, seed=0, time_limit=1.0)
    timesteps = run_episode(env, straight_on)
    assert len(timesteps) == 11  # the first step and ten decisions of 0.1 s
    assert timesteps[-1].last() and timesteps[-1].discount == 1.0
    assert timesteps[-1].observation["crashed"][0] == 0.0


def test_reward_is_the_signal_between_terminal_steps():
    env = tasks.load("min_steering", track=TRACK, simulator="kinematic", obstacles=False, seed=0)
    env.reset()
    timestep = env.step(np.full(1, 0.5, np.float32))
    steering_ref = env.task._steering_ref
    assert timestep.reward == pytest.approx(-0.01 * abs(steering_ref) / 0.4)
    assert timestep.reward < 0


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_torchrl_accepts_every_task(simulator):
    from torchrl.envs import DMControlWrapper
    from torchrl.envs.utils import check_env_specs

    for task in tasks.ALL_TASKS:
        check_env_specs(DMControlWrapper(tasks.load(task, track=TRACK, simulator=simulator, seed=0)))


def test_gymnasium_adapter_passes_env_checker():
    from gymnasium.utils.env_checker import check_env

    from f1tenth_mj.gym_adapter import GymRacingEnv

    env = GymRacingEnv(tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=0))
    check_env(env, skip_render_check=True)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)


def test_speed_rule_and_start_options_reach_the_task_and_bad_values_are_refused():
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", seed=0, speed_rule="steering")
    assert env.task.planner.speed_rule == "steering"
    timestep = env.reset()
    env.step(np.ones(1, np.float32))  # hard left
    speed_ref, steering_ref = env.physics._references
    pp_steering = timestep.observation["pp_steering"][0] * 0.4
    assert steering_ref == pytest.approx(min(pp_steering + 0.4, 0.4), abs=1e-6)
    # The speed follows the modified steering, not the racing line's speed.
    assert speed_ref == pytest.approx(env.task.planner.steering_speed(steering_ref))
    assert speed_ref != pytest.approx(timestep.observation["pp_speed"][0] * 7.0, abs=0.01)
    with pytest.raises(ValueError, match="unknown speed_rule 'fast'"):
        tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", speed_rule="fast")
    with pytest.raises(ValueError, match="unknown start 'pit'"):
        tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", start="pit")


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_random_starts_lie_on_the_center_line_at_rest_and_obstacles_stay_clear_of_them(simulator):
    from f1tenth_mj.sim.laps import arc_step

    env = tasks.load("cth_mincurve", track=TRACK, simulator=simulator, seed=5, start="random")
    line = env.task.course.track.centerline
    starts = []
    for _ in range(6):
        timestep = env.reset()
        state = env.physics.state
        projection = line.project(state.pose[:2])
        assert abs(projection.offset) < 0.02 and state.speed == 0.0
        assert abs(np.angle(np.exp(1j * (state.pose[2] - projection.heading)))) < 0.05
        assert not state.crashed and timestep.observation["progress"][0] == 0.0
        obstacle_s = line.project(env.task.obstacle_positions[:, :2]).s
        assert len(obstacle_s) >= 3
        # Clear of the start: nothing within the sampler's 3 m ahead or 1 m behind (plus half a square).
        assert np.all((arc_step(projection.s, obstacle_s, line.length) > 3.0) |
                      (arc_step(projection.s, obstacle_s, line.length) < -1.0))
        starts.append(projection.s)
    assert np.ptp(starts) > line.length / 4  # spread around the lap
    # The default still starts every episode on the start line.
    line_env = tasks.load("cth_mincurve", track=TRACK, simulator=simulator, seed=5)
    line_env.reset()
    np.testing.assert_allclose(line_env.physics.state.pose, env.task.course.track.start_pose, atol=1e-9)
