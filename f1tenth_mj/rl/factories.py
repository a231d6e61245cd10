"""TD3 from TorchRL's parts: environments, agents, loss and optimisers, for one agent or a population.

Shaped like TorchRL's reference TD3 (sota-implementations/td3/utils.py): one factory per piece, each
reading its own section of the TrainConfig. Training always runs a population (one agent is a population of
one): its networks are `ensemble` networks inside one TorchRL TD3Loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded
from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    RewardSum,
    StepCounter,
    TransformedEnv,
)
from torchrl.modules import MLP, TanhModule, ValueOperator
from torchrl.objectives import SoftUpdate, TD3Loss

import tasks
from f1tenth_mj.envs import reseed
from f1tenth_mj.planners.modification import POLICY_KEYS
from f1tenth_mj.rl.config import EnvConfig, NetworkConfig, OptimConfig
from f1tenth_mj.rl.population_env import PopulationEnv
from f1tenth_mj.rl.ensemble import (
    ACTIVATION_CLASSES,
    PopulationTD3Loss,
    actor_width,
    critic_width,
    make_population_actor,
    make_population_critic,
    set_member,
)

# What a transition needs for TD3; the status entries (crashed, lap_time, ...) stay out of the buffer.
BUFFER_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


class EpisodeSeededWrapper(DMControlWrapper):
    """DMControlWrapper that reseeds the task before every reset from (seed, episode index).

    Episode k then starts the same way whatever ran before it, so a resumed run only needs the episode
    index to continue its sequence of obstacle layouts. The generator is reseeded in place because the
    simulator may hold a reference to it.
    """

    def __init__(self, env, seed: int, first_episode: int = 0):
        self.seed = seed
        self.next_episode = first_episode
        super().__init__(env)

    def _reset(self, tensordict=None, **kwargs):
        reseed(self._env.task.random, np.random.SeedSequence([self.seed, self.next_episode]))
        self.next_episode += 1
        return super()._reset(tensordict, **kwargs)


def wrap_environment(dm_env, seed: int, first_episode: int = 0) -> TransformedEnv:
    """A dm_control environment of the task contract as a TorchRL env with one flat "observation"."""
    env = EpisodeSeededWrapper(dm_env, seed=seed, first_episode=first_episode)
    return TransformedEnv(
        env,
        Compose(
            # POLICY_KEYS order, not sorted, so a policy outside TorchRL can build the same vector.
            CatTensors(in_keys=list(POLICY_KEYS), out_key="observation", sort=False),
            DoubleToFloat(),
            StepCounter(),
            RewardSum(),
        ),
    )


def make_environment(cfg: EnvConfig, first_episode: int = 0) -> TransformedEnv:
    """The training environment: tasks.load wrapped for TorchRL."""
    dm_env = tasks.load(cfg.task, **cfg.task_options())
    return wrap_environment(dm_env, seed=cfg.seed, first_episode=first_episode)


def make_population_env(cfgs: Sequence[EnvConfig], first_episodes: Sequence[int], privileged: bool = False):
    """The members' tasks (tasks.load) as one TorchRL env of batch size (members,); with `privileged`, each
    observation is the policy vector followed by the privileged observation."""
    envs = [tasks.load(c.task, **c.task_options()) for c in cfgs]
    return PopulationEnv(envs, [c.seed for c in cfgs], first_episodes, privileged=privileged)


def make_actor(obs_dim: int, action_dim: int, cfg: NetworkConfig) -> TensorDictSequential:
    """Deterministic actor: MLP on "observation", tanh into the action box [-1, 1]."""
    net = MLP(
        in_features=actor_width(obs_dim, cfg),
        out_features=action_dim,
        num_cells=list(cfg.hidden_sizes),
        activation_class=ACTIVATION_CLASSES[cfg.activation],
    )
    spec = Bounded(-1.0, 1.0, shape=(action_dim,))
    return TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=spec),
    )


def make_critic(obs_dim: int, action_dim: int, cfg: NetworkConfig) -> ValueOperator:
    """One Q network: MLP on (action, observation) into "state_action_value"."""
    norm = {}
    if cfg.critic_layer_norm:
        norm = dict(norm_class=nn.LayerNorm,
                    norm_kwargs=[dict(normalized_shape=n, elementwise_affine=False) for n in cfg.hidden_sizes])
    net = MLP(
        in_features=critic_width(obs_dim, action_dim, cfg),
        out_features=1,
        num_cells=list(cfg.hidden_sizes),
        activation_class=ACTIVATION_CLASSES[cfg.activation],
        **norm,
    )
    return ValueOperator(net, in_keys=["action", "observation"])


def make_loss_module(
    cfg: OptimConfig, actor, qvalue, reduction: str = "mean", loss_class: type[TD3Loss] = TD3Loss
) -> tuple[TD3Loss, SoftUpdate]:
    """TD3 loss (twin critics, target smoothing, l2) with a TD(0) target, and its soft target updater."""
    loss = loss_class(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        action_spec=actor[-1].spec,
        policy_noise=cfg.policy_noise,
        noise_clip=cfg.noise_clip,
        loss_function="l2",
        delay_actor=True,
        delay_qvalue=True,
        reduction=reduction,
    )
    loss.make_value_estimator(gamma=cfg.gamma)
    return loss, SoftUpdate(loss, tau=cfg.tau)


def make_population_loss(
    optim_cfg: OptimConfig, net_cfg: NetworkConfig, seeds: Sequence[int], obs_dim: int, action_dim: int
) -> tuple[TD3Loss, SoftUpdate]:
    """One TD3Loss over a population (losses per member and sample, reduction "none"), each member seeded alone."""
    members = len(seeds)
    actor = make_population_actor(members, obs_dim, action_dim, net_cfg)
    qvalue = make_population_critic(members, obs_dim, action_dim, net_cfg)
    loss, updater = make_loss_module(optim_cfg, actor, qvalue, reduction="none", loss_class=PopulationTD3Loss)
    for member, seed in enumerate(seeds):
        # Drawn as one agent of this seed draws its networks (actor, then each critic): a member starts as
        # the same seed trained alone.
        torch.manual_seed(seed)
        single_actor = make_actor(obs_dim, action_dim, net_cfg)
        critics = [make_critic(obs_dim, action_dim, net_cfg) for _ in range(loss.num_qvalue_nets)]
        for params in (loss.actor_network_params, loss.target_actor_network_params):
            set_member(params, member, single_actor)
        for params in (loss.qvalue_network_params, loss.target_qvalue_network_params):
            for copy, critic in enumerate(critics):
                set_member(params, member, critic, copy)
    return loss, updater


def make_optimizers(cfg: OptimConfig, loss: TD3Loss,
                    head: nn.Module | None = None) -> tuple[torch.optim.Adam, torch.optim.Adam]:
    """Adam for the actor (and its privileged head, when it has one) and for the critics, with the TD3 paper's
    learning rates."""
    actor_params = list(loss.actor_network_params.flatten_keys().values())
    if head is not None:
        actor_params += list(head.parameters())
    critic_params = list(loss.qvalue_network_params.flatten_keys().values())
    # The fused kernel is the same Adam with fewer small tensor ops, which dominate at this network size.
    return (
        torch.optim.Adam(actor_params, lr=cfg.actor_lr, fused=True),
        torch.optim.Adam(critic_params, lr=cfg.critic_lr, fused=True),
    )
