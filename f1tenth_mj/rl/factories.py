"""TD3 from TorchRL's parts: environment, collector, replay buffer, agent, loss and optimisers.

Shaped like TorchRL's reference TD3 (sota-implementations/td3/utils.py): one factory per piece, each
reading its own section of the TrainConfig.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    RewardSum,
    StepCounter,
    TransformedEnv,
)
from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule, ValueOperator
from torchrl.objectives import SoftUpdate, TD3Loss

import tasks
from f1tenth_mj.planners.modification import POLICY_KEYS
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, NetworkConfig, OptimConfig, ReplayBufferConfig

ACTIVATION_CLASSES = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU}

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


def reseed(rng: np.random.RandomState | np.random.Generator, seed_sequence: np.random.SeedSequence) -> None:
    """Reset a numpy RandomState or Generator in place from a SeedSequence."""
    if isinstance(rng, np.random.Generator):
        rng.bit_generator.state = type(rng.bit_generator)(seed_sequence).state
    elif isinstance(rng, np.random.RandomState):
        rng.seed(seed_sequence.generate_state(4))
    else:
        raise ValueError(f"task randomness must be a numpy RandomState or Generator, got {type(rng).__name__}")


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
    dm_env = tasks.load(cfg.task, track=cfg.track, simulator=cfg.simulator, obstacles=cfg.obstacles, seed=cfg.seed)
    return wrap_environment(dm_env, seed=cfg.seed, first_episode=first_episode)


def make_collector(cfg: CollectorConfig, env: TransformedEnv, policy, steps_done: int = 0) -> Collector:
    """A collector of single steps, random actions until the warm-up is over; it runs until stopped.

    One step per batch means no step of the next episode is taken before the policy has trained on the
    last one (see whole_episodes).
    """
    return Collector(
        env,
        policy,
        frames_per_batch=1,
        total_frames=-1,
        init_random_frames=max(0, cfg.warmup_steps - steps_done),
        device="cpu",
        auto_register_policy_transforms=False,
    )


def whole_episodes(collector: Collector):
    """The collector's steps regrouped into whole episodes (cheaper than its trajs_per_batch option)."""
    steps = []
    for step in collector:
        steps.append(step)
        if step["next", "done"].any():
            yield torch.cat(steps)
            steps = []


def make_replay_buffer(cfg: ReplayBufferConfig, batch_size: int) -> TensorDictReplayBuffer:
    """Uniform replay in memory; no prefetch thread, so sampling follows torch's seed."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=batch_size)


def make_actor(obs_dim: int, action_dim: int, cfg: NetworkConfig) -> TensorDictSequential:
    """Deterministic actor: MLP on "observation", tanh into the action box [-1, 1]."""
    net = MLP(
        in_features=obs_dim,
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
    net = MLP(
        in_features=obs_dim + action_dim,
        out_features=1,
        num_cells=list(cfg.hidden_sizes),
        activation_class=ACTIVATION_CLASSES[cfg.activation],
    )
    return ValueOperator(net, in_keys=["action", "observation"])


def make_td3_agent(env: TransformedEnv, net_cfg: NetworkConfig, optim_cfg: OptimConfig):
    """Actor, critic (TD3Loss makes the twin) and the exploration policy: actor plus clipped Gaussian noise."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched
    actor = make_actor(obs_dim, action_spec.shape[-1], net_cfg)
    qvalue = make_critic(obs_dim, action_spec.shape[-1], net_cfg)
    exploration = TensorDictSequential(
        actor,
        AdditiveGaussianModule(
            spec=action_spec, sigma_init=1.0, sigma_end=1.0, mean=0.0, std=optim_cfg.exploration_noise, safe=True
        ),
    )
    return actor, qvalue, exploration


def transitions_to_store(episode: TensorDictBase) -> TensorDictBase:
    """The transitions of a collected episode worth learning from: all but those ending in a physics failure."""
    valid = episode["next", "physics_failure"].squeeze(-1) < 0.5
    return episode[valid].select(*BUFFER_KEYS)


def make_loss_module(cfg: OptimConfig, actor, qvalue) -> tuple[TD3Loss, SoftUpdate]:
    """TD3 loss (twin critics, target smoothing, l2) with a TD(0) target, and its soft target updater."""
    loss = TD3Loss(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        action_spec=actor[-1].spec,
        policy_noise=cfg.policy_noise,
        noise_clip=cfg.noise_clip,
        loss_function="l2",
        delay_actor=True,
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=cfg.gamma)
    return loss, SoftUpdate(loss, tau=cfg.tau)


def make_optimizers(cfg: OptimConfig, loss: TD3Loss) -> tuple[torch.optim.Adam, torch.optim.Adam]:
    """Adam for the actor and for the critics, with the TD3 paper's learning rates."""
    actor_params = list(loss.actor_network_params.flatten_keys().values())
    critic_params = list(loss.qvalue_network_params.flatten_keys().values())
    # The fused kernel is the same Adam with fewer small tensor ops, which dominate at this network size.
    return (
        torch.optim.Adam(actor_params, lr=cfg.actor_lr, fused=True),
        torch.optim.Adam(critic_params, lr=cfg.critic_lr, fused=True),
    )
