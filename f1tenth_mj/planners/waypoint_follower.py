"""The paper code's path follower: steer towards the start of the nearest segment of a sparse waypoint path."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from f1tenth_mj.planners import require_positive
from f1tenth_mj.sim.base import SimState

GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Waypoints:
    """A reference path of waypoints (N, 2) with a speed (N,) at each; closed joins the last to the first."""

    xy: np.ndarray
    speed: np.ndarray
    closed: bool = True

    def __post_init__(self):
        xy, speed = np.asarray(self.xy, np.float64), np.asarray(self.speed, np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3 or speed.shape != (len(xy),):
            raise ValueError(f"waypoints need (N >= 3, 2) points and (N,) speeds, got {xy.shape} and {speed.shape}")
        if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(speed))):
            raise ValueError("waypoints and their speeds must be finite")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "speed", speed)

    @classmethod
    def from_raceline(cls, raceline, spacing: float) -> "Waypoints":
        """A racing line (plan.raceline.Raceline) resampled every ~spacing metres, closed."""
        if not spacing > 0:
            raise ValueError(f"spacing must be positive, got {spacing!r}")
        line = raceline.line
        s = np.linspace(0.0, line.length, max(3, round(line.length / spacing)), endpoint=False)
        return cls(line.point_at(s), np.asarray(raceline.speed_at(s), np.float64), closed=True)


class WaypointFollower:
    """The authors' follower: the target is the first waypoint of the segment nearest the car (no look-ahead
    search), steered to on the arc of a fixed look-ahead, delta = atan(2 L y / lookahead^2) with y the target's
    offset to the left of the car; speed speed_scale x the target's speed; steering limited to the friction
    limit atan(grip g L / v^2) at v the larger of that speed and the car's."""

    def __init__(self, waypoints: Waypoints, wheelbase: float, lookahead: float = 1.5, speed_scale: float = 0.9,
                 grip: float = 0.523, max_steering: float = 0.4):
        require_positive(wheelbase=wheelbase, lookahead=lookahead, speed_scale=speed_scale, grip=grip,
                         max_steering=max_steering)
        self.waypoints = waypoints
        self.wheelbase = wheelbase
        self.lookahead = lookahead
        self.speed_scale = speed_scale
        self.grip = grip
        self.max_steering = max_steering
        xy = waypoints.xy
        ends = np.roll(xy, -1, axis=0) if waypoints.closed else xy[1:]
        self._starts = xy[: len(ends)]
        self._segments = ends - self._starts
        self._lengths2 = np.maximum(np.einsum("ij,ij->i", self._segments, self._segments), 1e-12)

    def nearest_segment(self, xy) -> int:
        """Index of the segment (and of its first waypoint) nearest the point xy."""
        d = np.asarray(xy, np.float64) - self._starts
        t = np.clip(np.einsum("ij,ij->i", d, self._segments) / self._lengths2, 0.0, 1.0)
        gap = d - t[:, None] * self._segments
        return int(np.argmin(np.einsum("ij,ij->i", gap, gap)))

    def __call__(self, state: SimState) -> tuple[float, float]:
        """(speed_ref, steering_ref) for the car's state."""
        x, y, yaw = (float(v) for v in state.pose)
        i = self.nearest_segment((x, y))
        tx, ty = self.waypoints.xy[i]
        left = -math.sin(yaw) * (tx - x) + math.cos(yaw) * (ty - y)
        speed = self.speed_scale * float(self.waypoints.speed[i])
        steering = math.atan(2.0 * self.wheelbase * left / self.lookahead**2)
        v = max(speed, float(state.speed), 1e-6)
        limit = min(math.atan(self.grip * GRAVITY * self.wheelbase / v**2), self.max_steering)
        return speed, min(max(steering, -limit), limit)
