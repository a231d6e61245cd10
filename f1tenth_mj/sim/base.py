"""The interface both simulators implement, and the state they report."""

from __future__ import annotations

import abc
import dataclasses

import numpy as np

from f1tenth_mj.vehicle import VehicleParams


COLLISIONS = ("footprint", "point")
"""Crash tests of SimConfig.collision."""

RANGE_FINDERS = ("rays", "march")
"""Range finders of SimConfig.range_finder."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Rates and sensors shared by both simulators."""

    control_dt: float = 0.01
    """Period of the speed and steering loops (s): the paper's time step."""
    physics_dt: float = 0.005
    """MuJoCo integration step (s), a divisor of control_dt; shorter for a car whose max_speed would cover more than
    mujoco_sim.MAX_STEP_TRAVEL in one."""
    planner_every: int = 10
    """Control steps per planner decision (10 Hz with the defaults)."""
    num_beams: int = 10
    """Range-finder beams, equally spaced over fov."""
    fov: float = np.pi
    """Angle covered by the beams, centred on the heading (rad)."""
    max_range: float = 4.0
    """Range of the beams (m); a miss reads this value."""
    num_obstacles: tuple[int, int] = (3, 4)
    """Inclusive range of obstacles per episode when obstacles are on."""
    obstacle_size: float = 0.6
    """Side of the square obstacles (m)."""
    collision: str = "footprint"
    """Crash test: "footprint" (the car's body box meets a wall or an obstacle) or "point" (the paper code's: the
    centre of gravity within point_clearance of an occupied map cell, off the map, or inside an obstacle; in MuJoCo,
    whose chassis meets the walls anyway, its touching one is a crash too)."""
    point_clearance: float = 0.1
    """Distance (m) to an occupied cell within which the "point" crash test counts a crash."""
    range_finder: str = "rays"
    """"rays" (exact ray casts against the wall boxes and obstacles) or "march" (the paper code's: march_steps
    samples per beam on the map grid, the reading max_range j / march_steps at the first blocked sample j)."""
    march_steps: int = 20
    """Samples per beam of the "march" range finder."""
    crash_margin: float = 0.0
    """Clearance (m) round the body that the "footprint" crash test counts as the body (0: the body itself): a
    margin a training run can make its agent keep (rl.config.EnvConfig.crash_margin)."""

    def __post_init__(self):
        steps = self.control_dt / self.physics_dt
        if self.physics_dt <= 0 or abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"physics_dt={self.physics_dt} must divide control_dt={self.control_dt}")
        if self.planner_every < 1:
            raise ValueError(f"planner_every must be >= 1, got {self.planner_every}")
        if not 1 <= self.num_beams <= 4096:
            raise ValueError(f"num_beams must be in [1, 4096], got {self.num_beams}")
        if not 0 < self.fov <= 2 * np.pi:
            raise ValueError(f"fov must be in (0, 2 pi], got {self.fov}")
        if self.collision not in COLLISIONS:
            raise ValueError(f"unknown collision {self.collision!r}; choose one of {', '.join(COLLISIONS)}")
        if self.range_finder not in RANGE_FINDERS:
            raise ValueError(f"unknown range_finder {self.range_finder!r}; choose one of {', '.join(RANGE_FINDERS)}")
        if self.march_steps < 1:
            raise ValueError(f"march_steps must be >= 1, got {self.march_steps}")
        if not 0 <= self.crash_margin < 1:
            raise ValueError(f"crash_margin must be in [0, 1) m, got {self.crash_margin}")
        if self.crash_margin and self.collision != "footprint":
            raise ValueError(f"crash_margin {self.crash_margin} needs the footprint crash test; the {self.collision!r} "
                             "test has its own point_clearance")

    @property
    def beam_angles(self) -> np.ndarray:
        """Beam directions relative to the heading (rad), left of the car positive."""
        if self.num_beams == 1:
            return np.zeros(1)
        return np.linspace(-self.fov / 2, self.fov / 2, self.num_beams)


FOOTPRINT_CELL = 0.25
"""Cell size (m) of the grid listing the boxes near a footprint crash test's box: about the car's half length."""


def crash_box(params, config: SimConfig) -> tuple[float, float]:
    """Half extents (along, across) of the box the "footprint" crash test takes for the car: its body, grown by
    config.crash_margin on every side."""
    margin = config.crash_margin
    return params.length / 2 + margin, params.width / 2 + margin


@dataclasses.dataclass
class SimState:
    """What a simulator reports after a reset or a step."""

    time: float
    """Simulated time since reset (s)."""
    pose: np.ndarray
    """(x, y, yaw) of the centre of gravity in the world frame (m, m, rad)."""
    speed: float
    """Longitudinal speed in the body frame (m/s)."""
    lateral_speed: float
    """Lateral speed in the body frame (m/s), zero in the kinematic model's rear axle frame."""
    yaw_rate: float
    """Yaw rate (rad/s)."""
    steering: float
    """Bicycle-model steering angle (rad)."""
    slip_angle: float
    """Side-slip angle of the centre of gravity, atan2(lateral, longitudinal speed) (rad)."""
    ranges: np.ndarray
    """Range-finder readings (m), one per beam of SimConfig."""
    s: float
    """Arc length of the centre-line projection (m)."""
    lateral_offset: float
    """Signed distance from the centre line, left positive (m)."""
    heading_error: float
    """Yaw minus the centre line's heading, wrapped to [-pi, pi) (rad)."""
    progress: float
    """Signed distance driven along the centre line since reset (m)."""
    laps: int
    """Laps completed since reset."""
    lap_times: tuple[float, ...]
    """Time of each completed lap (s)."""
    crashed: bool
    """The car touched a wall or an obstacle."""
    physics_failure: bool
    """The state is not trustworthy: the physics diverged (NaN, a MuJoCo warning), a reference was not finite, or
    the car is outside the map's bounds (world_bounds) without a crash."""


def world_bounds(track) -> tuple[float, float, float, float]:
    """(x_min, y_min, x_max, y_max) of the track's map image in the world (m): a car outside has left the world."""
    grid = track.map
    if grid is None:
        raise ValueError(f"track {track.name!r} has no map to bound its world")
    rows, cols = grid.shape
    # Cell "centres" half a cell beyond the first and last rows and columns are the image's corners.
    corners = grid.pixel_to_world([-0.5, -0.5, rows - 0.5, rows - 0.5], [-0.5, cols - 0.5, -0.5, cols - 0.5])
    (x_min, y_min), (x_max, y_max) = corners.min(axis=0), corners.max(axis=0)
    return float(x_min), float(y_min), float(x_max), float(y_max)


def in_world(x, y, bounds: tuple[float, float, float, float]):
    """Whether points (floats or arrays) lie within bounds (world_bounds); NaN is nowhere."""
    x_min, y_min, x_max, y_max = bounds
    return (x_min <= x) & (x <= x_max) & (y_min <= y) & (y <= y_max)


def outside_error(pose, bounds: tuple[float, float, float, float]) -> ValueError:
    """The error of a reset pose outside bounds (world_bounds)."""
    x_min, y_min, x_max, y_max = bounds
    return ValueError(f"pose {tuple(float(v) for v in pose)!r} lies outside the map: x must be in "
                      f"[{x_min:g}, {x_max:g}] and y in [{y_min:g}, {y_max:g}]")


class Simulator(abc.ABC):
    """A car on a track: reset it, step it with (speed, steering) references, read its state."""

    def __init__(self, track, params: VehicleParams | None = None, config: SimConfig | None = None):
        self.track = track
        self.params = params or VehicleParams()
        self.config = config or SimConfig()

    @abc.abstractmethod
    def reset(self, pose=None, obstacles=None) -> SimState:
        """Place the car at pose (default the track's start pose) at rest, with obstacles ((K, 3) x, y, yaw of square centres, or None)."""

    @abc.abstractmethod
    def step(self, speed_ref: float, steering_ref: float, n_steps: int = 1) -> SimState:
        """Apply the references for n_steps control steps (stopping early on a crash or failure), then scan."""

    @property
    @abc.abstractmethod
    def state(self) -> SimState:
        """The state after the last reset or step."""
