"""A thin Gymnasium view of a racing task, for users coming from the gymnasium-based f1tenth_gym."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from dm_control.rl import control

from f1tenth_mj.envs import STATUS_KEYS
from f1tenth_mj.planners.modification import POLICY_KEYS


class GymRacingEnv(gym.Env):
    """Observation: the policy inputs concatenated; info: the episode status; terminated on crash or lap."""

    metadata = {"render_modes": []}

    def __init__(self, env: control.Environment):
        self.env = env
        obs_spec = env.observation_spec()
        size = sum(int(np.prod(obs_spec[key].shape)) for key in POLICY_KEYS)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        action_spec = env.action_spec()
        self.action_space = gym.spaces.Box(
            np.float32(action_spec.minimum), np.float32(action_spec.maximum), shape=action_spec.shape, dtype=np.float32
        )

    def _split(self, observation):
        flat = np.concatenate([np.asarray(observation[key], np.float32).ravel() for key in POLICY_KEYS])
        info = {key: float(observation[key][0]) for key in STATUS_KEYS}
        return flat, info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            # All of the task's randomness comes from its RandomState, as dm_control seeds it.
            self.env.task._random = np.random.RandomState(seed)
        return self._split(self.env.reset().observation)

    def step(self, action):
        timestep = self.env.step(np.asarray(action, np.float32))
        observation, info = self._split(timestep.observation)
        terminated = timestep.last() and timestep.discount == 0.0
        truncated = timestep.last() and not terminated
        return observation, float(timestep.reward), bool(terminated), bool(truncated), info
