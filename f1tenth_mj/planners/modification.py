"""The paper's modification planner: pure pursuit on the racing line plus a learned steering correction."""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.vehicle import VehicleParams

POLICY_KEYS = ("speed", "steering", "pp_speed", "pp_steering", "ranges")
"""The paper's state vector, in the order the network reads it."""


class ModificationPlanner:
    """delta_ref = clip(delta_pp + action * delta_max); v_ref = v_pp (the paper's text)."""

    def __init__(self, path_follower, params: VehicleParams, config: SimConfig):
        self.path_follower = path_follower
        self.params = params
        self.config = config

    def follow(self, state: SimState) -> tuple[float, float]:
        """The path follower's (speed, steering) references for this state."""
        return self.path_follower(state)

    def observe(self, state: SimState, follower_refs: tuple[float, float]) -> OrderedDict:
        """The network's inputs, scaled as the paper's code scales them: speeds by v_max, angles by delta_max, ranges by the range."""
        v_max, delta_max = self.params.max_speed, self.params.max_steering
        pp_speed, pp_steering = follower_refs
        values = OrderedDict(
            speed=[state.speed / v_max],
            steering=[state.steering / delta_max],
            pp_speed=[pp_speed / v_max],
            pp_steering=[pp_steering / delta_max],
            ranges=np.asarray(state.ranges) / self.config.max_range,
        )
        # A diverged state must still give finite inputs; the episode is flagged and dropped by the task.
        return OrderedDict((k, np.nan_to_num(np.asarray(v, np.float32), nan=0.0, posinf=1.0, neginf=-1.0)) for k, v in values.items())

    def references(self, follower_refs: tuple[float, float], action) -> tuple[float, float]:
        """The modified (speed, steering) references for a network action in [-1, 1]."""
        pp_speed, pp_steering = follower_refs
        delta_max = self.params.max_steering
        correction = float(np.asarray(action, dtype=np.float64).reshape(-1)[0]) * delta_max
        return pp_speed, float(np.clip(pp_steering + correction, -delta_max, delta_max))
