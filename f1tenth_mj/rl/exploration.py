"""Exploration noise of each member of a population, from each member's own generator.

White Gaussian noise of std 0.1 (the TD3 paper's) moves the steering by 0.04 rad for one 0.1 s decision: too
little, too briefly, to carry the car round an obstacle, so the critic never sees a swerve that saves a lap.
Temporally correlated noise explores manoeuvres instead of jitter: `ou` (Ornstein-Uhlenbeck) and `held` (a
Gaussian draw held for several decisions) have the same per-step std as `gaussian`, so the kinds compare at
one scale.

With `spread`, each episode draws its own std uniformly from [0, std], as the actors of distributed RL spread
their noise scales (Ape-X): some episodes stay near the policy and live long enough to meet the obstacles
further round the lap, others explore far from it.

With `final` below 1, the std an episode starts with shrinks linearly over the run, to `final` of it at step
`steps`: early data explores, late data stays near the policy, where the critic must rank the fine differences
between a pass and a graze.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from f1tenth_mj.rl.config import NOISE_KINDS


_STREAM = 7  # the generator stream of exploration, apart from the episode's task randomness


class ExplorationNoise:
    """Noise of one action per member, reset at each member's episode start."""

    def __init__(self, kind: str, std: float, seeds: Sequence[int], action_dim: int = 1, hold: int = 5, theta: float = 0.15,
                 spread: bool = False, final: float = 1.0, steps: int = 1):
        if kind not in NOISE_KINDS:
            raise ValueError(f"unknown exploration noise {kind!r}; choose one of {', '.join(NOISE_KINDS)}")
        if std < 0 or hold < 1 or not 0 < theta <= 1 or final < 0 or steps < 1:
            raise ValueError(f"exploration needs std >= 0, hold >= 1, theta in (0, 1], final >= 0 and steps >= 1, "
                             f"got {std}, {hold}, {theta}, {final}, {steps}")
        self.kind, self.std, self.hold, self.theta, self.spread = kind, float(std), int(hold), float(theta), bool(spread)
        self.final, self.steps = float(final), int(steps)
        self.rngs = [np.random.default_rng([int(seed), _STREAM]) for seed in seeds]
        self.value = np.zeros((len(self.rngs), action_dim))
        self.age = np.zeros(len(self.rngs), dtype=np.int64)
        self.episode_std = np.full(len(self.rngs), self.std)

    def std_at(self, step: int) -> float:
        """The std an episode starting at `step` explores with (before `spread` draws below it)."""
        return self.std * (1.0 + (self.final - 1.0) * min(step / self.steps, 1.0))

    def reset(self, members: Sequence[int], step: int = 0) -> None:
        """Start the noise of these members afresh (a new episode at `step`; with `spread`, at a new std)."""
        for k in members:
            self.age[k] = 0
            self.episode_std[k] = self.std_at(step)
            if self.spread:
                self.episode_std[k] *= self.rngs[k].uniform()
            self.value[k] = 0.0 if self.kind == "ou" else self._draw(k)

    def sample(self) -> np.ndarray:
        """The noise of this decision for every member, (members, action_dim)."""
        for k in range(len(self.rngs)):
            if self.kind == "gaussian":
                self.value[k] = self._draw(k)
            elif self.kind == "ou":
                # Discrete OU whose stationary std is the episode's std: x <- (1 - theta) x + std sqrt(1 - (1 - theta)^2) N(0, 1).
                scale = np.sqrt(1.0 - (1.0 - self.theta) ** 2)
                self.value[k] = (1.0 - self.theta) * self.value[k] + scale * self._draw(k)
            elif self.age[k] % self.hold == 0 and self.age[k] > 0:
                self.value[k] = self._draw(k)
            self.age[k] += 1
        return self.value.copy()

    def uniform(self) -> np.ndarray:
        """Uniform actions in [-1, 1] for every member (the TD3 paper's warm-up)."""
        return np.stack([rng.uniform(-1.0, 1.0, self.value.shape[1]) for rng in self.rngs])

    def _draw(self, k: int) -> np.ndarray:
        return self.episode_std[k] * self.rngs[k].standard_normal(self.value.shape[1])

    def member_state(self, k: int) -> dict[str, Any]:
        """Member's generator, current value, age and episode std (to checkpoint)."""
        return {"rng": self.rngs[k].bit_generator.state, "value": self.value[k].tolist(), "age": int(self.age[k]),
                "std": float(self.episode_std[k])}

    def load_member_state(self, k: int, state: dict[str, Any]) -> None:
        """Restore what member_state saved (a checkpoint from before episode stds: the fixed std)."""
        self.rngs[k].bit_generator.state = state["rng"]
        self.value[k] = state["value"]
        self.age[k] = state["age"]
        self.episode_std[k] = state.get("std", self.std)
