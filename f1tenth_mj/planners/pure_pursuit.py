"""Pure pursuit on a reference line with its speed profile: steer on the arc through a look-ahead point."""

from __future__ import annotations

import math

from f1tenth_mj.planners import require_positive
from f1tenth_mj.sim.base import SimState

LOOKAHEAD = 1.0
"""Default look-ahead distance along the line (m)."""


class PurePursuit:
    """steering = atan(2 L sin(alpha) / l_d) towards the point `lookahead` metres ahead of the car on the line.

    The car is projected onto the line; the goal is the line point `lookahead` metres further along it,
    alpha its bearing from the car's heading and l_d its distance. The speed is the profile's speed at
    the car's projection times `speed_scale`. With `lookahead_time` > 0 the look-ahead is the distance the
    planned speed covers in that time, never less than `lookahead`: long on straights, where a long look-ahead
    pulls a car that steers round an obstacle back to the line less, and short in the slow, tight bends.
    """

    def __init__(self, raceline, wheelbase: float, lookahead: float = LOOKAHEAD, speed_scale: float = 1.0,
                 max_steering: float = 0.4, lookahead_time: float = 0.0):
        require_positive(wheelbase=wheelbase, lookahead=lookahead, speed_scale=speed_scale, max_steering=max_steering)
        if lookahead_time < 0:
            raise ValueError(f"lookahead_time must be >= 0 s, got {lookahead_time}")
        self.raceline = raceline
        self.wheelbase = wheelbase
        self.lookahead = lookahead
        self.speed_scale = speed_scale
        self.max_steering = max_steering
        self.lookahead_time = lookahead_time

    def __call__(self, state: SimState) -> tuple[float, float]:
        """(speed_ref, steering_ref) for the car's state."""
        x, y, yaw = (float(v) for v in state.pose)
        line = self.raceline.line
        s = line.project((x, y)).s
        planned = float(self.raceline.speed_at(s))
        lookahead = max(self.lookahead, self.lookahead_time * planned)
        gx, gy = (float(v) for v in line.point_at(s + lookahead))
        bearing = math.atan2(gy - y, gx - x) - yaw
        distance = max(math.hypot(gx - x, gy - y), 1e-6)
        steering = math.atan2(2.0 * self.wheelbase * math.sin(bearing), distance)
        steering = min(max(steering, -self.max_steering), self.max_steering)
        return self.speed_scale * planned, steering
