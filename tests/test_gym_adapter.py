"""The Gymnasium ids of the tasks and the MuJoCo camera views of a task's physics (dm_control's render)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import f1tenth_mj.gym_adapter as gym_adapter
import tasks
from f1tenth_mj.envs import STATUS_KEYS

TRACK = "oval_small"


def _make(task="cth_mincurve", simulator="kinematic", **kwargs):
    return gym.make(gym_adapter.env_id(task), track=TRACK, simulator=simulator, **kwargs)


def test_every_task_has_a_gymnasium_id():
    assert gym_adapter.ENV_IDS == tuple(f"f1tenth_mj/{task}-v0" for task in tasks.ALL_TASKS)
    for task in tasks.ALL_TASKS:
        env = _make(task, obstacles=False)
        assert env.unwrapped.env.task.reward_fn is tasks.load(task, track=TRACK, simulator="kinematic").task.reward_fn
        env.close()


def test_env_checker_passes_without_a_warning():
    env = _make(render_mode="rgb_array", width=64, height=48)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # +/-inf bounds, observations outside the space, a bad render: all warn
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("simulator", tasks.SIMULATORS)
def test_the_bounds_hold_the_policy_inputs_and_the_outcome_is_in_info(simulator):
    env = _make(simulator=simulator, obstacles=False)
    dm_env = env.unwrapped.env
    rng = np.random.default_rng(0)
    outcomes = set()
    for episode, scale in enumerate((0.0, 1.0, 1.0)):  # pure pursuit's lap, then hard random steering
        observation, info = env.reset(seed=episode)
        done = False
        while not done:
            # The task's own inputs, before the adapter clips them: within the bounds but for a hair.
            raw = dm_env.task.get_observation(dm_env.physics)
            for key, (low, high) in gym_adapter.OBSERVATION_BOUNDS.items():
                assert low - 1e-3 <= raw[key].min() and raw[key].max() <= high + 1e-3, (key, raw[key])
            observation, reward, terminated, truncated, info = env.step(rng.uniform(-scale, scale, 1).astype(np.float32))
            done = terminated or truncated
        assert set(info) == set(STATUS_KEYS)
        assert all(isinstance(info[key], bool) for key in ("crashed", "lap_complete", "physics_failure"))
        outcomes.add("lap" if info["lap_complete"] else "crash" if info["crashed"] else "other")
        if info["lap_complete"]:
            assert terminated and info["lap_time"] > 0 and info["progress"] >= 1.0
        if info["crashed"]:
            assert terminated and info["lap_time"] == 0.0
    assert outcomes == {"lap", "crash"}
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(np.zeros(1, np.float32))
    # The policy's inputs only: speed, steering, pure pursuit's speed and steering, the 10 ranges.
    assert env.observation_space.shape == (14,)
    env.close()


def test_the_kinematic_car_is_drawn_where_the_mujoco_car_is():
    images = {}
    for simulator in tasks.SIMULATORS:
        env = _make(simulator=simulator, render_mode="rgb_array", camera="top", width=96, height=64)
        env.reset(seed=3)
        images[simulator] = env.render().astype(float)
        env.close()
    assert images["kinematic"].shape == (64, 96, 3)
    # Same start pose and the same seeded obstacles: the two pictures agree (up to the car's suspension).
    assert np.abs(images["kinematic"] - images["mujoco"]).mean() < 2.0


def test_physics_render_shows_the_obstacles_and_follows_the_car():
    env = tasks.load("no_racing", track=TRACK, simulator="kinematic", seed=3)
    bare = tasks.load("no_racing", track=TRACK, simulator="kinematic", obstacles=False, seed=3)
    env.reset(), bare.reset()
    with_obstacles, without = env.physics.render(128, 192, camera_id="top"), bare.physics.render(128, 192, camera_id="top")
    assert len(env.task.obstacle_positions) >= 3
    # The same picture but for the obstacles' squares.
    assert (np.abs(with_obstacles.astype(int) - without).max(axis=2) > 50).sum() >= 3 * 4
    chase = env.physics.render(48, 64)  # dm_control's order: height, width
    assert chase.shape == (48, 64, 3) and chase.dtype == np.uint8 and chase.std() > 10
    assert env.physics.render(48, 64, camera_id="both").shape == (48, 128, 3)
    for _ in range(10):
        env.step(np.zeros(1, np.float32))
    moved = env.physics.render(128, 192, camera_id="top")
    assert (np.abs(moved.astype(int) - with_obstacles).max(axis=2) > 50).sum() >= 4
    with pytest.raises(ValueError, match="'side'"):
        env.physics.render(48, 64, camera_id="side")
    env.physics.free()


def test_human_rendering_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(gym_adapter.sys, "platform", "linux")
    with pytest.raises(ValueError, match="needs a display"):
        gym_adapter.GymRacingEnv("cth_mincurve", render_mode="human", track=TRACK, simulator="kinematic")
    with pytest.raises(ValueError, match="'video'"):
        gym_adapter.GymRacingEnv("cth_mincurve", render_mode="video", track=TRACK, simulator="kinematic")


def test_a_vector_of_tasks_through_gymnasium_make_vec():
    """Gymnasium's vector API over the registered ids: one task per sub-env, each seeded on its own."""
    envs = gym.make_vec("f1tenth_mj/cth_mincurve-v0", num_envs=2, vectorization_mode="sync",
                              track="oval_small", simulator="kinematic")
    observations, info = envs.reset(seed=3)
    assert observations.shape == (2, 14) and info["crashed"].shape == (2,)
    for _ in range(5):
        observations, rewards, terminated, truncated, info = envs.step(np.zeros((2, 1), np.float32))
    assert np.all(np.isfinite(observations)) and rewards.shape == (2,)
    envs.close()
