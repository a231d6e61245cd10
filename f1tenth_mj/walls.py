"""Walls from an occupancy grid: thin oriented boxes along the simplified free-space boundary.

MuJoCo collides a mesh as its convex hull, so a ring of wall would fill the track; the collision
geometry is instead one thin box per segment of the simplified boundary contours, with its free face
on the boundary. The extruded mesh of `wall_mesh` is for rendering only.
"""

from __future__ import annotations

import dataclasses

import contourpy
import numpy as np
import scipy.ndimage
import trimesh

from f1tenth_mj.maps import MapSpec

WALL_HEIGHT = 0.25
"""Height of the walls (m): above the car's lidar and body."""

TOLERANCE = 0.75
"""Douglas-Peucker tolerance (cells): the contour's own staircase deviates by half a cell."""

MIN_ISLAND_AREA = 1.0
"""Free pockets smaller than this (m^2) cannot hold a car or a track; their walls are dropped."""


@dataclasses.dataclass(frozen=True)
class WallBoxes:
    """Thin boxes standing on the floor, one per boundary segment, in world coordinates."""

    centers: np.ndarray
    """(K, 2) box centres (x, y)."""
    half_lengths: np.ndarray
    """(K,) half lengths along the segment."""
    yaws: np.ndarray
    """(K,) segment directions, counter-clockwise from +x."""
    half_thickness: float
    """Half thickness of every box, across the segment."""
    height: float
    """Height of every box; each stands on z = 0."""

    def __len__(self) -> int:
        """Number of boxes."""
        return len(self.centers)


def connected_free(map: MapSpec, points) -> np.ndarray:
    """The free cells (H, W) reachable from any of the world points (N, 2), moving between edge neighbours."""
    rows, cols = map.world_to_pixel(np.atleast_2d(points))
    labels, _ = scipy.ndimage.label(map.free)
    inside = (rows >= 0) & (rows < map.shape[0]) & (cols >= 0) & (cols < map.shape[1])
    seeds = np.unique(labels[rows[inside], cols[inside]])
    seeds = seeds[seeds > 0]
    if len(seeds) == 0:
        raise ValueError(f"{map.yaml_path}: none of the {len(rows)} points lies in a free cell")
    return np.isin(labels, seeds)


def boundary_polylines(map: MapSpec, tolerance: float = TOLERANCE, region: np.ndarray | None = None) -> list[np.ndarray]:
    """Closed world polylines (P, 2) along the boundary of the free cells, simplified, free space on the right.

    `tolerance` is the Douglas-Peucker tolerance in cells; `region` (H, W) restricts the free cells
    (e.g. to those of the track, from `connected_free`). Each polyline repeats its first point at the end.
    """
    if tolerance < 0:
        raise ValueError(f"tolerance must be non-negative, got {tolerance!r}")
    free = map.free if region is None else map.free & region
    rows, cols = np.flatnonzero(free.any(axis=1)), np.flatnonzero(free.any(axis=0))
    if len(rows) == 0:
        raise ValueError(f"{map.yaml_path}: no free cells to build walls around")
    # Contours only where free cells are; a ring of non-free cells around them closes every contour
    # (off the grid is not free).
    top, left = rows[0] - 1, cols[0] - 1
    free = np.pad(free[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1], 1).astype(np.float64)
    # Level 0.5 between cell centres lies on the cell edges. In index space (x = column, y = row),
    # contourpy leaves the higher values (free) on the left; a saddle of two diagonal free cells
    # counts as closed, so walls touching at a corner do not leak.
    lines = contourpy.contour_generator(z=free, line_type=contourpy.LineType.Separate).lines(0.5)
    cell_area = map.resolution**2
    polylines = []
    for line in lines:
        if len(line) < 4:
            continue
        # Positive signed area: the outline of a free pocket (free inside, in index space).
        area = 0.5 * np.sum(line[:-1, 0] * line[1:, 1] - line[1:, 0] * line[:-1, 1]) * cell_area
        if 0 < area < MIN_ISLAND_AREA:
            continue
        simplified = line[_douglas_peucker_closed(line, tolerance)]
        # Image rows grow downwards, so the world frame is mirrored: free space ends on the right.
        polylines.append(map.pixel_to_world(simplified[:, 1] + top, simplified[:, 0] + left))
    return polylines


def wall_boxes(
    map: MapSpec,
    region: np.ndarray | None = None,
    thickness: float | None = None,
    height: float = WALL_HEIGHT,
    tolerance: float = TOLERANCE,
) -> WallBoxes:
    """The collision boxes around a map's free cells (or those of `region`); one cell thick by default.

    One cell keeps the boxes inside even the thin walls of the race-track database maps.
    """
    thickness = map.resolution if thickness is None else float(thickness)
    if thickness <= 0 or height <= 0:
        raise ValueError(f"wall thickness and height must be positive, got {thickness!r} and {height!r}")
    starts, ends = [], []
    for polyline in boundary_polylines(map, tolerance, region):
        starts.append(polyline[:-1])
        ends.append(polyline[1:])
    start, end = np.concatenate(starts), np.concatenate(ends)
    delta = end - start
    length = np.hypot(delta[:, 0], delta[:, 1])
    keep = length > 1e-9
    start, delta, length = start[keep], delta[keep], length[keep]
    direction = delta / length[:, None]
    # Free space is on the right of each segment, so the left normal points into the wall.
    into_wall = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
    centers = start + 0.5 * delta + 0.5 * thickness * into_wall
    return WallBoxes(
        centers=centers,
        half_lengths=0.5 * length,
        yaws=np.arctan2(direction[:, 1], direction[:, 0]),
        half_thickness=0.5 * thickness,
        height=float(height),
    )


def wall_mesh(map: MapSpec, boxes: WallBoxes | None = None) -> trimesh.Trimesh:
    """A single mesh of the wall boxes, each lengthened to close the corners; for rendering only."""
    boxes = wall_boxes(map) if boxes is None else boxes
    unit = trimesh.creation.box(extents=(2.0, 2.0, 1.0))
    unit.apply_translation((0.0, 0.0, 0.5))
    # Lengthening by the half thickness fills the notch where two boxes meet at an angle.
    half_lengths = boxes.half_lengths + boxes.half_thickness
    scale = np.stack([half_lengths, np.full_like(half_lengths, boxes.half_thickness)], axis=1)
    c, s = np.cos(boxes.yaws)[:, None], np.sin(boxes.yaws)[:, None]
    local = unit.vertices[None, :, :2] * scale[:, None, :]
    x = boxes.centers[:, None, 0] + c * local[..., 0] - s * local[..., 1]
    y = boxes.centers[:, None, 1] + s * local[..., 0] + c * local[..., 1]
    z = np.broadcast_to(unit.vertices[None, :, 2] * boxes.height, x.shape)
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    faces = (unit.faces[None] + len(unit.vertices) * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _douglas_peucker_closed(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the vertices a closed polyline (first point repeated last) keeps under Douglas-Peucker."""
    # No installed library offers Douglas-Peucker (shapely is not a dependency). A closed line is
    # split at its first point and the point farthest from it, and each half simplified.
    far = int(np.argmax(np.linalg.norm(points - points[0], axis=1)))
    keep = np.zeros(len(points), dtype=bool)
    keep[[0, far, len(points) - 1]] = True
    stack = [(0, far), (far, len(points) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        chord = points[j] - points[i]
        rel = points[i + 1 : j] - points[i]
        norm = np.hypot(*chord)
        dist = np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / norm if norm > 0 else np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return np.flatnonzero(keep)
