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


def _episode_steps(rewards, ends):
    """Consecutive transitions of one member: step i goes from observation i to i + 1 with rewards[i];
    ends[i] is "", "crash" (terminated) or "limit" (truncated); an episode after an end starts at a new
    observation (offset by 100), as a reset does."""
    obs, rows = 0.0, []
    for reward, end in zip(rewards, ends):
        rows.append((obs, obs + 1, reward, end == "crash", end == "limit"))
        obs = obs + 100 if end else obs + 1
    n = len(rows)
    column = lambda i: torch.tensor([r[i] for r in rows])  # noqa: E731
    return TensorDict(
        {
            "observation": column(0)[:, None].expand(n, OBS_DIM).clone(),
            "action": torch.zeros(n, 1),
            "next": {
                "observation": column(1)[:, None].expand(n, OBS_DIM).clone(),
                "reward": column(2)[:, None].float(),
                "terminated": column(3)[:, None],
                "truncated": column(4)[:, None],
                "done": (column(3) | column(4))[:, None],
            },
        },
        batch_size=[n],
    )


def _stored(steps, capacity, keep=None):
    buffer = PopulationReplay(members=1, capacity=capacity, seed=0)
    for i in range(steps.shape[0]):
        buffer.extend(steps[i : i + 1], keep=torch.tensor([True if keep is None else keep[i]]))
    return buffer


def _sample_all(buffer, n_step, gamma):
    """Every stored transition as an n-step sample, by its starting observation."""
    batch = buffer.sample(2000, n_step=n_step, gamma=gamma)[0]
    return {float(batch["observation"][i, 0]): batch[i] for i in range(batch.shape[0])}


def test_n_step_returns_stop_at_the_episode_end_and_the_newest_transition():
    gamma = 0.5
    steps = _episode_steps([1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0], ["", "", "crash", "", "limit", "", ""])
    samples = _sample_all(_stored(steps, capacity=20), n_step=3, gamma=gamma)
    first = samples[0.0]  # 0 -> 3 ends in the crash after three rewards: no bootstrap
    assert first["next", "reward"].item() == 1 + 0.5 * 2 + 0.25 * 4
    assert first["steps_to_next_obs"].item() == 3 and first["next", "terminated"].item()
    assert first["next", "observation"][0].item() == 3.0
    second = samples[1.0]  # the crash cuts it to two steps
    assert second["next", "reward"].item() == 2 + 0.5 * 4 and second["steps_to_next_obs"].item() == 2
    new_episode = samples[102.0]  # truncated after two steps: bootstraps from the last observation with gamma**2
    assert new_episode["next", "reward"].item() == 8 + 0.5 * 16 and new_episode["steps_to_next_obs"].item() == 2
    assert new_episode["next", "truncated"].item() and not new_episode["next", "terminated"].item()
    assert new_episode["next", "observation"][0].item() == 104.0
    newest = samples[204.0]  # nothing stored after it yet: its one step
    assert newest["steps_to_next_obs"].item() == 1 and newest["next", "reward"].item() == 64.0
    assert samples[203.0]["steps_to_next_obs"].item() == 2


def test_n_step_returns_follow_the_ring_and_skip_a_dropped_transition():
    gamma = 0.9
    steps = _episode_steps([1.0] * 9, [""] * 9)
    # The transition from 6 is dropped (as a physics failure is), so 5's chain stops there; capacity 6 holds
    # the last six kept (2-5, then 7 and 8 over the oldest), so 7's follower and 5's are across the ring's end.
    keep = [True] * 6 + [False] + [True] * 2
    samples = _sample_all(_stored(steps, capacity=6, keep=keep), n_step=3, gamma=gamma)
    assert sorted(samples) == [2.0, 3.0, 4.0, 5.0, 7.0, 8.0]
    assert samples[3.0]["steps_to_next_obs"].item() == 3  # 3 -> 6 through the wrapped ring
    assert samples[3.0]["next", "reward"].item() == pytest.approx(1 + gamma + gamma**2)
    assert samples[4.0]["steps_to_next_obs"].item() == 2 and samples[5.0]["steps_to_next_obs"].item() == 1
    assert samples[7.0]["steps_to_next_obs"].item() == 2 and samples[8.0]["steps_to_next_obs"].item() == 1


def test_one_step_sampling_draws_the_stored_transitions_unchanged():
    steps = _episode_steps([1.0, 2.0, 4.0], ["", "", ""])
    plain, n_step = _stored(steps, capacity=5).sample(50), _stored(steps, capacity=5).sample(50, n_step=1, gamma=0.5)
    assert "steps_to_next_obs" not in plain.keys()
    assert (plain == n_step).all()


def test_td3_target_discounts_an_n_step_sample_by_gamma_to_its_steps():
    loss = _loss()
    batch = _transitions(terminated=[False, False], truncated=[False, False])
    batch["steps_to_next_obs"] = torch.tensor([[1.0], [3.0]])
    _, info = loss.value_loss(batch)
    gamma = OptimConfig().gamma
    target, next_value = info["target_value"], info["next_state_value"]
    torch.testing.assert_close(target[0], 0.25 + gamma * next_value[0])
    torch.testing.assert_close(target[1], 0.25 + gamma**3 * next_value[1])
