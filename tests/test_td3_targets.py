"""Terminal handling of the training: crash and lap end without bootstrap, the time limit bootstraps,
physics failures never reach the replay buffer."""

import collections

import numpy as np
import pytest
import torch
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs
from tensordict import TensorDict

from f1tenth_mj.planners.modification import POLICY_KEYS
from f1tenth_mj.rl.config import NetworkConfig, OptimConfig
from f1tenth_mj.rl.factories import BUFFER_KEYS, make_actor, make_critic, make_loss_module, wrap_environment
from f1tenth_mj.rl.replay import PopulationReplay

OBS_DIM = 14


class _Outcome(base.Task):
    """Stand-in task of the task contract whose first step ends the episode with a chosen outcome."""

    def __init__(self, outcome: str):
        super().__init__(random=0)
        self.outcome = outcome
        self.stepped = False

    def initialize_episode(self, physics):
        self.stepped = False

    def action_spec(self, physics):
        return specs.BoundedArray((1,), np.float32, -1.0, 1.0)

    def before_step(self, action, physics):
        self.stepped = True

    def get_observation(self, physics):
        flag = lambda name: np.array([self.stepped and self.outcome == name], np.float32)  # noqa: E731
        obs = collections.OrderedDict((key, np.zeros(1, np.float32)) for key in POLICY_KEYS[:-1])
        obs["ranges"] = np.ones(OBS_DIM - 4, np.float32)
        for name in ("crashed", "lap_complete", "physics_failure", "lap_time", "progress"):
            obs[name] = flag(name)
        return obs

    def get_reward(self, physics):
        return {"crashed": -1.0, "lap_complete": 1.0, "physics_failure": -1.0}.get(self.outcome, 0.0)

    def get_termination(self, physics):
        # Like the racing tasks, the task ends its own episodes: discount 1 for the time limit, 0 otherwise.
        if self.stepped:
            return 1.0 if self.outcome == "time_limit" else 0.0
        return None


def _stand_in(outcome: str) -> control.Environment:
    physics = mujoco.Physics.from_xml_string("<mujoco><option timestep='0.1'/><worldbody/></mujoco>")
    return control.Environment(physics, _Outcome(outcome), control_timestep=0.1)


@pytest.mark.parametrize(
    "outcome, terminated, truncated",
    [("crashed", True, False), ("lap_complete", True, False), ("physics_failure", True, False), ("time_limit", False, True)],
)
def test_wrapper_maps_discount_to_terminated_or_truncated(outcome, terminated, truncated):
    env = wrap_environment(_stand_in(outcome), seed=0)
    step = env.rand_step(env.reset())["next"]
    assert step["done"].item()
    assert step["terminated"].item() is terminated
    assert step["truncated"].item() is truncated
    assert step["observation"].shape == (OBS_DIM,)


def _loss():
    torch.manual_seed(0)
    network = NetworkConfig(hidden_sizes=(16, 16))
    loss, _ = make_loss_module(OptimConfig(), make_actor(OBS_DIM, 1, network), make_critic(OBS_DIM, 1, network))
    return loss


def _transitions(terminated, truncated):
    n = len(terminated)
    terminated = torch.tensor(terminated).unsqueeze(-1)
    truncated = torch.tensor(truncated).unsqueeze(-1)
    return TensorDict(
        {
            "observation": torch.ones(n, OBS_DIM),
            "action": torch.zeros(n, 1),
            "next": {
                "observation": torch.full((n, OBS_DIM), 0.5),
                "reward": torch.full((n, 1), 0.25),
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            },
        },
        batch_size=[n],
    )


def test_td3_target_bootstraps_through_truncation_only():
    loss = _loss()
    batch = _transitions(terminated=[True, False, False], truncated=[False, True, False])
    _, info = loss.value_loss(batch)
    gamma = OptimConfig().gamma
    target, next_value = info["target_value"], info["next_state_value"]
    assert next_value.abs().min() > 1e-6  # the bootstrap term is visible when present
    torch.testing.assert_close(target[0], torch.tensor(0.25))  # crash / lap: reward only
    torch.testing.assert_close(target[1], 0.25 + gamma * next_value[1])  # time limit: bootstrap
    torch.testing.assert_close(target[2], 0.25 + gamma * next_value[2])  # mid-episode


def test_physics_failure_transitions_are_not_stored():
    """Three members step at once; the one whose step ended in a physics failure stores nothing."""
    step = _transitions(terminated=[False, False, True], truncated=[False, False, False])
    step["next", "physics_failure"] = torch.tensor([[0.0], [0.0], [1.0]])
    step["next", "lap_time"] = torch.zeros(3, 1)
    buffer = PopulationReplay(members=3, capacity=10, seed=0)
    buffer.extend(step.select(*BUFFER_KEYS), keep=step["next", "physics_failure"].reshape(-1) < 0.5)
    assert buffer.sizes.tolist() == [1, 1, 0]
    assert "lap_time" not in buffer.member_state(0)["transitions"]["next"]
