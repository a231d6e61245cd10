"""Follow-the-Gap (Sezer and Gokasan 2012) on the range readings alone, made to work with a sparse scan."""

from __future__ import annotations

import math

import numpy as np

from f1tenth_mj.sim.base import SimConfig, SimState
from f1tenth_mj.vehicle import VehicleParams

RESOLUTION = math.radians(1.0)
"""Spacing of the candidate headings the gaps are found among (rad)."""
WALL_SPACING = 0.05
"""Largest spacing of the points put on a wall between two neighbouring hits (m)."""


class FollowTheGap:
    """Bubble every obstacle point by the car's half width, find the widest run of free headings, aim at its deepest.

    The obstacle points are the beams' hits, and the walls between neighbouring hits too close together for
    the car to pass between them (with the paper's 10 beams over 180 degrees the beams lie 20 degrees apart, so
    most of a wall is never hit). Sezer's safety bubble, of radius half the car's width plus `clearance`, goes
    round every point, not only the nearest (as the disparity extender does), since a sparse scan may hit each
    obstacle once. A heading's free distance is how far a ray from the car runs before entering a bubble;
    the gaps are the runs of headings free farther than `free_distance` (the deepest headings when none is),
    the widest gap wins and the car aims at its farthest heading, of equally far ones the middle: the farthest
    free heading points along the track. The headings reach at most `max_aim` either side of the nose: one
    farther off (seen through the inside of a wide hairpin) the car cannot turn to before it meets what
    blocks the nearer ones (at its tightest radius, 0.78 m, a 60-degree turn takes 0.8 m).

    The steering is pure pursuit's arc to the point `lookahead` metres along the aim, blended with the current
    steering angle by `smoothing` (a 10 Hz decision on 20-degree beams jitters). The speed is the one that
    still stops within the clear distance straight ahead at `brake_share` of the car's braking, where each
    beam stands for its whole sector (whatever it hit may lie anywhere in it, so nothing slips between two
    beams), and that holds the arc within the plan's share of the friction limit, v^2 tan|delta| / L <=
    plan_grip mu g (the MuJoCo car's tyres slide well before the kinematic model's limit).
    """

    def __init__(self, config: SimConfig, params: VehicleParams | None = None, clearance: float = 0.1,
                 free_distance: float = 1.5, lookahead: float = 1.0, smoothing: float = 0.3,
                 brake_share: float = 0.35, max_aim: float = math.radians(60.0), stop_margin: float = 0.3,
                 min_speed: float = 1.0):
        for name, value in (("clearance", clearance), ("free_distance", free_distance), ("lookahead", lookahead),
                            ("brake_share", brake_share), ("max_aim", max_aim), ("min_speed", min_speed)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not 0 <= smoothing < 1:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing!r}")
        if not 0 <= stop_margin < config.max_range:
            raise ValueError(f"stop_margin must be in [0, max_range={config.max_range}), got {stop_margin!r}")
        self.config = config
        self.params = params or VehicleParams()
        self.radius = self.params.width / 2 + clearance
        self.passage = 2 * self.radius
        self.free_distance = free_distance
        self.lookahead = lookahead
        self.smoothing = smoothing
        self.brake_share = brake_share
        self.stop_margin = stop_margin
        self.min_speed = min(min_speed, self.params.max_speed)
        angles = config.beam_angles
        self.directions = np.c_[np.cos(angles), np.sin(angles)]
        reach = min(config.fov / 2, max_aim)
        self.headings = np.linspace(-reach, reach, max(round(2 * reach / RESOLUTION), 1) + 1)
        self._units = np.c_[np.cos(self.headings), np.sin(self.headings)]
        # Half a beam's sector: half the spacing (the whole field of view for a single beam).
        half_sector = config.fov / (2 * (config.num_beams - 1)) if config.num_beams > 1 else config.fov / 2
        self._beside_ahead = np.abs(angles) - half_sector  # angle from straight ahead to each sector's edge

    def __call__(self, state: SimState) -> tuple[float, float]:
        """(speed_ref, steering_ref) from the state's range readings (and its current steering angle)."""
        ranges = np.clip(np.nan_to_num(np.asarray(state.ranges, dtype=float), nan=0.0), 0.0, self.config.max_range)
        if ranges.shape != (len(self.directions),):
            raise ValueError(f"expected {len(self.directions)} ranges, got shape {ranges.shape}")
        free = self.free_distances(self.obstacle_points(ranges))
        aim = float(self.headings[self._target(free)])
        params = self.params
        goal = max(min(self.lookahead, float(free.max())), 1e-6)
        steering = math.atan2(2.0 * params.wheelbase * math.sin(aim), goal)
        steering = self.smoothing * float(state.steering) + (1.0 - self.smoothing) * steering
        steering = min(max(steering, -params.max_steering), params.max_steering)
        return self._speed(self.clear_ahead(ranges), steering), steering

    def obstacle_points(self, ranges: np.ndarray) -> np.ndarray:
        """Points (M, 2) in the car frame: the hits, and walls sampled between neighbouring hits the car cannot pass between."""
        hit = ranges < self.config.max_range
        hits = ranges[:, None] * self.directions
        chords = np.linalg.norm(np.diff(hits, axis=0), axis=1)
        walled = hit[:-1] & hit[1:] & (chords < self.passage)
        if not walled.any():
            return hits[hit]
        samples = int(math.ceil(chords[walled].max() / WALL_SPACING)) + 1
        share = np.linspace(0.0, 1.0, samples)[None, :, None]
        start, end = hits[:-1][walled][:, None], hits[1:][walled][:, None]
        return np.concatenate([hits[hit], (start + share * (end - start)).reshape(-1, 2)])

    def free_distances(self, points: np.ndarray) -> np.ndarray:
        """How far (m) a ray along each heading runs before it enters the bubble round a point (at most max_range)."""
        free = np.full(len(self.headings), self.config.max_range)
        if len(points) == 0:
            return free
        along = self._units @ points.T  # (headings, points): each point's distance along each ray
        across_sq = (points**2).sum(axis=1)[None, :] - along**2
        inside = np.sqrt(np.maximum(self.radius**2 - across_sq, 0.0))
        entry = np.where((across_sq < self.radius**2) & (along > 0), along - inside, np.inf)
        return np.clip(entry.min(axis=1, initial=np.inf), 0.0, free)

    def clear_ahead(self, ranges: np.ndarray) -> float:
        """Distance (m) clear straight ahead: the nearest reading whose sector, widened by the bubble, covers it."""
        bubble = np.arcsin(np.minimum(1.0, self.radius / np.maximum(ranges, 1e-6)))
        covering = self._beside_ahead <= bubble
        return float(ranges[covering].min(initial=self.config.max_range))

    def _target(self, free: np.ndarray) -> int:
        """Index of the heading to aim at: the farthest heading of the widest free gap."""
        open_ = free >= min(self.free_distance, float(free.max()))
        # Runs of consecutive open headings: starts and ends from the edges of the padded mask.
        edges = np.diff(np.concatenate([[0], open_.astype(int), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        widest = int(np.argmax(ends - starts))
        start, end = starts[widest], ends[widest]
        middle = (start + end - 1) / 2
        deepest = start + np.flatnonzero(free[start:end] >= free[start:end].max() - 1e-9)
        # Nearest the middle; of two as near, the one nearer straight ahead (so mirrored scans mirror the aim).
        return int(deepest[np.lexsort((np.abs(self.headings[deepest]), np.abs(deepest - middle)))[0]])

    def _speed(self, distance: float, steering: float) -> float:
        """Fastest speed that stops within the distance and holds the arc within the friction limit."""
        params = self.params
        stopping = math.sqrt(2.0 * self.brake_share * params.max_decel * max(distance - self.stop_margin, 0.0))
        curvature = abs(math.tan(steering)) / params.wheelbase
        cornering = math.sqrt(params.plan_grip * params.max_lateral_accel / curvature) if curvature > 1e-9 else math.inf
        return max(self.min_speed, min(params.max_speed, stopping, cornering))
