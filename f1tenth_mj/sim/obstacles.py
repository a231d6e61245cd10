"""Random square obstacles along a track: inside it, clear of the start, never blocking its whole width."""

from __future__ import annotations

import numpy as np

from f1tenth_mj.vehicle import VehicleParams

_CAR = VehicleParams()
# How far (m) a square's centre may project from the arc length and offset it was drawn at.
_CONSISTENT = 0.05


def sample_obstacles(
    track,
    rng: np.random.Generator,
    count: int,
    size: float = 0.6,
    ahead: float = 3.0,
    behind: float = 1.0,
    min_gap: float = _CAR.width + 0.4,
    window: float = _CAR.length,
    margin: float = 0.05,
    max_tries: int = 200,
    start_s: float = 0.0,
) -> np.ndarray:
    """Squares (count, 3) as x, y, yaw of their centres, yaw along the center line's heading (sides along the track).

    Each square lies wholly inside the track widths (with `margin` to spare), no part of it within `ahead`
    metres ahead of the start (arc length `start_s`, default the start line) or `behind` metres behind it, and squares do not overlap. Among the
    squares less than `size + window` apart along the line, a gap of at least `min_gap` (default: the car's
    width and 0.4 m) stays free across the width, so the car can always pass. Rejection sampling with at most
    `max_tries` tries per square; raises ValueError when the track leaves no room.
    """
    if count < 0:
        raise ValueError(f"count must be non-negative, got {count!r}")
    for name, value in (("size", size), ("min_gap", min_gap), ("max_tries", max_tries)):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    line, length = track.centerline, track.length
    half = size / 2
    placed: list[tuple[float, float]] = []  # (s, offset) of each square
    for _ in range(count):
        for _ in range(max_tries):
            s = rng.uniform(0.0, length)
            w_left, w_right = track.width_at(s)
            low, high = -w_right + half + margin, w_left - half - margin
            if high < low:
                continue
            offset = rng.uniform(low, high)
            if _acceptable(track, placed, s, offset, half, ahead, behind, min_gap, window, margin, start_s):
                placed.append((s, offset))
                break
        else:
            raise ValueError(
                f"could not place obstacle {len(placed) + 1} of {count} (size {size} m, gap {min_gap} m) on track "
                f"{track.name!r} in {max_tries} tries: the track is too narrow or short for them"
            )
    if not placed:
        return np.zeros((0, 3))
    s, offset = np.array(placed).T
    xy = line.point_at(s) + offset[:, None] * _normals_at(line, s)
    return np.column_stack([xy, line.heading_at(s)])


def _normals_at(line, s: np.ndarray) -> np.ndarray:
    """Left unit normals (M, 2) of the line at arc lengths s."""
    heading = line.heading_at(s)
    return np.stack([-np.sin(heading), np.cos(heading)], axis=-1)


def _acceptable(track, placed, s, offset, half, ahead, behind, min_gap, window, margin, start_s=0.0) -> bool:
    """Whether a square at (s, offset) keeps every rule, given the squares already placed."""
    length = track.length
    if -behind - half < _wrapped(s - start_s, length) < ahead + half:
        return False
    line = track.centerline
    center = line.point_at(s) + offset * _normals_at(line, np.array([s]))[0]
    # Inside a corner tighter than the offset the normals cross: the point belongs to another part of the line.
    own = line.project(center)
    if abs(_wrapped(own.s - s, length)) > _CONSISTENT or abs(own.offset - offset) > _CONSISTENT:
        return False
    heading = float(line.heading_at(s))
    # Corners and edge midpoints: a square this small against the track's curvature cannot bulge out between them.
    unit = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.float64)
    c, si = np.cos(heading), np.sin(heading)
    points = center + half * unit @ np.array([[c, si], [-si, c]])
    projection = line.project(points)
    w_left, w_right = track.width_at(projection.s)
    if np.any(projection.offset > w_left - margin) or np.any(projection.offset < -w_right + margin):
        return False
    others = np.array(placed).reshape(-1, 2)
    if len(others):
        xy = line.point_at(others[:, 0]) + others[:, 1:] * _normals_at(line, others[:, 0])
        # Disjoint circumscribed circles: squares that cannot overlap at any relative yaw.
        if np.any(np.linalg.norm(xy - center, axis=1) < 2 * np.sqrt(2) * half):
            return False
    squares = np.concatenate([others, [[s, offset]]])
    return all(_passable(track, squares, s_i, half, min_gap, half * 2 + window) for s_i in squares[:, 0])


def _passable(track, squares: np.ndarray, s: float, half: float, min_gap: float, window: float) -> bool:
    """Whether the squares within `window` along the line of arc length s leave a lateral gap of min_gap at s."""
    near = np.abs(_wrapped(squares[:, 0] - s, track.length)) < window
    w_left, w_right = track.width_at(s)
    # Equal squares: sorted by offset, each one's gap to the next is a free stretch (or negative, none).
    offsets = np.sort(squares[near, 1])
    gaps = np.concatenate([offsets - half, [w_left]]) - np.concatenate([[-w_right], offsets + half])
    return bool(np.max(gaps) >= min_gap)


def _wrapped(ds, length: float):
    """Arc-length differences wrapped to [-length / 2, length / 2)."""
    return (np.asarray(ds) + length / 2) % length - length / 2


def sample_waypoint_obstacles(
    waypoints: np.ndarray,
    rng: np.random.Generator,
    size: float = 0.55,
    draws: int = 8,
    skip: int = 5,
    spacing: int = 4,
    first: int = 0,
    grid=None,
) -> np.ndarray:
    """The paper code's obstacles: axis-aligned squares (K, 3) (x, y, yaw = 0 of their centres) on a path.

    `draws` waypoint indices are drawn uniformly from [skip, N - skip) of the N waypoints (N, 2), counted from
    waypoint `first` (the one at the start), and sorted; an index within `spacing` of the one before it in that
    order is dropped (1 to 6 of 8 remain on the authors' 38-waypoint Porto path, 2.7 on average). Each square's
    lower-left corner is at its waypoint, snapped to the corner of the grid cell (a MapSpec) that holds it when
    a grid is given: the obstacles sit on the path itself, and may block it.
    """
    waypoints = np.asarray(waypoints, dtype=np.float64)
    n = len(waypoints)
    if waypoints.ndim != 2 or waypoints.shape[1] != 2 or n <= 2 * skip:
        raise ValueError(f"waypoints must be (N, 2) with N > 2 skip = {2 * skip}, got shape {waypoints.shape}")
    for name, value in (("size", size), ("draws", draws), ("spacing", spacing)):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    indices = np.sort(rng.integers(skip, n - skip, draws))
    kept = indices[np.diff(indices, prepend=indices[0] - spacing - 1) > spacing]
    corners = waypoints[(kept + first) % n]
    if grid is not None:
        rows, cols = grid.world_to_pixel(corners)
        # The corner of the cell, not its centre: back from pixel_to_world's centres by half a cell.
        corners = grid.pixel_to_world(rows, cols) - grid.resolution / 2
    return np.column_stack([corners + size / 2, np.zeros(len(corners))])
