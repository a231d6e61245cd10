"""The replay buffers of a population: one buffer per member, kept in one stacked storage.

Member k's transitions are `storage[k, :size[k]]`, written in a ring at its own cursor, so a member that drops
a transition (a physics failure never reaches the buffer) stays exact while the others go on. Each member
samples its own indices, uniformly over its own transitions, from the buffer's generator: TorchRL's samplers
draw from the pooled storage of all members instead, which would mix agents.

A sample can carry n-step returns (Ape-X, D4PG): each drawn transition is followed through the member's
next n - 1 stored steps of the same episode, its reward becomes their discounted sum, its next observation
and end flags the last one's, and "steps_to_next_obs" tells TorchRL's TD(0) target to bootstrap with gamma**k.
The buffer itself keeps one-step transitions, so its content and checkpoints do not depend on n.

Sampling is uniform (TD3's) unless `priority_alpha` > 0: then proportional prioritized replay (Schaul et al.
2016), each transition drawn in proportion to its priority |TD error|**alpha (a new one at the member's
largest priority so far), with importance-sampling weights (size P(i))**-beta, over the batch's largest, in
"priority_weight", which TorchRL's TD3Loss multiplies into its losses, and the drawn indices in "index" for
`update_priorities`. Rare transitions the critics get wrong, such as the steps before a crash, are seen
more often.

Beside the buffers, `Demonstrations` keeps the search oracle's actions on each member's states, which the
behaviour-cloning term of the actors' loss draws its targets from.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase


PRIORITY_EPS = 1e-3
"""Added to |TD error| before the exponent, so that no transition's priority falls to zero."""


class PopulationReplay:
    """Replay of `members` agents with `capacity` transitions each: uniform, or prioritized by |TD error|**priority_alpha."""

    def __init__(self, members: int, capacity: int, seed: int, priority_alpha: float = 0.0):
        if members < 1 or capacity < 1:
            raise ValueError(f"members and capacity must be >= 1, got {members} and {capacity}")
        if not 0 <= priority_alpha <= 1:
            raise ValueError(f"priority_alpha must be in [0, 1], got {priority_alpha}")
        self.members = members
        self.capacity = capacity
        self.priority_alpha = priority_alpha
        self.generator = torch.Generator().manual_seed(seed)
        self.writes = torch.zeros(members, dtype=torch.long)
        self._storage: TensorDictBase | None = None
        if self.prioritized:
            self.priorities = torch.zeros(members, capacity, dtype=torch.float64)
            self.max_priority = torch.ones(members, dtype=torch.float64)

    @property
    def prioritized(self) -> bool:
        """Whether transitions are drawn by priority (priority_alpha > 0) rather than uniformly."""
        return self.priority_alpha > 0

    @property
    def sizes(self) -> torch.Tensor:
        """Transitions held by each member (members,)."""
        return self.writes.clamp(max=self.capacity)

    def extend(self, transition: TensorDictBase, keep: torch.Tensor) -> None:
        """Store one transition per member (batch (members,)) for the members where keep (members,) is True."""
        if self._storage is None:
            self._storage = transition.unsqueeze(1).expand(self.members, self.capacity).clone().zero_()
        members = torch.nonzero(keep, as_tuple=True)[0]
        if len(members):
            slots = self.writes[members] % self.capacity
            self._storage[members, slots] = transition[members]
            if self.prioritized:
                self.priorities[members, slots] = self.max_priority[members]
            self.writes[members] += 1

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 1.0, beta: float = 1.0) -> TensorDictBase:
        """batch_size transitions of every member, drawn with replacement: batch (members, batch_size); with
        n_step > 1, each as the n-step transition that starts with it (gamma discounts its rewards). Prioritized,
        the batch also holds "index" and "priority_weight" (importance-sampling exponent beta)."""
        sizes = self.sizes
        if self._storage is None or int(sizes.min()) == 0:
            raise ValueError(f"every member needs a stored transition before sampling, sizes {sizes.tolist()}")
        if n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {n_step}")
        if not 0 <= beta <= 1:
            raise ValueError(f"beta must be in [0, 1], got {beta}")
        draws = torch.rand(self.members, batch_size, generator=self.generator)
        rows = torch.arange(self.members)[:, None]
        if not self.prioritized:
            index = (draws * sizes[:, None]).long()
            batch = self._storage[rows, index]
        else:
            # Inverse CDF: the first slot whose cumulative priority passes the draw (empty slots hold 0).
            cumulative = self.priorities.cumsum(1)
            total = cumulative[:, -1:]
            index = torch.searchsorted(cumulative, draws.double() * total, right=True).clamp(max=sizes[:, None] - 1)
            batch = self._storage[rows, index]
            chance = self.priorities[rows, index] / total
            weight = (sizes[:, None] * chance) ** -beta
            batch["priority_weight"] = (weight / weight.max(1, keepdim=True).values).float()
            batch["index"] = index
        if n_step > 1:
            self._extend_returns(batch, rows, index, n_step, gamma)
        return batch

    def update_priorities(self, index: torch.Tensor, td_error: torch.Tensor) -> None:
        """Set the priorities of the transitions drawn at index (members, batch) from their |TD error|."""
        if not self.prioritized:
            raise ValueError("update_priorities needs a prioritized buffer (priority_alpha > 0)")
        priority = (td_error.detach().abs().double() + PRIORITY_EPS) ** self.priority_alpha
        self.priorities[torch.arange(self.members)[:, None], index] = priority
        self.max_priority = torch.maximum(self.max_priority, priority.max(1).values)

    def _extend_returns(self, batch: TensorDictBase, rows, index, n_step: int, gamma: float) -> None:
        """Turn the one-step batch drawn at `index` into n-step transitions, in place."""
        # Transitions stored after each drawn one: a follower exists only that many steps ahead.
        later = ((self.writes[:, None] - 1) % self.capacity - index) % self.capacity
        after = batch["next"]
        going = ~after["done"]
        steps = torch.ones_like(after["reward"])
        for ahead in range(1, n_step):
            follower = self._storage[rows, (index + ahead) % self.capacity]
            # A follower of the same episode starts where the chain ends: a physics failure drops its
            # transition, and the next stored one then starts a new episode elsewhere.
            chained = going & (later >= ahead)[..., None]
            chained &= (follower["observation"] == after["observation"]).all(-1, keepdim=True)
            after["reward"] = after["reward"] + torch.where(chained, gamma**ahead * follower["next", "reward"], 0.0)
            for key in ("observation", "done", "terminated", "truncated"):
                after[key] = torch.where(chained, follower["next", key], after[key])
            steps = steps + chained
            going = chained & ~follower["next", "done"]
        batch["steps_to_next_obs"] = steps

    def member_state(self, member: int) -> dict[str, Any]:
        """Member's transitions (oldest first) and write count, as plain tensors; prioritized, their priorities too."""
        size, writes = int(self.sizes[member]), int(self.writes[member])
        if self._storage is None or size == 0:
            return {"transitions": None, "writes": writes}
        order = (torch.arange(size) + writes) % self.capacity if writes > self.capacity else torch.arange(size)
        state = {"transitions": self._storage[member, order].to_dict(), "writes": writes}
        if self.prioritized:
            state.update(priorities=self.priorities[member, order].clone(), max_priority=float(self.max_priority[member]))
        return state

    def load_member_state(self, member: int, state: dict[str, Any]) -> None:
        """Refill member's buffer from member_state (its ring continues where it was)."""
        if state["transitions"] is None:
            return
        transitions = TensorDict.from_dict(state["transitions"], auto_batch_size=True, batch_dims=1)
        size, writes = transitions.shape[0], int(state["writes"])
        if size > self.capacity:
            raise ValueError(f"a saved buffer of {size} transitions does not fit a capacity of {self.capacity}")
        if self._storage is None:
            self._storage = transitions[0].unsqueeze(0).unsqueeze(0).expand(self.members, self.capacity).clone().zero_()
        # Oldest first: the ring position of the i-th oldest is (writes - size + i) % capacity.
        positions = (torch.arange(size) + writes - size) % self.capacity
        self._storage[member, positions] = transitions
        self.writes[member] = writes
        if self.prioritized:
            # A buffer saved without priorities (a uniform run continued prioritized) starts them all equal.
            self.priorities[member, positions] = state.get("priorities", torch.ones(size, dtype=torch.float64))
            self.max_priority[member] = state.get("max_priority", 1.0)

    def generator_state(self) -> torch.Tensor:
        """The sampling generator's state (to checkpoint)."""
        return self.generator.get_state()

    def set_generator_state(self, state: torch.Tensor) -> None:
        """Restore the sampling generator."""
        self.generator.set_state(state)


class Demonstrations:
    """Each member's (observation, action) pairs of its teacher (the search oracle or trained actors), the targets
    of the behaviour-cloning term: the teacher's own warm-up steps and its labels of states the member's actor drove
    into (DAgger, Ross et al. 2011). Members are labelled in lock-step, so each holds the same count; none is ever
    overwritten."""

    def __init__(self, members: int):
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        self.members = members
        self.count = 0
        self._observation: torch.Tensor | None = None
        self._action: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.count

    def add(self, observation: torch.Tensor, action: torch.Tensor) -> None:
        """Store one pair per member: observation (members, obs_dim), the teacher's action (members, action_dim)."""
        if self._observation is None:
            self._observation = observation.new_zeros(self.members, 1024, observation.shape[-1])
            self._action = action.new_zeros(self.members, 1024, action.shape[-1])
        if self.count == self._observation.shape[1]:  # doubling keeps the appends amortised O(1)
            self._observation = torch.cat([self._observation, torch.zeros_like(self._observation)], 1)
            self._action = torch.cat([self._action, torch.zeros_like(self._action)], 1)
        self._observation[:, self.count] = observation
        self._action[:, self.count] = action
        self.count += 1

    def sample(self, batch_size: int, generator: torch.Generator) -> TensorDictBase:
        """batch_size pairs of every member, uniformly with replacement: batch (members, batch_size)."""
        if not self.count:
            raise ValueError("no demonstrations to sample: the teacher has labelled no state yet")
        index = (torch.rand(self.members, batch_size, generator=generator) * self.count).long()
        rows = torch.arange(self.members)[:, None]
        return TensorDict({"observation": self._observation[rows, index], "action": self._action[rows, index]},
                          batch_size=[self.members, batch_size])

    def member_state(self, member: int) -> dict[str, torch.Tensor] | None:
        """Member's pairs, oldest first, as plain tensors (None before the first)."""
        if not self.count:
            return None
        return {"observation": self._observation[member, : self.count].clone(),
                "action": self._action[member, : self.count].clone()}

    def load_members(self, states) -> None:
        """Refill every member's pairs from their member_state, in member order; they must hold the same count."""
        counts = [0 if state is None else len(state["observation"]) for state in states]
        if len(states) != self.members or len(set(counts)) != 1:
            raise ValueError(f"{self.members} members labelled in lock-step hold the same count of demonstrations, "
                             f"got {counts}")
        self.count = counts[0]
        if self.count:
            self._observation = torch.stack([state["observation"] for state in states])
            self._action = torch.stack([state["action"] for state in states])


def mirror_transitions(batch: TensorDictBase, share: float, order, signs, generator: torch.Generator) -> TensorDictBase:
    """batch (members, batch) with a share of its transitions, drawn with generator, replaced by their left-right
    mirror images: both observations as `planners.modification.mirror_layout` gives order and signs, the steering
    correction negated, rewards and end flags kept (every reward signal reads distances, speeds and headings whose
    size the mirror keeps). The mirrored car drives the mirrored track, so every passing manoeuvre the agents
    meet on one side also trains them on the other."""
    if not 0 <= share <= 1:
        raise ValueError(f"share must be in [0, 1], got {share}")
    flip = torch.rand(batch.batch_size, generator=generator) < share
    if not bool(flip.any()):
        return batch
    order, signs = torch.as_tensor(order), torch.as_tensor(signs)
    for key in ("observation", ("next", "observation")):
        observation = batch[key]
        batch[key] = torch.where(flip[..., None], observation[..., order] * signs, observation)
    batch["action"] = torch.where(flip[..., None], -batch["action"], batch["action"])
    return batch
