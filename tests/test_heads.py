"""Agents of several heads (network.heads): one car driven by the median of its heads' actions, every head drawn
as its own seed and trained on the car's transitions, saved in one checkpoint that resumes exactly and evaluates
as the same median."""

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, NetworkConfig, OptimConfig, TrainConfig
from f1tenth_mj.rl.factories import make_population_loss
from f1tenth_mj.rl.train import HEAD_SEED_STRIDE, train_population

NET = NetworkConfig(hidden_sizes=(32, 32), heads=3)


def _config(steps: int, seed: int = 2, heads: int = 3, noise: float = 0.3) -> TrainConfig:
    return TrainConfig(
        env=EnvConfig(task="cth_mincurve", simulator="kinematic", seed=seed),
        collector=CollectorConfig(steps=steps, warmup_steps=30, warmup_policy="actor"),
        network=dataclasses.replace(NET, heads=heads),
        optim=OptimConfig(batch_size=16, exploration_kind="ou", exploration_noise=noise),
        logging=LoggingConfig(checkpoint_every=40, log_every=20, progress_bar=False),
    )


def _actions(policy_networks, observations: torch.Tensor) -> torch.Tensor:
    """Each head's action (heads, n, action) on observations (n, obs) from a checkpoint's head states."""
    loss, _ = make_population_loss(OptimConfig(), NET, [0] * len(policy_networks), observations.shape[-1], 1)
    from f1tenth_mj.rl.ensemble import stack_loss_states

    loss.load_state_dict(stack_loss_states([part["loss"] for part in policy_networks]))
    with torch.no_grad():
        td = TensorDict(observation=observations.expand(len(policy_networks), *observations.shape),
                        batch_size=[len(policy_networks), len(observations)])
        return loss.actor_network(td)["action"]


def test_heads_start_as_their_seeds_and_drive_the_car_by_their_median(tmp_path):
    # Within the warm-up no update moves a network, so every stored action is the heads' median, noise-free.
    train_population([_config(29, noise=0.0)], [tmp_path / "run"])
    state = checkpoint.load_checkpoint(checkpoint.checkpoint_path(tmp_path / "run", 29))
    parts = checkpoint.head_states(state)
    assert len(parts) == 3 and state["meta"]["heads"] == 3
    for j, part in enumerate(parts):
        alone, _ = make_population_loss(OptimConfig(), NET, [2 + HEAD_SEED_STRIDE * j], state["meta"]["obs_dim"], 1)
        for key, value in alone.state_dict().items():
            torch.testing.assert_close(part["loss"][key], value.select(1 if "qvalue" in key else 0, 0)
                                       if value.dim() > 1 else value, rtol=0, atol=0)
    transitions = torch.load(checkpoint.replay_path(tmp_path / "run", 29), weights_only=True)["transitions"]
    actions = _actions(parts, transitions["observation"])
    assert (actions.std(0) > 1e-3).all()  # three different heads: the median is not any one of them throughout
    torch.testing.assert_close(transitions["action"], actions.median(0).values, rtol=0, atol=1e-6)


def test_an_agent_of_heads_resumes_exactly_and_evaluates_as_their_median(tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    train_population([_config(80)], [whole])
    train_population([_config(40)], [cut])
    train_population([_config(80)], [cut], resume=True)
    for name in ("episodes.csv", "updates.csv"):
        assert (whole / name).read_text() == (cut / name).read_text()
    a = checkpoint.load_checkpoint(checkpoint.checkpoint_path(whole, 80))
    b = checkpoint.load_checkpoint(checkpoint.checkpoint_path(cut, 80))
    for part_a, part_b in zip(checkpoint.head_states(a), checkpoint.head_states(b), strict=True):
        for key, value in part_a["loss"].items():
            torch.testing.assert_close(part_b["loss"][key], value, rtol=0, atol=0)

    policy = checkpoint.load_policy(checkpoint.checkpoint_path(whole, 80))
    assert isinstance(policy, checkpoint.MedianPolicy) and len(policy.policies) == 3
    vectors = torch.rand(5, policy.meta["obs_dim"])
    expected = _actions(checkpoint.head_states(a), vectors).median(0).values
    np.testing.assert_allclose(np.stack([policy.act(v.numpy()) for v in vectors]), expected.numpy(), atol=1e-6)
    target = checkpoint.load_target_policy(checkpoint.checkpoint_path(whole, 80))
    assert isinstance(target, checkpoint.MedianPolicy) and len(target.policies) == 3
    with pytest.raises(ValueError, match="3 heads"):
        checkpoint.load_critic_policy(checkpoint.checkpoint_path(whole, 80))
    with pytest.raises(ValueError, match="heads=3 but this run has heads=1"):
        train_population([_config(120, heads=1)], [whole], resume=True)


def test_heads_must_be_at_least_one():
    with pytest.raises(ValueError, match="network.heads must be >= 1, got 0"):
        _config(10, heads=0)
