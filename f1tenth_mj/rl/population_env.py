"""A population's tasks as one TorchRL environment: member k drives its own dm_control task.

The tasks are the reference (`tasks.load`), so a member sees exactly the transitions its task gives alone;
this env only stacks them (batch size (members,)) and reads the policy inputs in `POLICY_KEYS` order, without
the per-call cost of DMControlWrapper and its transforms. Each member's episode k is seeded from
(seed, k), as `factories.EpisodeSeededWrapper` seeds a single task, so an episode starts the same way whatever
ran before it; a member's running episode is rebuilt on resume by replaying its actions (`restore`). With
`privileged`, each member's `RacingTask.privileged_observation` follows its policy vector in "observation", for
critics that are told what the range finder may not show (the actors read the policy vector alone).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from dm_control.rl import control
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from f1tenth_mj.envs import PRIVILEGED_DIM, STATUS_KEYS, reseed
from f1tenth_mj.planners.modification import policy_vector


class PopulationEnv(EnvBase):
    """Members' dm_control tasks stepped in lock-step; a finished member is reset by TorchRL's partial reset."""

    def __init__(self, envs: Sequence[control.Environment], seeds: Sequence[int], first_episodes: Sequence[int],
                 privileged: bool = False):
        if not len(envs) == len(seeds) == len(first_episodes) or not envs:
            raise ValueError(f"need one seed and first episode per env, got {len(envs)} envs, {len(seeds)} seeds")
        members = len(envs)
        super().__init__(batch_size=torch.Size([members]))
        self.envs, self.seeds = list(envs), [int(s) for s in seeds]
        self.episodes = [int(e) - 1 for e in first_episodes]  # index of each member's running episode
        self.episode_actions: list[list[float]] = [[] for _ in envs]
        obs_dim = policy_vector(self.envs[0].task.get_observation(self.envs[0].physics)).size
        action_dim = self.envs[0].action_spec().shape[0]
        self._status = np.zeros((members, len(STATUS_KEYS)), np.float32)
        self.policy_dim = obs_dim  # "observation"'s leading entries: what a policy reads
        self.privileged = privileged
        if privileged:
            obs_dim += PRIVILEGED_DIM
        self._observation = np.zeros((members, obs_dim), np.float32)
        self.observation_spec = Composite(
            observation=Unbounded((members, obs_dim)),
            **{key: Unbounded((members, 1)) for key in STATUS_KEYS},
            shape=(members,),
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(members, action_dim))
        self.reward_spec = Unbounded((members, 1))
        flag = Categorical(2, (members, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(members,))

    def _read(self, k: int, observation) -> None:
        self._observation[k, : self.policy_dim] = policy_vector(observation)
        if self.privileged:
            self._observation[k, self.policy_dim :] = self.envs[k].task.privileged_observation(self.envs[k].physics)
        self._status[k] = [observation[key][0] for key in STATUS_KEYS]

    def _output(self, **extra) -> TensorDictBase:
        out = {"observation": torch.from_numpy(self._observation.copy())}
        out.update({key: torch.from_numpy(self._status[:, i : i + 1].copy()) for i, key in enumerate(STATUS_KEYS)})
        return TensorDict({**out, **extra}, batch_size=self.batch_size)

    def _reset_member(self, k: int) -> None:
        self.episodes[k] += 1
        self.episode_actions[k] = []
        reseed(self.envs[k].task.random, np.random.SeedSequence([self.seeds[k], self.episodes[k]]))
        self._read(k, self.envs[k].reset().observation)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        members = range(len(self.envs)) if mask is None else torch.nonzero(mask.reshape(-1)).reshape(-1).tolist()
        for k in members:
            self._reset_member(k)
        none = torch.zeros(len(self.envs), 1, dtype=torch.bool)
        return self._output(done=none, terminated=none.clone(), truncated=none.clone())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").numpy()
        members = len(self.envs)
        reward = np.zeros((members, 1), np.float32)
        terminated, truncated = np.zeros((members, 1), bool), np.zeros((members, 1), bool)
        for k, env in enumerate(self.envs):
            step = env.step(actions[k])
            self.episode_actions[k].append(actions[k].tolist())
            self._read(k, step.observation)
            reward[k] = step.reward
            if step.last():
                terminated[k] = step.discount == 0.0
                truncated[k] = not terminated[k]
        done = terminated | truncated
        return self._output(
            reward=torch.from_numpy(reward),
            done=torch.from_numpy(done),
            terminated=torch.from_numpy(terminated),
            truncated=torch.from_numpy(truncated),
        )

    def _set_seed(self, seed: int | None) -> None:
        """Seeds are per member and per episode (the constructor's); a global seed has nothing to set."""

    def current(self) -> TensorDictBase:
        """The members' current observations (after restore), as a reset would give them."""
        none = torch.zeros(len(self.envs), 1, dtype=torch.bool)
        return self._output(done=none, terminated=none.clone(), truncated=none.clone())

    def member_state(self, k: int) -> dict[str, Any]:
        """What rebuilds member k's running episode: its index and the actions taken in it so far."""
        return {"episode": self.episodes[k], "actions": [list(a) for a in self.episode_actions[k]]}

    def restore(self, k: int, state: dict[str, Any]) -> None:
        """Rebuild member k's running episode by replaying its actions from the episode's seeded start."""
        self.episodes[k] = int(state["episode"]) - 1
        self._reset_member(k)
        for action in state["actions"]:
            step = self.envs[k].step(np.asarray(action, np.float32))
            self.episode_actions[k].append(list(action))
            self._read(k, step.observation)
            if step.last():
                raise ValueError(f"member {k}: replaying episode {state['episode']} ended early; the simulator is not deterministic")
