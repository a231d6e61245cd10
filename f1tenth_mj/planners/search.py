"""An oracle in the agent's seat: what the modification planner's action allows a policy that knows the future.

At every decision, `SearchPolicy` predicts a set of plans (a steering correction held for a few decisions,
another for a few more, then none) over a horizon, with copies of the car in the kinematic model on the
episode's own obstacles, and takes the first action of the plan that stays clear of walls and squares longest,
the one that corrects the path follower least among those (the path follower alone whenever it stays clear).
In the kinematic simulator the prediction is exact, so every lap it completes is one that the action, the path
follower, the speed rule and the 0.1 s between decisions allow: with the squares known instead of seen, its
completion is a lower bound on the best any policy could do through this interface (a finer search may do better).
Knowing only the squares within the range finder's reach (`in_sight`), it plans with what the agent could see
from where it is: a teacher whose actions follow from the agent's inputs. With a `margin` it plans for a car
grown by that much on every side: passes with room for a pupil that copies them inexactly.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from f1tenth_mj.sim.kinematic import BatchedKinematic, KinematicSim

CORRECTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)
"""Actions (shares of the steering limit added to the path follower's) a plan's segments hold."""
FINE_CORRECTIONS = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)
"""A finer set of them: 81 plans of two segments instead of 25, at about three times the cost of a decision."""
SEGMENTS = (3, 6)
"""Decisions each segment of a plan holds its correction: one correction to swerve, another to swerve back or on
past the next square, then none (the path follower alone) to the end of the horizon."""
HORIZON = 20
"""Decisions (2 s at the planner's 10 Hz) each plan is predicted for."""
ORACLES = ("search", "search_in_sight", "search_fine", "search_fine_in_sight")
"""The oracles by name: `search` knows the lap's squares, `_in_sight` only those within the range finder's reach,
`search_fine` chooses among FINE_CORRECTIONS."""


class SearchPolicy:
    """The action of the best predicted plan for the state of `env` (a kinematic task), replanned every decision."""

    def __init__(self, env, corrections=CORRECTIONS, segments=SEGMENTS, horizon: int = HORIZON, in_sight: bool = False,
                 margin: float = 0.0):
        sim = env.physics.sim
        if not isinstance(sim, KinematicSim):
            raise ValueError(f"the search oracle predicts with the kinematic model; its task's simulator is "
                             f"{type(sim).__name__}, not KinematicSim")
        if not 0 <= margin < 1:
            raise ValueError(f"the search oracle's margin must be in [0, 1) m, got {margin}")
        if min(segments, default=1) < 1 or sum(segments) > horizon:
            raise ValueError(f"segments must be >= 1 decision and fit in horizon={horizon}, got {list(segments)}")
        self.env = env
        self.sight = sim.config.max_range if in_sight else math.inf  # metres from the car to the squares it knows
        # Smallest changes first: a tie between plans goes to the one that corrects the path follower least.
        sequences = sorted(itertools.product(corrections, repeat=len(segments)), key=lambda c: sum(map(abs, c)))
        self.plans = np.zeros((len(sequences), horizon))
        for plan, sequence in zip(self.plans, sequences):
            plan[:sum(segments)] = np.repeat(sequence, segments)
        # One beam: the copies' scans are never read, and the crash test does not depend on them. A margin grows
        # the copies' bodies, so the plans it keeps pass with room to spare for a pupil's error in copying them.
        config = dataclasses.replace(sim.config, num_beams=1, crash_margin=sim.config.crash_margin + margin)
        self.alone = BatchedKinematic(sim.track, 1, sim.params, config)  # the path follower alone, the usual answer
        self.cars = BatchedKinematic(sim.track, len(self.plans), sim.params, config)

    def __call__(self, observation) -> np.ndarray:
        """The first action of the plan that corrects the path follower least among those that stay clear
        longest, from the task's current state (the observation is not needed)."""
        horizon = self.plans.shape[1]
        if self._clear(self.alone, self.plans[:1])[0] == horizon:
            return np.zeros(1, np.float32)
        return np.array([self.plans[np.argmax(self._clear(self.cars, self.plans)), 0]], np.float32)

    def _clear(self, cars: BatchedKinematic, plans: np.ndarray) -> np.ndarray:
        """Decisions (len(plans),) each plan keeps copies of the task's car clear of walls and squares."""
        task, state = self.env.task, self.env.physics.state
        planner = task.planner
        squares = task.obstacle_positions
        squares = squares[np.hypot(*(squares[:, :2] - state.pose[:2]).T) <= self.sight]
        predicted = cars.reset(poses=state.pose, obstacles=squares, motion=(state.speed, state.steering))
        clear = np.zeros(len(plans), dtype=np.int64)
        references = np.zeros((len(plans), 2))
        for actions in plans.T:
            # A stopped copy stays where it stopped whatever its references: only the others are planned for.
            going = np.flatnonzero(~(predicted.crashed | predicted.physics_failure))
            if not len(going):
                break
            for i in going:
                car = predicted.car(i)
                references[i] = planner.references(planner.follow(car), actions[i], car)
            predicted = cars.step(references[:, 0], references[:, 1], n_steps=cars.config.planner_every)
            clear += ~(predicted.crashed | predicted.physics_failure)
        return clear


def make_oracle(name: str, env, margin: float = 0.0) -> SearchPolicy:
    """The oracle `name` (one of ORACLES) in the agent's seat of the kinematic task `env`, planning with the car's
    body grown by `margin` metres on every side."""
    if name not in ORACLES:
        raise ValueError(f"unknown oracle {name!r}: not one of {', '.join(ORACLES)}")
    corrections = FINE_CORRECTIONS if name.startswith("search_fine") else CORRECTIONS
    return SearchPolicy(env, corrections=corrections, in_sight=name.endswith("_in_sight"), margin=margin)
