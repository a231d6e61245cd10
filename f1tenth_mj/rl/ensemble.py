"""A population of networks of one shape as one network: weights stacked on a leading member dimension.

Every tensor flowing through a population network has the shape (members, batch, features), and each layer is
one batched matrix product (`torch.baddbmm`), so a TD3 update of K agents is one call of TorchRL's TD3Loss on
a (K, batch) TensorDict instead of K calls: the loss module's per-call overhead, which dominates at this
network size, is paid once. A member's slice of the weights is exactly the network `factories.make_actor` /
`make_critic` build, and converts to and from it (`member_state`, `stack_members`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import TanhModule
from torchrl.objectives import TD3Loss

from f1tenth_mj.envs import PRIVILEGED_DIM
from f1tenth_mj.rl.config import NetworkConfig

ACTIVATION_CLASSES = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU}


class EnsembleLinear(nn.Module):
    """members independent affine maps: (members, batch, in) -> (members, batch, out)."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        # nn.Linear's default initialisation, member by member.
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleMLP(nn.Sequential):
    """The MLP of `torchrl.modules.MLP` (hidden layers normalised if `layer_norm`, then activated; linear output)
    for every member at once."""

    def __init__(self, members: int, in_features: int, out_features: int, cfg: NetworkConfig,
                 layer_norm: bool = False):
        sizes = [in_features, *cfg.hidden_sizes, out_features]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(EnsembleLinear(members, a, b))
            if i < len(sizes) - 2:
                if layer_norm:  # over the last axis: each member's rows normalised alone
                    layers.append(nn.LayerNorm(b, elementwise_affine=False))
                layers.append(ACTIVATION_CLASSES[cfg.activation]())
        super().__init__(*layers)


class _Leading(nn.Module):
    """The first `entries` features of its input: with a privileged critic, the policy vector of the
    "observation" the critics read whole."""

    def __init__(self, entries: int):
        super().__init__()
        self.entries = entries

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.entries]


class _ConcatInputs(nn.Module):
    """Concatenates its inputs on the feature axis before the network (the critic reads action and observation),
    keeping the first `entries` features when given (a critic that does not read the privileged entries stored
    for a privileged head: the same parameters, by name, as a critic of a run that stores none)."""

    def __init__(self, net: nn.Module, entries: int | None = None):
        super().__init__()
        self.net = net
        self.entries = entries

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(inputs, dim=-1)[..., : self.entries])


def actor_width(obs_dim: int, cfg: NetworkConfig) -> int:
    """Entries an actor reads: the policy vector, and with cfg.privileged_actor the privileged observation after it."""
    return obs_dim + (PRIVILEGED_DIM if cfg.privileged_actor else 0)


def make_population_actor(members: int, obs_dim: int, action_dim: int, cfg: NetworkConfig) -> TensorDictSequential:
    """The actors of a population: EnsembleMLP on "observation" (its first obs_dim entries, with a privileged
    critic alone), tanh into the action box [-1, 1]."""
    spec = Bounded(-1.0, 1.0, shape=(action_dim,))
    net = EnsembleMLP(members, actor_width(obs_dim, cfg), action_dim, cfg)
    if cfg.privileged and not cfg.privileged_actor:
        net = nn.Sequential(_Leading(obs_dim), net)
    return TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=spec),
    )


def critic_width(obs_dim: int, action_dim: int, cfg: NetworkConfig) -> int:
    """Entries a critic reads: the action and the policy vector, and with a privileged critic or actor the
    privileged observation after it."""
    return action_dim + obs_dim + (PRIVILEGED_DIM if cfg.critics_privileged else 0)


def make_population_critic(members: int, obs_dim: int, action_dim: int, cfg: NetworkConfig) -> TensorDictModule:
    """The Q networks of a population: EnsembleMLP on (action, observation) into "state_action_value"."""
    width = critic_width(obs_dim, action_dim, cfg)
    net = _ConcatInputs(EnsembleMLP(members, width, 1, cfg, layer_norm=cfg.critic_layer_norm),
                        entries=width if cfg.privileged and not cfg.critics_privileged else None)
    return TensorDictModule(net, in_keys=["action", "observation"], out_keys=["state_action_value"])


class PrivilegedHead(nn.Module):
    """Each member's linear map from its actor's last hidden layer to the privileged observation
    (network.privileged_head): an auxiliary task of the actors, drawn member by member as nn.Linear draws it
    after torch.manual_seed(seed), so a member starts as the same seed trained alone."""

    def __init__(self, seeds: Sequence[int], cfg: NetworkConfig):
        super().__init__()
        self.linear = EnsembleLinear(len(seeds), cfg.hidden_sizes[-1], PRIVILEGED_DIM)
        with torch.no_grad():
            for member, seed in enumerate(seeds):
                torch.manual_seed(seed)
                single = nn.Linear(cfg.hidden_sizes[-1], PRIVILEGED_DIM)
                self.linear.weight[member] = single.weight.T
                self.linear.bias[member, 0] = single.bias

    def loss(self, actor: TensorDictSequential, observation: torch.Tensor) -> torch.Tensor:
        """Each member's mean squared error (members,) in predicting the privileged entries that end `observation`
        (members, batch, entries) from the hidden layer `actor` (make_population_actor's, its parameters in place)
        computes on the policy vector before them."""
        leading, mlp = actor.module[0].module
        features = leading(observation)
        for layer in list(mlp)[:-1]:  # every layer but the output's
            features = layer(features)
        error = self.linear(features) - observation[..., -PRIVILEGED_DIM:]
        return error.pow(2).mean(-1).mean(-1)


class PopulationTD3Loss(TD3Loss):
    """TD3Loss whose twin critics run as one ensemble of 2 x members instead of under torch.vmap.

    TD3Loss evaluates its Q copies by vmapping the critic over their stacked parameters; with the member axis
    inside, vmap's batching of `baddbmm` costs about 1.4x the plain batched products. The copies are folded into
    the member axis instead, (copies, members, ...) -> (copies * members, ...): the same products, one call each.
    The actor's loss, which TD3 takes from the first critic, evaluates that critic alone.
    """

    def _make_vmap(self):
        super()._make_vmap()
        self._vmap_qvalue_network00 = self._folded_qvalue_network

    def _folded_qvalue_network(self, tensordict, params):
        """The first tensordict.shape[0] Q copies of params on their copies of the input."""
        copies, members = tensordict.shape[:2]
        folded = params[:copies].apply(lambda p: p.flatten(0, 1), batch_size=[])
        # Swapped back by hand, not by the tensordict as a context manager: its exit on a KeyboardInterrupt (not an
        # Exception) returns a tensordict, whose truth value raises, so Ctrl-C in training became a traceback.
        kept = folded.to_module(self.qvalue_network, preserve_module_state=False)
        try:
            out = self.qvalue_network(tensordict.flatten(0, 1))
        finally:
            kept.to_module(self.qvalue_network, preserve_module_state=False, return_swap=False)
        return out.unflatten(0, (copies, members))

    def actor_loss(self, tensordict):
        # TD3Loss expands the actor's input to num_qvalue_nets copies and keeps the first copy's values: with one
        # copy asked for, the second critic's forward and backward pass (6-8 % of an update) are not computed.
        copies, self.num_qvalue_nets = self.num_qvalue_nets, 1
        try:
            return super().actor_loss(tensordict)
        finally:
            self.num_qvalue_nets = copies


def _layers(params) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(weight, bias) of each EnsembleLinear in a loss module's parameter TensorDict, input layer first."""
    tensors = [v for k, v in params.flatten_keys(".").items() if k.endswith((".weight", ".bias"))]
    return list(zip(tensors[0::2], tensors[1::2]))


def set_member(params, member: int, single: nn.Module, copy: int | None = None) -> None:
    """Member's slice (of Q copy `copy` when the params hold several) set to the weights of a make_actor/make_critic net."""
    linears = [m for m in single.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for (weight, bias), linear in zip(_layers(params), linears, strict=True):
            index = (member,) if copy is None else (copy, member)
            weight[index] = linear.weight.T
            bias[index][0] = linear.bias


def member_axis(key: str, value: torch.Tensor) -> int | None:
    """Axis of the member in an entry of TD3Loss.state_dict() (None for the shared action bounds)."""
    if not key.endswith((".weight", ".bias")):
        return None
    return 1 if "qvalue_network_params" in key else 0


def _cut(value: torch.Tensor, member: int, axis: int | None) -> torch.Tensor:
    return value.clone() if axis is None else value.select(axis, member).clone()


def _join(values: Sequence[torch.Tensor], axis: int | None) -> torch.Tensor:
    return values[0] if axis is None else torch.stack(list(values), dim=axis)


def member_loss_state(state: dict[str, torch.Tensor], member: int) -> dict[str, torch.Tensor]:
    """One member's part of a population TD3Loss state_dict."""
    return {key: _cut(value, member, member_axis(key, value)) for key, value in state.items()}


def stack_loss_states(states: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The population TD3Loss state_dict of member states cut by member_loss_state, in member order."""
    return {key: _join([s[key] for s in states], member_axis(key, value)) for key, value in states[0].items()}


def member_optimizer_state(state: dict[str, Any], member: int, axis: int) -> dict[str, Any]:
    """One member's part of the state_dict of an optimizer over population parameters whose member axis is `axis`
    (its step counters are shared)."""
    return {
        "state": {i: {k: _cut(v, member, axis if v.dim() else None) for k, v in s.items()} for i, s in state["state"].items()},
        "param_groups": state["param_groups"],
    }


def stack_optimizer_states(states: Sequence[dict[str, Any]], axis: int) -> dict[str, Any]:
    """The population optimizer state_dict of member states cut by member_optimizer_state, in member order."""
    first = states[0]
    return {
        "state": {
            i: {k: _join([s["state"][i][k] for s in states], axis if v.dim() else None) for k, v in entry.items()}
            for i, entry in first["state"].items()
        },
        "param_groups": first["param_groups"],
    }


def member_actor_state(loss, member: int, single_actor: nn.Module) -> dict[str, torch.Tensor]:
    """The state_dict of a make_actor network (what evaluation loads) holding member's actor."""
    state = dict(single_actor.state_dict())
    linears = [name for name, m in single_actor.named_modules() if isinstance(m, nn.Linear)]
    for (weight, bias), name in zip(_layers(loss.actor_network_params), linears, strict=True):
        state[f"{name}.weight"] = weight[member].detach().T.clone()
        state[f"{name}.bias"] = bias[member, 0].detach().clone()
    return state
