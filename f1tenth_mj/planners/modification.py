"""The paper's modification planner: pure pursuit on the racing line plus a learned steering correction."""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from f1tenth_mj.planners import require_positive
from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.vehicle import VehicleParams

POLICY_KEYS = ("speed", "steering", "pp_speed", "pp_steering", "ranges")
"""The paper's state vector, in the order the network reads it."""


def policy_vector(observation) -> np.ndarray:
    """The network input of a task observation: POLICY_KEYS concatenated, float32."""
    return np.concatenate([np.asarray(observation[key], np.float32).ravel() for key in POLICY_KEYS])


def mirror_layout(obs_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The index order and signs that turn a policy vector of obs_dim entries into the same state in the track's
    left-right mirror image: the steering angles change sign and the beams, spaced symmetrically about the
    heading (SimConfig.beam_angles), reverse."""
    scalars = len(POLICY_KEYS) - 1
    if obs_dim <= scalars:
        raise ValueError(f"a policy vector holds {scalars} scalars and at least one range, got {obs_dim} entries")
    order = np.concatenate([np.arange(scalars), np.arange(obs_dim - 1, scalars - 1, -1)])
    signs = np.ones(obs_dim, np.float32)
    signs[[POLICY_KEYS.index("steering"), POLICY_KEYS.index("pp_steering")]] = -1.0
    return order, signs


SPEED_RULES = ("raceline", "steering", "lateral_accel")
"""How the planner sets the speed reference: the path follower's (racing-line) speed, from the modified steering,
or the path follower's speed capped in turns sharper than its own."""

GRAVITY = 9.81


def finite32(values, **fill) -> np.ndarray:
    """values as float32 with non-finite entries replaced as np.nan_to_num(**fill) replaces them; the check alone
    is a tenth of nan_to_num's cost, and it runs for every observation entry of every step."""
    values = np.asarray(values, np.float32)
    return values if np.isfinite(values).all() else np.nan_to_num(values, **fill)


class ModificationPlanner:
    """delta_ref = clip(delta_pp + action * delta_max); the speed reference by `speed_rule`.

    - "raceline": v_ref = v_pp, the path follower's speed (the paper's text).
    - "steering": v_ref = min(v_max_planner, f_s sqrt(mu g L / tan|delta_ref|)) with mu the share of the
      friction the plan uses (plan_grip x friction) and L the wheelbase (the paper's code): steering costs speed.
    - "lateral_accel": when |delta_ref| > |delta_pp|, v_ref = min(turn_grip mu g / theta_dot, v_max) with
      theta_dot = |v / L tan(max(|delta_pp|, |delta|, |delta_ref|))| at the car's speed v and steering delta,
      else v_pp (the authors' published code, which trained their agents: 2.57 m/s^2 with their numbers).
    """

    def __init__(self, path_follower, params: VehicleParams, config: SimConfig, speed_rule: str = "raceline",
                 v_max_planner: float = 6.0, f_s: float = 0.9, turn_grip: float = 0.5, range_proximity: float = 0.0):
        if speed_rule not in SPEED_RULES:
            raise ValueError(f"unknown speed_rule {speed_rule!r}; choose one of {', '.join(SPEED_RULES)}")
        require_positive(v_max_planner=v_max_planner, f_s=f_s, turn_grip=turn_grip)
        if range_proximity < 0:
            raise ValueError(f"range_proximity must be >= 0 m, got {range_proximity}")
        self.path_follower = path_follower
        self.params = params
        self.config = config
        self.speed_rule = speed_rule
        self.v_max_planner = v_max_planner
        self.f_s = f_s
        self.turn_grip = turn_grip
        self.range_proximity = range_proximity

    def follow(self, state: SimState) -> tuple[float, float]:
        """The path follower's (speed, steering) references for this state."""
        return self.path_follower(state)

    def observe(self, state: SimState, follower_refs: tuple[float, float]) -> OrderedDict:
        """The network's inputs, scaled as the paper's code scales them: speeds by v_max, angles by delta_max, ranges
        by the range (or, with range_proximity c, as c / (r + c))."""
        v_max, delta_max = self.params.max_speed, self.params.max_steering
        pp_speed, pp_steering = follower_refs
        ranges = np.asarray(state.ranges)
        c = self.range_proximity
        values = OrderedDict(
            speed=[state.speed / v_max],
            steering=[state.steering / delta_max],
            pp_speed=[pp_speed / v_max],
            pp_steering=[pp_steering / delta_max],
            ranges=c / (np.maximum(ranges, 0.0) + c) if c else ranges / self.config.max_range,
        )
        # A diverged state must still give finite inputs; the episode is flagged and dropped by the task.
        return OrderedDict((k, finite32(v, nan=0.0, posinf=1.0, neginf=-1.0)) for k, v in values.items())

    def references(self, follower_refs: tuple[float, float], action, state: SimState | None = None) -> tuple[float, float]:
        """The modified (speed, steering) references for a network action in [-1, 1] (the "lateral_accel" rule
        reads the car's speed and steering from state). A non-finite action gives NaN references, which both
        simulators flag as a physics failure: clipped, an infinity would pass for full lock."""
        pp_speed, pp_steering = follower_refs
        delta_max = self.params.max_steering
        action = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(action):
            return math.nan, math.nan
        correction = action * delta_max
        steering = float(np.clip(pp_steering + correction, -delta_max, delta_max))
        if self.speed_rule == "raceline":
            return pp_speed, steering
        if self.speed_rule == "steering":
            return self.steering_speed(steering), steering
        if state is None:
            raise ValueError('the "lateral_accel" speed rule needs the car\'s state')
        if not abs(steering) > abs(pp_steering):
            return pp_speed, steering
        turn = max(abs(pp_steering), abs(state.steering), abs(steering))
        yaw_rate = max(abs(state.speed / self.params.wheelbase * math.tan(turn)), 0.01)
        mu = self.params.plan_grip * self.params.friction
        return min(self.turn_grip * mu * GRAVITY / yaw_rate, self.params.max_speed), steering

    def steering_speed(self, steering: float) -> float:
        """The speed of the "steering" rule: the planner's cap, or f_s of the friction-limited speed of the turn."""
        tan = math.tan(abs(steering))
        mu = self.params.plan_grip * self.params.friction
        limit = self.f_s * math.sqrt(mu * GRAVITY * self.params.wheelbase / tan) if tan > 0 else math.inf
        return min(self.v_max_planner, limit)
