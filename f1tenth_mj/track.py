"""A race track: a closed center line with left and right widths, extracted from an occupancy grid or read
from a center-line CSV in the race-track database format."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import contourpy
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from f1tenth_mj.assets import resolve_map
from f1tenth_mj.grid_cleaning import Cleaning, CleaningLimits, drivable_ring
from f1tenth_mj.line import ClosedLine, PeriodicTable
from f1tenth_mj.maps import MapError, MapSpec, load_map
from f1tenth_mj.numeric_csv import read_number_table

CSV_HEADER = "x_m, y_m, w_tr_right_m, w_tr_left_m"
"""Header of the race-track database center-line CSV (written after '# ')."""
RACELINE_COLUMNS = "s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"
"""Columns of a racing-line CSV (TUM format) lying beside a map; only its x and y are read here."""

EXTRACTED_SPACING = 0.1
"""Vertex spacing (m) of extracted center lines."""
SMOOTHING_CELLS = 2.0
"""Standard deviation, in grid cells, of the smoothing along an extracted center line."""
STRAIGHT_CURVATURE = 0.1
"""Curvature (1/m) below which the center line counts as straight when the default start is chosen."""


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """A closed center line, the free width either side of it, and the map it came from."""

    name: str
    """Name of the track (the map's name unless given)."""
    centerline: ClosedLine
    """Center line in the driving direction, s = 0 at the start line."""
    w_left: np.ndarray
    """Free width (N,) left of the center line at its vertices (m)."""
    w_right: np.ndarray
    """Free width (N,) right of the center line at its vertices (m)."""
    map: MapSpec | None = None
    """The occupancy grid the track lies in (as cleaned), if any."""
    cleaning: Cleaning | None = None
    """What was cleaned from the grid before the center line was extracted; None if it was not extracted."""
    direction_from: str = "default"
    """What set the driving direction: "argument", the CSV file it follows (its name), or "default" (ccw)."""

    def __post_init__(self):
        for side in ("w_left", "w_right"):
            width = np.array(getattr(self, side), dtype=np.float64)
            if width.shape != (len(self.centerline),):
                raise ValueError(f"{side} must have one width per center-line vertex "
                                 f"({len(self.centerline)}), got shape {width.shape}")
            if not np.all(np.isfinite(width) & (width > 0)):
                raise ValueError(f"{side} must be positive and finite, got minimum {np.nanmin(width)!r}")
            width.setflags(write=False)
            object.__setattr__(self, side, width)

    @property
    def length(self) -> float:
        """Length of the center line (m)."""
        return self.centerline.length

    @property
    def direction(self) -> str:
        """The driving direction: "ccw" (counter-clockwise) or "cw"."""
        return "ccw" if _is_ccw(self.centerline.xy) else "cw"

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) on the center line at s = 0, facing the driving direction."""
        x, y = self.centerline.xy[0]
        return float(x), float(y), float(self.centerline.heading[0])

    def width_at(self, s):
        """(w_left, w_right) at arc lengths s (wrapped), interpolated between vertices."""
        left, right = self._width_tables
        return left(s), right(s)

    @functools.cached_property
    def _width_tables(self) -> tuple[PeriodicTable, PeriodicTable]:
        line = self.centerline
        return PeriodicTable(line.s, self.w_left, line.length), PeriodicTable(line.s, self.w_right, line.length)

    @classmethod
    def from_centerline(cls, xy, w_right, w_left, map: MapSpec | None = None, name: str = "track",
                        spacing: float | None = None) -> Track:
        """A track from center-line points (M, 2) in driving order and their widths (M,) or scalars."""
        xy = np.asarray(xy, dtype=np.float64)
        widths = [np.broadcast_to(np.asarray(w, dtype=np.float64), xy.shape[:1]) for w in (w_right, w_left)]
        line = ClosedLine(xy, spacing=spacing)
        return cls(name, line, *_widths_onto(line, xy, widths[1], widths[0]), map=map)

    @classmethod
    def from_map(cls, map_or_path, direction: str | None = None, start=None, centerline_csv=None,
                 name: str | None = None, cleaning: CleaningLimits | None = CleaningLimits()) -> Track:
        """The track of a map: its center line extracted from the grid, or read from `centerline_csv`.

        `direction` is "ccw" or "cw"; `start` (x, y) puts s = 0 at its projection. Both default to those of
        the line the track follows: `centerline_csv`, else a `<name>_centerline.csv` or `<name>_raceline.csv`
        beside the map (as the race-track database ships), else counter-clockwise from the world origin when
        it lies on the track (maps recorded from the start line), else from the middle of the longest
        straight. `cleaning` limits the noise removed from the grid first (None: the grid as it is).
        """
        spec = map_or_path if isinstance(map_or_path, MapSpec) else load_map(map_or_path)
        if direction not in (None, "ccw", "cw"):
            raise ValueError(f"direction must be 'ccw' or 'cw', got {direction!r}")
        name = name or _map_name(spec)
        if centerline_csv is not None:
            xy, w_right, w_left = read_centerline_csv(centerline_csv)
            track = cls.from_centerline(xy, w_right, w_left, map=spec, name=name)
            track = dataclasses.replace(track, direction_from="argument" if direction else Path(centerline_csv).name)
            return track._reordered(direction, start)
        found = drivable_ring(spec, cleaning)
        direction_from = "argument" if direction else "default"
        reference = _reference_line(spec) if direction is None or start is None else None
        if reference is not None:
            path, xy = reference
            if direction is None:
                direction, direction_from = ("ccw" if _is_ccw(xy) else "cw"), path.name
            start = xy[0] if start is None else start
        direction = direction or "ccw"
        walls = _RingWalls.of(found.map, found.ring, found.outer, found.hole)
        line = ClosedLine(walls.center_contour(), spacing=EXTRACTED_SPACING,
                          smoothing=SMOOTHING_CELLS * spec.resolution)
        line = _oriented(line, direction)
        line = _started(line, _default_start(found.map, found.ring, line) if start is None else start)
        return cls(name, line, *walls.widths(line, hole_on_left=direction == "ccw"), map=found.map,
                   cleaning=found.cleaning, direction_from=direction_from)

    def _reordered(self, direction: str | None, start) -> Track:
        """The same track driven in `direction` from the projection of `start` (None keeps either)."""
        line = self.centerline if direction is None else _oriented(self.centerline, direction)
        if start is not None:
            line = _started(line, start)
        if line is self.centerline:
            return self
        w_left, w_right = self.w_left, self.w_right
        if _is_ccw(line.xy) != _is_ccw(self.centerline.xy):
            w_left, w_right = w_right, w_left
        w_left, w_right = _widths_onto(line, self.centerline.xy, w_left, w_right)
        return dataclasses.replace(self, centerline=line, w_left=w_left, w_right=w_right)

    def write_centerline_csv(self, path) -> Path:
        """Writes the center line and widths in the race-track database CSV format."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = np.column_stack([self.centerline.xy, self.w_right, self.w_left])
        np.savetxt(path, rows, fmt="%.6f", delimiter=", ", header=CSV_HEADER)
        return path


def load_track(map_or_name, **kw) -> Track:
    """The track of a map YAML path, a MapSpec, or a built-in track name; keywords go to Track.from_map."""
    if isinstance(map_or_name, MapSpec):
        return Track.from_map(map_or_name, **kw)
    return Track.from_map(resolve_map(map_or_name), **kw)


def read_centerline_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xy (M, 2), w_right (M,), w_left (M,)) from a race-track database CSV, with or without its header."""
    rows = read_number_table(path, ",", "x_m, y_m, w_tr_right_m, w_tr_left_m", "center-line")
    if np.any(rows[:, 2:] <= 0):
        raise ValueError(f"{path}: track widths must be positive")
    return rows[:, :2], rows[:, 2], rows[:, 3]


def _map_name(spec: MapSpec) -> str:
    """The map's YAML stem less a "_map" suffix (the race-track database's <name>_map.yaml), or its folder's
    name for the built-in layout <name>/map.yaml."""
    stem = spec.yaml_path.stem
    return spec.yaml_path.parent.name if stem == "map" else stem.removesuffix("_map")


def _reference_line(spec: MapSpec) -> tuple[Path, np.ndarray] | None:
    """(file, points (M, 2) in driving order) of the center-line or racing-line CSV beside the map, if any."""
    folder, name = spec.yaml_path.parent, _map_name(spec)
    center, race = folder / f"{name}_centerline.csv", folder / f"{name}_raceline.csv"
    if center.is_file():
        return center, read_centerline_csv(center)[0]
    if race.is_file():
        return race, read_number_table(race, ";", RACELINE_COLUMNS, "racing-line")[:, 1:3]
    return None


def _widths_onto(line: ClosedLine, xy: np.ndarray, w_left, w_right) -> tuple[np.ndarray, np.ndarray]:
    """Widths given at points xy, interpolated onto the vertices of a line through them."""
    s = line.project(xy).s
    return (np.interp(line.s, s, w_left, period=line.length),
            np.interp(line.s, s, w_right, period=line.length))


def _is_ccw(xy: np.ndarray) -> bool:
    """Whether the closed polygon through points (M, 2) runs counter-clockwise (encloses a positive signed area)."""
    x, y = np.asarray(xy).T
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0


def _oriented(line: ClosedLine, direction: str) -> ClosedLine:
    """The line, reversed if needed to run counter-clockwise ("ccw") or clockwise ("cw")."""
    if _is_ccw(line.xy) == (direction == "ccw"):
        return line
    return ClosedLine(np.roll(line.xy[::-1], 1, axis=0))


def _started(line: ClosedLine, start) -> ClosedLine:
    """The line resampled so that s = 0 falls at the projection of the point `start` (x, y)."""
    start = np.asarray(start, dtype=np.float64)
    if start.shape != (2,) or not np.all(np.isfinite(start)):
        raise ValueError(f"start must be a point (x, y), got {start!r}")
    s0 = line.project(start[None]).s[0]
    return ClosedLine(line.point_at(line.s + s0))


@dataclasses.dataclass(frozen=True)
class _RingWalls:
    """Distances from the cells around a drivable ring to its outer wall and to its hole (in cells)."""

    spec: MapSpec
    corner: tuple[int, int]
    """(row, column) of the first cell of the window the distances cover."""
    to_outer: np.ndarray
    to_hole: np.ndarray
    specks: np.ndarray
    """World points (K, 2) of wall cells inside the ring that belong to neither wall (noise, pillars)."""

    @classmethod
    def of(cls, spec: MapSpec, ring: np.ndarray, outer: np.ndarray, hole: np.ndarray) -> _RingWalls:
        """The distances over the box around the ring and its hole."""
        rows, cols = np.nonzero(~outer)
        window = tuple(slice(max(v.min() - 2, 0), v.max() + 3) for v in (rows, cols))
        # A margin of outer wall all round: a ring that touches the image border is walled in by it.
        inside = np.pad(~outer[window], 2, constant_values=False)
        away_from_hole = np.pad(~hole[window], 2, constant_values=True)
        specks = np.nonzero(~(ring | outer | hole))
        return cls(spec, (window[0].start - 2, window[1].start - 2),
                   ndimage.distance_transform_edt(inside), ndimage.distance_transform_edt(away_from_hole),
                   spec.pixel_to_world(*specks))

    def center_contour(self) -> np.ndarray:
        """World points (M, 2) of the closed curve halfway between the outer wall and the hole."""
        lines = contourpy.contour_generator(z=self.to_outer - self.to_hole, line_type="Separate").lines(0.0)
        closed = [line for line in lines if len(line) > 3 and np.array_equal(line[0], line[-1])]
        if not closed:
            raise MapError(f"{self.spec.yaml_path}: no closed track found (the center line does not close)")
        line = max(closed, key=len)[:-1]
        return self.spec.pixel_to_world(line[:, 1] + self.corner[0], line[:, 0] + self.corner[1])

    def widths(self, line: ClosedLine, hole_on_left: bool) -> tuple[np.ndarray, np.ndarray]:
        """(w_left, w_right): distances (m) from the vertices to the nearest wall cell's edge on each side."""
        cells = _world_to_cells(self.spec, line.xy) - np.asarray(self.corner)[:, None]
        # Distances run between cell centres; the wall's edge lies half a cell nearer.
        to_outer, to_hole = ((ndimage.map_coordinates(d, cells, order=1) - 0.5) * self.spec.resolution
                             for d in (self.to_outer, self.to_hole))
        w_left, w_right = (to_hole, to_outer) if hole_on_left else (to_outer, to_hole)
        if len(self.specks):
            side = line.project(self.specks).offset > 0
            for width, on_side in ((w_left, side), (w_right, ~side)):
                if on_side.any():
                    gap = cKDTree(self.specks[on_side]).query(line.xy)[0] - 0.5 * self.spec.resolution
                    np.minimum(width, gap, out=width)
        # The center line ignores specks, so it may cross one: keep a sliver of width there, not none.
        floor = 0.25 * self.spec.resolution
        return np.maximum(w_left, floor), np.maximum(w_right, floor)


def _world_to_cells(spec: MapSpec, xy: np.ndarray) -> np.ndarray:
    """Continuous (row, column) coordinates (2, M) of world points, cell centres at whole numbers."""
    origin = spec.pixel_to_world(0.0, 0.0)
    basis = np.stack([spec.pixel_to_world(1.0, 0.0) - origin, spec.pixel_to_world(0.0, 1.0) - origin], axis=1)
    return np.linalg.solve(basis, (np.asarray(xy) - origin).T)


def _default_start(spec: MapSpec, ring: np.ndarray, line: ClosedLine):
    """The world origin when it lies on the track, else the middle of the longest straight."""
    rows, cols = spec.world_to_pixel(np.zeros(2))
    if 0 <= rows < spec.shape[0] and 0 <= cols < spec.shape[1] and ring[rows, cols]:
        return 0.0, 0.0
    window = max(int(round(1.0 / EXTRACTED_SPACING)), 1)
    bend = ndimage.uniform_filter1d(np.abs(line.curvature), size=2 * window + 1, mode="wrap")
    straight = bend < STRAIGHT_CURVATURE
    if straight.all() or not straight.any():
        return line.xy[int(np.argmin(bend))]
    # Runs of straight vertices, rolled so that no run wraps past the end of the array.
    shift = int(np.argmin(straight))
    rolled = np.roll(straight, -shift)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rolled.astype(np.int8), [0]])))
    begins, ends = edges[::2], edges[1::2]
    longest = int(np.argmax(ends - begins))
    middle = (begins[longest] + ends[longest]) // 2 + shift
    return line.xy[middle % len(line)]

