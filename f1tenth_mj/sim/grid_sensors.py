"""The paper code's crash test and range finder on the occupancy grid: a point, and a ray march.

The authors' simulator treats the car as a point that crashes when it lies within `clearance` of an occupied
cell (by the grid's distance transform), off the grid, or inside an obstacle; its range finder marches each
beam in `steps` equal steps up to the maximum range and reads the index of the first blocked sample (the last
index when none is), scaled to metres. `SimConfig.collision = "point"` and `SimConfig.range_finder = "march"`
select them in both simulators, in place of the car's footprint and the ray casts against the wall boxes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from f1tenth_mj.maps import MapSpec
from f1tenth_mj.sim.base import SimConfig


class GridSensor:
    """Blocked points of a map grid (near a wall, off the grid, or inside a square obstacle), and ray marches."""

    def __init__(self, grid: MapSpec, clearance: float, obstacle_size: float):
        if not clearance >= 0:
            raise ValueError(f"clearance must be non-negative, got {clearance!r}")
        self.grid = grid
        # Distance (m) of every cell's centre to the nearest occupied cell's centre: 0 on occupied cells.
        distance = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution
        self._near_wall = distance < clearance
        self._half = obstacle_size / 2
        self._obstacles = np.zeros((0, 3))
        self._squares: list[tuple[float, float, float, float]] = []
        x0, y0, yaw = grid.origin
        # One point at a time (the crash test of every control step) in plain Python, where the map is unrotated.
        self._scalar = (float(x0), float(y0), float(grid.resolution), self._near_wall.tolist()) if yaw == 0 else None

    def set_obstacles(self, obstacles) -> None:
        """Square obstacles (K, 3): x, y, yaw of their centres, with the side given at construction."""
        obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self._obstacles = obstacles
        self._squares = [(x, y, math.cos(yaw), math.sin(yaw)) for x, y, yaw in obstacles.tolist()]

    def blocked_point(self, x: float, y: float) -> bool:
        """blocked() of one point (x, y)."""
        if self._scalar is None:
            return bool(self.blocked(np.array([x, y])))
        x0, y0, resolution, near = self._scalar
        col, row = math.floor((x - x0) / resolution), len(near) - 1 - math.floor((y - y0) / resolution)
        if not (0 <= row < len(near) and 0 <= col < len(near[0])) or near[row][col]:
            return True
        half = self._half
        return any(abs(c * (x - ox) + s * (y - oy)) < half and abs(c * (y - oy) - s * (x - ox)) < half
                   for ox, oy, c, s in self._squares)

    def blocked(self, xy) -> np.ndarray:
        """Whether points (..., 2) are off the grid, within the clearance of an occupied cell, or in an obstacle."""
        xy = np.asarray(xy, dtype=np.float64)
        shape = xy.shape[:-1]
        if xy.size == 2 and self._scalar is not None:
            return np.full(shape, self.blocked_point(float(xy.flat[0]), float(xy.flat[1])))
        xy = xy.reshape(-1, 2)
        rows, cols = self.grid.world_to_pixel(xy)
        height, width = self._near_wall.shape
        inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
        blocked = ~inside
        blocked[inside] = self._near_wall[rows[inside], cols[inside]]
        for x, y, yaw in self._obstacles:
            dx, dy = xy[..., 0] - x, xy[..., 1] - y
            c, s = np.cos(yaw), np.sin(yaw)
            blocked |= (np.abs(c * dx + s * dy) < self._half) & (np.abs(-s * dx + c * dy) < self._half)
        return blocked.reshape(shape)

    def march(self, poses, beam_angles, max_range: float, steps: int) -> np.ndarray:
        """Ranges (M, B) from poses (M, 3): max_range j / steps for the first blocked sample j (0-based) at
        max_range (j + 1) / steps along the beam, or max_range (steps - 1) / steps when none is blocked."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        angles = poses[:, 2:3] + np.asarray(beam_angles)[None, :]  # (M, B)
        distances = max_range * np.arange(1, steps + 1) / steps  # (S,)
        directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (M, B, 2)
        points = poses[:, None, None, :2] + distances[None, None, :, None] * directions[:, :, None, :]
        blocked = self.blocked(points)  # (M, B, S)
        first = np.where(blocked.any(axis=-1), blocked.argmax(axis=-1), steps - 1)
        return max_range * first / steps


def grid_sensor(track, config: SimConfig) -> GridSensor | None:
    """The GridSensor a config asks for (point collision or ray march), or None when it asks for neither."""
    if config.collision != "point" and config.range_finder != "march":
        return None
    if track.map is None:
        raise ValueError(
            f"collision={config.collision!r} / range_finder={config.range_finder!r} need an occupancy grid, "
            f"but track {track.name!r} has no map"
        )
    return GridSensor(track.map, config.point_clearance, config.obstacle_size)
