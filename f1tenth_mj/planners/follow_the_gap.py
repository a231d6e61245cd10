"""Follow-the-Gap (Sezer and Gokasan 2012) on the range readings alone."""

from __future__ import annotations

import math

import numpy as np

from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.vehicle import VehicleParams

AIMS = ("middle", "deepest")
"""Where in the widest gap the planner aims: its middle beam, or its farthest reading."""


class FollowTheGap:
    """Bubble the nearest obstacle, find the widest run of free beams, steer along the arc to its best point.

    A beam is free when it reads farther than `free_distance` and lies outside the safety bubble of radius
    `bubble_radius` around the nearest reading. The steering points the wheels at the aim; the speed is the one that can still stop within the free distance ahead of the aim (at `brake_share` of the
    car's braking) and that keeps the arc's lateral acceleration within the friction limit.
    """

    def __init__(self, config: SimConfig, params: VehicleParams | None = None, bubble_radius: float = 0.4,
                 free_distance: float = 1.5, aim: str = "middle", brake_share: float = 0.5,
                 stop_margin: float = 0.3, min_speed: float = 1.0):
        if aim not in AIMS:
            raise ValueError(f"aim must be one of {AIMS}, got {aim!r}")
        for name, value in (("bubble_radius", bubble_radius), ("free_distance", free_distance),
                            ("brake_share", brake_share), ("min_speed", min_speed)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not 0 <= stop_margin < config.max_range:
            raise ValueError(f"stop_margin must be in [0, max_range={config.max_range}), got {stop_margin!r}")
        self.config = config
        self.params = params or VehicleParams()
        self.angles = config.beam_angles
        self.bubble_radius = bubble_radius
        self.free_distance = free_distance
        self.aim = aim
        self.brake_share = brake_share
        self.stop_margin = stop_margin
        self.min_speed = min(min_speed, self.params.max_speed)

    def __call__(self, state: SimState) -> tuple[float, float]:
        """(speed_ref, steering_ref) from the state's range readings."""
        ranges = np.clip(np.nan_to_num(np.asarray(state.ranges, dtype=float), nan=0.0), 0.0, self.config.max_range)
        if ranges.shape != self.angles.shape:
            raise ValueError(f"expected {len(self.angles)} ranges, got shape {ranges.shape}")
        target = self._target(ranges)
        angle, distance = float(self.angles[target]), float(ranges[target])
        # Steer straight at the gap (Sezer's heading to the gap centre): an arc to a far point would bulge
        # outwards, into the outer wall of a bend.
        steering = min(max(angle, -self.params.max_steering), self.params.max_steering)
        return self._speed(distance, steering), steering

    def _target(self, ranges: np.ndarray) -> int:
        """Index of the beam to aim at: the best beam of the widest free gap (the farthest beam if none)."""
        nearest = int(np.argmin(ranges))
        # The bubble covers the beams whose directions pass within bubble_radius of the nearest reading.
        half_angle = math.asin(min(1.0, self.bubble_radius / max(float(ranges[nearest]), 1e-6)))
        bubble = np.abs(self.angles - self.angles[nearest]) <= half_angle
        free = (ranges > self.free_distance) & ~bubble
        if not free.any():
            return int(np.argmax(ranges))
        # Runs of consecutive free beams: starts and ends from the edges of the padded mask.
        edges = np.diff(np.concatenate([[0], free.astype(int), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        widest = int(np.argmax(ends - starts))
        start, end = starts[widest], ends[widest]
        middle = (start + end - 1) / 2
        if self.aim == "middle":
            return int(round(middle))
        # The farthest reading; of equally far ones (misses read max_range), the one nearest the middle.
        deepest = start + np.flatnonzero(ranges[start:end] >= ranges[start:end].max() - 1e-9)
        return int(deepest[np.argmin(np.abs(deepest - middle))])

    def _speed(self, distance: float, steering: float) -> float:
        """Fastest speed that stops within the free distance and holds the arc within the friction limit."""
        params = self.params
        stopping = math.sqrt(2.0 * self.brake_share * params.max_decel * max(distance - self.stop_margin, 0.0))
        curvature = abs(math.tan(steering)) / params.wheelbase
        cornering = math.sqrt(params.max_lateral_accel / curvature) if curvature > 1e-9 else math.inf
        return max(self.min_speed, min(params.max_speed, stopping, cornering))
