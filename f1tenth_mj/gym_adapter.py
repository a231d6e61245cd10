"""The Gymnasium view of the tasks, for users coming from the gymnasium-based f1tenth_gym.

    import gymnasium as gym
    import f1tenth_mj.gym_adapter  # registers "f1tenth_mj/<task>-v0" for every task of tasks.ALL_TASKS

    env = gym.make("f1tenth_mj/cth_mincurve-v0", track="oval_small", simulator="kinematic", render_mode="rgb_array")

(`gym.make("f1tenth_mj.gym_adapter:f1tenth_mj/cth_mincurve-v0", ...)` imports it for you.) The observation is
the policy's input vector, `POLICY_KEYS` concatenated in order; the episode's outcome is in `info`.
"""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
from dm_control.rl import control

import tasks
from f1tenth_mj.envs import STATUS_KEYS
from f1tenth_mj.planners.modification import POLICY_KEYS, policy_vector

NAMESPACE = "f1tenth_mj"

OBSERVATION_BOUNDS = {
    "speed": (-1.0, 1.0),
    "steering": (-1.0, 1.0),
    "pp_speed": (0.0, 1.0),
    "pp_steering": (-1.0, 1.0),
    "ranges": (0.0, 1.0),
}
"""Range of each policy input: speeds over v_max (both simulators hold the car within -v_max and v_max, and the
racing line's speed profile within 0 and v_max), steering angles over delta_max, range readings over the range."""

FLAGS = ("crashed", "lap_complete", "physics_failure")
"""The entries of STATUS_KEYS that are true or false."""


def env_id(task: str) -> str:
    """The Gymnasium id of a task: "f1tenth_mj/<task>-v0"."""
    return f"{NAMESPACE}/{task}-v0"


def has_display() -> bool:
    """Whether a window can open here (Linux needs an X or Wayland display; other systems have one)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class GymRacingEnv(gym.Env):
    """A task as a Gymnasium env: observation the policy inputs concatenated (POLICY_KEYS order), action the
    steering correction in [-1, 1], info the episode's outcome (STATUS_KEYS); terminated on a crash, a physics
    failure or a completed lap, truncated at the task's time limit.

    task: a task name (loaded with tasks.load(task, **load_options): track, simulator, obstacles, seed, ...)
    or a dm_control environment of one. render_mode "rgb_array" returns (height, width, 3) images from
    `camera` ("chase", "top" or "both": width doubled); "human", offered where a display exists, shows the
    scene in MuJoCo's viewer at every step.
    """

    metadata = {"render_modes": ["rgb_array", "human"] if has_display() else ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str | control.Environment = "cth_mincurve", render_mode: str | None = None,
                 camera: str = "chase", width: int = 640, height: int = 480, **load_options):
        if render_mode == "human" and not has_display():
            raise ValueError("render_mode 'human' needs a display (DISPLAY is not set); use render_mode='rgb_array'")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}")
        if isinstance(task, str):
            self.env = tasks.load(task, **load_options)
        elif load_options:
            raise ValueError(f"options {sorted(load_options)} are for a task name, not for a loaded environment")
        else:
            self.env = task
        self.render_mode = render_mode
        self.camera, self.width, self.height = camera, width, height
        self._viewer = None
        self._ended = True  # until the first reset
        # One step is one planner decision.
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.env.control_timestep())}

        obs_spec = self.env.observation_spec()
        sizes = [int(np.prod(obs_spec[key].shape)) for key in POLICY_KEYS]
        low = np.concatenate([np.full(n, OBSERVATION_BOUNDS[key][0]) for key, n in zip(POLICY_KEYS, sizes)])
        high = np.concatenate([np.full(n, OBSERVATION_BOUNDS[key][1]) for key, n in zip(POLICY_KEYS, sizes)])
        self.observation_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        action_spec = self.env.action_spec()
        self.action_space = gym.spaces.Box(
            np.float32(action_spec.minimum), np.float32(action_spec.maximum), shape=action_spec.shape, dtype=np.float32
        )

    def _split(self, observation):
        flat = policy_vector(observation)
        # The MuJoCo car's wheel angle, read from its joints, can pass the steering limit by a hair (4e-5 of it
        # seen): the space holds the limits themselves.
        flat = np.clip(flat, self.observation_space.low, self.observation_space.high)
        info = {key: float(observation[key][0]) for key in STATUS_KEYS}
        info.update((key, info[key] > 0.5) for key in FLAGS)
        return flat, info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            # All of the task's randomness comes from its RandomState; reseeded in place, as others hold it.
            self.env.task.random.seed(seed)
        result = self._split(self.env.reset().observation)
        self._ended = False
        if self.render_mode == "human":
            self._show()
        return result

    def step(self, action):
        if self._ended:
            # dm_env would start a new episode here, with neither reward nor a seed of the user's choosing.
            raise gym.error.ResetNeeded("the episode has ended (or not begun): call reset() before step()")
        timestep = self.env.step(np.asarray(action, np.float32))
        self._ended = timestep.last()
        observation, info = self._split(timestep.observation)
        terminated = timestep.last() and timestep.discount == 0.0
        truncated = timestep.last() and not terminated
        if self.render_mode == "human":
            self._show()
        return observation, float(timestep.reward), bool(terminated), bool(truncated), info

    def render(self):
        """The scene as an image (render_mode "rgb_array"); None otherwise ("human" shows every step itself)."""
        if self.render_mode == "rgb_array":
            return self.env.physics.render(self.height, self.width, camera_id=self.camera)
        if self.render_mode == "human":
            self._show()
        return None

    def _show(self):
        import mujoco.viewer  # noqa: PLC0415  (a window: only for render_mode "human")

        model, data = self.env.physics.scene()
        if self._viewer is None:
            self._viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
        self._viewer.sync()

    def close(self):
        self.env.physics.free()
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self._ended = True  # until the first reset


def register_envs() -> tuple[str, ...]:
    """Registers every task with Gymnasium (kept if already there); returns their ids."""
    for task in tasks.ALL_TASKS:
        if env_id(task) not in gym.registry:
            gym.register(env_id(task), entry_point=f"{__name__}:GymRacingEnv", kwargs={"task": task})
    return tuple(env_id(task) for task in tasks.ALL_TASKS)


ENV_IDS = register_envs()
"""The Gymnasium ids of the tasks, registered on import."""
