"""Occupancy-grid maps drawn from closed curves of a given width, and the specs of the built-in tracks.

A track is a periodic spline through control points; cells whose centre lies within half the width of
the curve are free, every other cell is wall.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from f1tenth_mj.line import ClosedLine
from f1tenth_mj.maps import MapSpec, save_map

MIN_RADIUS = 1.0
"""Smallest radius (m) of the center line: the car turns no tighter than about 0.8 m."""
MIN_WALL = 0.3
"""Thinnest wall (m) allowed between two passes of the track."""


@dataclasses.dataclass(frozen=True)
class TrackSpec:
    """A generated track: a closed curve through control points, driven counter-clockwise from the first."""

    name: str
    """Name of the track (its folder in assets/tracks/)."""
    control_points: tuple[tuple[float, float], ...]
    """Points (x, y) in metres the center line passes through, counter-clockwise; the first is the start."""
    width: float
    """Track width (m), wall to wall."""
    resolution: float = 0.05
    """Side of one grid cell (m)."""
    border: float = 1.0
    """Wall (m) kept around the track up to the edge of the image."""

    def centerline(self) -> ClosedLine:
        """The center line, sampled at a quarter of a cell."""
        return ClosedLine(np.asarray(self.control_points, dtype=np.float64), spacing=self.resolution / 4)


def check(spec: TrackSpec, line: ClosedLine | None = None) -> None:
    """Raises ValueError when the track turns tighter than MIN_RADIUS or passes too close to itself."""
    line = spec.centerline() if line is None else line
    if spec.width <= 0 or spec.resolution <= 0 or spec.border < 0:
        raise ValueError(f"track {spec.name!r}: width, resolution and border must be positive, got "
                         f"{spec.width!r}, {spec.resolution!r}, {spec.border!r}")
    tightest = 1.0 / np.abs(line.curvature).max()
    if tightest < max(MIN_RADIUS, spec.width / 2):
        at = line.xy[np.argmax(np.abs(line.curvature))].round(2).tolist()
        raise ValueError(f"track {spec.name!r}: radius {tightest:.2f} m at {at} is below {MIN_RADIUS} m "
                         f"(or half the width)")
    # Two points closer than a width plus a wall, but farther apart along the curve than a half-circle
    # of that diameter, belong to different passes of the track.
    reach = spec.width + MIN_WALL
    pairs = cKDTree(line.xy).query_pairs(reach, output_type="ndarray")
    gap = np.abs(line.s[pairs[:, 0]] - line.s[pairs[:, 1]])
    gap = np.minimum(gap, line.length - gap)
    crossing = pairs[gap > 0.5 * np.pi * reach]
    if len(crossing):
        at = line.xy[crossing[0]].round(2).tolist()
        raise ValueError(f"track {spec.name!r}: passes at {at} are closer than width + {MIN_WALL} m wall")


def rasterise(spec: TrackSpec) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The free grid (H, W), row 0 at the top, and the map origin (x, y, yaw) of its lower-left corner."""
    line = spec.centerline()
    check(spec, line)
    half = spec.width / 2
    # The corner on a whole number of cells keeps the origin in the YAML readable.
    lo = np.round(np.floor((line.xy.min(axis=0) - half - spec.border) / spec.resolution) * spec.resolution, 9)
    shape = np.ceil((line.xy.max(axis=0) + half + spec.border - lo) / spec.resolution).astype(int)
    x = lo[0] + (np.arange(shape[0]) + 0.5) * spec.resolution
    y = lo[1] + (np.arange(shape[1])[::-1] + 0.5) * spec.resolution  # row 0 is the top
    cells = np.stack(np.meshgrid(x, y), axis=-1).reshape(-1, 2)
    distance, _ = cKDTree(line.xy).query(cells, distance_upper_bound=half + spec.resolution)
    free = (distance <= half).reshape(shape[1], shape[0])
    return free, (float(lo[0]), float(lo[1]), 0.0)


def write_track(spec: TrackSpec, yaml_path) -> MapSpec:
    """Draws the track and writes it as a map YAML + PNG."""
    free, origin = rasterise(spec)
    return save_map(yaml_path, free, spec.resolution, origin)


BUILTIN = {
    spec.name: spec
    for spec in (
        # Small and simple like the paper's Porto: an oval of 2 m ends, a slight bend at the back.
        TrackSpec("oval_small", width=1.5, control_points=(
            (0.0, 0.0), (3.0, 0.0), (6.0, 0.0), (7.41, 0.59), (8.0, 2.0), (7.41, 3.41), (6.0, 4.0),
            (3.0, 4.1), (0.0, 4.4), (-3.0, 4.0), (-4.41, 3.41), (-5.0, 2.0), (-4.41, 0.59), (-3.0, 0.0),
        )),
        # Two hairpins of radius 1.5 m, a chicane on the main straight and four 2 m corners.
        TrackSpec("hairpins", width=1.4, control_points=(
            (0.0, 0.0), (3.0, 0.0), (4.75, 0.5), (6.5, 0.0), (8.25, -0.5), (10.0, 0.0), (12.0, 0.0),
            (13.41, 0.59), (14.0, 2.0), (14.0, 5.0), (14.0, 8.0), (13.56, 9.06), (12.5, 9.5),
            (11.44, 9.06), (11.0, 8.0), (11.0, 6.5), (11.0, 5.0), (10.56, 3.94), (9.5, 3.5),
            (8.44, 3.94), (8.0, 5.0), (8.0, 7.5), (8.0, 10.0), (7.41, 11.41), (6.0, 12.0),
            (4.0, 12.0), (2.0, 10.8), (0.0, 10.5), (-1.41, 9.91), (-2.0, 8.5), (-2.0, 5.0),
            (-2.0, 2.0), (-1.41, 0.59),
        )),
        # As narrow as the paper's Porto, for racing among obstacles: a 2.5 m corner, two 1.5 m hairpins, a 2 m
        # right-hander and a chicane; 1.45 m leaves the default obstacles (0.6 m) the gap the car needs.
        TrackSpec("narrow", width=1.45, control_points=(
            (0.0, 0.0), (3.0, 0.0), (5.5, 0.0), (7.0, 0.0), (8.25, 0.33), (9.17, 1.25), (9.5, 2.5), (9.5, 4.0),
            (9.5, 5.5), (9.3, 6.25), (8.75, 6.8), (8.0, 7.0), (7.25, 6.8), (6.7, 6.25), (6.5, 5.5), (6.5, 5.0),
            (6.23, 4.0), (5.5, 3.27), (4.5, 3.0), (3.0, 3.0), (1.5, 3.0), (0.5, 3.5), (-0.5, 3.5), (-1.5, 3.0),
            (-3.0, 3.0), (-5.0, 3.0), (-5.75, 2.8), (-6.3, 2.25), (-6.5, 1.5), (-6.3, 0.75), (-5.75, 0.2),
            (-5.0, 0.0), (-3.0, 0.0),
        )),
        # A long circuit: main straight, a long sweeper, esses on the back straight, a technical infield.
        TrackSpec("long_circuit", width=2.0, control_points=(
            (0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0), (20.0, 0.0), (22.83, 1.17), (24.0, 4.0), (24.0, 8.0),
            (25.46, 11.54), (29.0, 13.0), (32.0, 13.0), (34.83, 14.17), (36.0, 17.0), (34.83, 19.83),
            (32.0, 21.0), (27.0, 21.0), (22.0, 19.8), (17.0, 21.0), (14.0, 21.0), (11.88, 20.12),
            (11.0, 18.0), (11.0, 14.0), (10.12, 11.88), (8.0, 11.0), (4.0, 11.0), (1.88, 10.12),
            (1.0, 8.0), (0.12, 5.88), (-2.0, 5.0), (-4.12, 4.12), (-5.0, 2.0), (-4.41, 0.59), (-3.0, 0.0),
        )),
    )
}
"""The built-in tracks by name."""
