"""A line with its speed profile: the racing line, the center line as a reference, and the TUM raceline CSV."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from f1tenth_mj.line import ClosedLine, PeriodicTable
from f1tenth_mj.numeric_csv import read_number_table
from f1tenth_mj.plan.mincurv import QP_SPACING, clearance, lap_time_line, min_curvature_line, within_margin
from f1tenth_mj.plan.speed import SpeedLimits, lap_time, speed_profile
from f1tenth_mj.vehicle import VehicleParams

CSV_HEADER = "s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"
"""Header of TUM's raceline CSV (written after '# ', columns separated by semicolons)."""
SPACING = 0.1
"""Vertex spacing (m) of planned lines."""
SAFETY_MARGIN = 0.1
"""Clearance (m) kept on each side of the car body by default."""
OBJECTIVES = ("min_curvature", "lap_time")
"""What plan_raceline minimises: the squared curvature, or the TOPPRA lap time over length/curvature blends."""


@dataclasses.dataclass(frozen=True, eq=False)
class Raceline:
    """A closed line and the speed planned along it."""

    line: ClosedLine
    """The path, evenly resampled, s = 0 at its first vertex."""
    v: np.ndarray
    """Speed (N,) at the vertices (m/s)."""
    ax: np.ndarray
    """Longitudinal acceleration (N,) from each vertex to the next (m/s^2)."""

    def __post_init__(self):
        for name in ("v", "ax"):
            values = np.array(getattr(self, name), dtype=np.float64)
            if values.shape != (len(self.line),) or not np.all(np.isfinite(values)):
                raise ValueError(f"Raceline.{name} must be finite with one value per vertex ({len(self.line)}), "
                                 f"got shape {values.shape}")
            values.setflags(write=False)
            object.__setattr__(self, name, values)
        if np.any(self.v <= 0):
            raise ValueError(f"Raceline.v must be positive, got minimum {self.v.min()}")

    @property
    def lap_time(self) -> float:
        """Time (s) of one lap at the planned speeds."""
        return lap_time(self.line.s, self.v, self.line.length)

    def speed_at(self, s):
        """Planned speed at arc lengths s (wrapped), interpolated between vertices."""
        return self._speed_table(s)

    @functools.cached_property
    def _speed_table(self) -> PeriodicTable:
        return PeriodicTable(self.line.s, self.v, self.line.length)

    def write_csv(self, path) -> Path:
        """Writes the TUM raceline CSV, closed by a repeat of the first row at s = length, like TUM's files.

        psi is the heading counter-clockwise from +x in [0, 2 pi), as in the race-track database files.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        line = self.line
        rows = np.column_stack([line.s, line.xy, np.mod(line.heading, 2 * np.pi), line.curvature, self.v, self.ax])
        closing = rows[:1].copy()
        closing[0, 0] = line.length
        np.savetxt(path, np.vstack([rows, closing]), fmt="%.7f", delimiter=";", header=CSV_HEADER)
        return path

    @classmethod
    def read_csv(cls, path) -> "Raceline":
        """A raceline from a TUM raceline CSV; heading and curvature are recomputed from the points."""
        rows = read_number_table(path, ";", CSV_HEADER, "raceline")
        if np.any(np.diff(rows[:, 0]) <= 0):
            raise ValueError(f"{path}: s must increase")
        s, xy, v, ax = rows[:, 0], rows[:, 1:3], rows[:, 5], rows[:, 6]
        if np.allclose(xy[-1], xy[0], atol=1e-6):
            length = s[-1]
            s, xy, v, ax = s[:-1], xy[:-1], v[:-1], ax[:-1]
        else:
            length = s[-1] + float(np.linalg.norm(xy[0] - xy[-1]))
        line = ClosedLine(xy)
        # Carry the speeds over by the fraction of the lap, as the refitted line is a little shorter or longer.
        at = line.s * (length / line.length)
        return cls(line, np.interp(at, s, v, period=length), np.interp(at, s, ax, period=length))


def timed(line: ClosedLine, limits: SpeedLimits) -> Raceline:
    """The line with its time-optimal speed profile under limits."""
    v, ax = speed_profile(line.s, line.curvature, line.length, limits)
    return Raceline(line, v, ax)


def database_line(map_yaml, name: str) -> ClosedLine | None:
    """The path of the race-track database's racing line `<name>_raceline.csv` beside a map, resampled at
    SPACING, if one in TUM's format is there (to time it as ours is timed)."""
    path = Path(map_yaml).parent / f"{name}_raceline.csv"
    if not path.is_file():
        return None
    try:
        return ClosedLine(Raceline.read_csv(path).line.xy, spacing=SPACING)
    except ValueError:  # another group's format: nothing to compare with
        return None


DATABASE_COMPARISON = ("database_raceline_laptime_s", "database_min_clearance_m", "database_min_clearance_at_s_m",
                       "database_raceline_laptime_at_clearance_s")
"""The keys of compare_with_database's answer."""
DATABASE_PULL_REACH = 3.0
"""Metres either side over which compare_with_database spreads each pull of the database's line into our margin."""
_DATABASE_PULL_TRIES = 30
# Rounds of pulls: the database's line may come 0.2 m closer to an edge than ours, and each round frees most of it.


def compare_with_database(track, database: ClosedLine, limits: SpeedLimits, vehicle_width: float) -> dict:
    """The database's line against our clearance (JSON-ready): its lap time under `limits` as it is, how close it
    comes to an edge and where (s on the center line), and its lap time pulled back smoothly to vehicle_width / 2
    from the edges as ours is kept (None where it cannot be): lap times compared at equal clearance."""
    gap = clearance(track, database.xy)
    worst = int(np.argmin(gap))
    try:
        held = timed(within_margin(track, database, vehicle_width / 2, reach=DATABASE_PULL_REACH,
                                    tries=_DATABASE_PULL_TRIES), limits).lap_time
    except ValueError:
        held = None
    return dict(zip(DATABASE_COMPARISON, (round(timed(database, limits).lap_time, 3), round(float(gap[worst]), 3),
                                          round(float(track.centerline.project(database.xy[worst]).s), 2),
                                          None if held is None else round(held, 3))))


def plan_raceline(track, params: VehicleParams | None = None, vehicle_width: float | None = None,
                  spacing: float = SPACING, limits: SpeedLimits | None = None,
                  qp_spacing: float = QP_SPACING, objective: str = "min_curvature") -> Raceline:
    """The racing line of the track with its speed profile: the minimum-curvature line, or with
    objective="lap_time" the fastest of it and its blends with the shortest line (mincurv.lap_time_line).

    `vehicle_width` (default the car's width plus SAFETY_MARGIN each side) is kept inside the track;
    `limits` default to the car's (SpeedLimits.from_params).
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown racing-line objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
    params = params or VehicleParams()
    limits = limits or SpeedLimits.from_params(params)
    if vehicle_width is None:
        vehicle_width = params.width + 2 * SAFETY_MARGIN
    if objective == "lap_time":
        line = lap_time_line(track, vehicle_width, limits, spacing=spacing, qp_spacing=qp_spacing)
    else:
        line = min_curvature_line(track, vehicle_width, spacing=spacing, qp_spacing=qp_spacing)
    return timed(line, limits)


def centerline_plan(track, params: VehicleParams | None = None, spacing: float = SPACING,
                    limits: SpeedLimits | None = None) -> Raceline:
    """The center line with its own speed profile: the reference of the center-line rewards, and a baseline."""
    line = ClosedLine(track.centerline.xy, spacing=spacing)
    return timed(line, limits or SpeedLimits.from_params(params))
