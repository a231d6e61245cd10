"""The paper's kinematic bicycle model: one car (`KinematicSim`) or many stepped at once with numpy (`BatchedKinematic`).

The kinematic single-track model referenced at the centre of gravity (f1tenth_gym's `vehicle_dynamics_ks_cog`):
slip angle beta = atan(lr / L tan delta), the centre of gravity moves along yaw + beta and the yaw rate is
u tan(delta) / L, with u the longitudinal (rear axle, wheel) speed. The speed and steering loops are those of
`MujocoCar`: once per control step, u follows speed_gain (ref - u) within the acceleration limits and delta
follows steering_gain (ref - delta) within the rate limit; both are then held over the step, so the centre of
gravity moves along an exact circular arc. Reversing is allowed (u in [-max_speed, max_speed]), as in MujocoCar.

Ranges come from the shared RayCaster on the same compiled track scene as MujocoSim's, so both read the same
for the same pose; a crash is an overlap of the car's footprint (length x width, centred at the centre of
gravity) with a wall box or an obstacle, checked after every control step.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from f1tenth_mj import scene
from f1tenth_mj.line import Projection
from f1tenth_mj.sim.base import (
    FOOTPRINT_CELL, SimConfig, SimState, Simulator, crash_box, in_world, outside_error, world_bounds,
)
from f1tenth_mj.sim.grid_sensors import grid_sensor
from f1tenth_mj.sim.laps import arc_step, lap_completed
from f1tenth_mj.sim.rays import RayCaster
from f1tenth_mj.vehicle import VehicleParams

# Below this speed (m/s) the slip angle reads 0, as MujocoSim's: the direction of a car at rest is meaningless.
_MIN_SLIP_SPEED = 1e-3


class _Scalars:
    """The array functions kinematic_step uses, for Python floats: math is many times faster than numpy on scalars."""

    pi = math.pi
    tan, arctan, cos, sin = staticmethod(math.tan), staticmethod(math.atan), staticmethod(math.cos), staticmethod(math.sin)
    minimum, maximum = staticmethod(min), staticmethod(max)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b


def kinematic_step(x, y, yaw, u, delta, speed_ref, steering_ref, params: VehicleParams, dt: float, xp=np) -> tuple:
    """(x, y, yaw, u, delta) one control step of dt later under the references: arrays (xp=np), or floats (xp=_Scalars)."""
    p = params
    speed_ref = xp.minimum(xp.maximum(speed_ref, -p.max_speed), p.max_speed)
    steering_ref = xp.minimum(xp.maximum(steering_ref, -p.max_steering), p.max_steering)
    accel = xp.minimum(xp.maximum(p.speed_gain * (speed_ref - u), -p.max_decel), p.max_accel)
    u = xp.minimum(xp.maximum(u + accel * dt, -p.max_speed), p.max_speed)
    rate = xp.minimum(xp.maximum(p.steering_gain * (steering_ref - delta), -p.max_steering_rate), p.max_steering_rate)
    delta = xp.minimum(xp.maximum(delta + rate * dt, -p.max_steering), p.max_steering)
    tan = xp.tan(delta)
    beta = xp.arctan(p.lr / p.wheelbase * tan)
    half_turn = 0.5 * u * tan / p.wheelbase * dt
    # Chord of the arc: the centre of gravity's speed u / cos(beta) times dt, times sin(half_turn) / half_turn.
    shrink = xp.where(half_turn == 0.0, 1.0, xp.sin(half_turn) / xp.where(half_turn == 0.0, 1.0, half_turn))
    chord = u / xp.cos(beta) * dt * shrink
    heading = yaw + beta + half_turn
    yaw = (yaw + 2 * half_turn + xp.pi) % (2 * xp.pi) - xp.pi
    return x + chord * xp.cos(heading), y + chord * xp.sin(heading), yaw, u, delta


@dataclasses.dataclass
class BatchState:
    """SimState's fields for many cars: one entry (or row) per car."""

    time: np.ndarray
    pose: np.ndarray
    speed: np.ndarray
    lateral_speed: np.ndarray
    yaw_rate: np.ndarray
    steering: np.ndarray
    slip_angle: np.ndarray
    ranges: np.ndarray
    s: np.ndarray
    lateral_offset: np.ndarray
    heading_error: np.ndarray
    progress: np.ndarray
    laps: np.ndarray
    lap_times: tuple[tuple[float, ...], ...]
    crashed: np.ndarray
    physics_failure: np.ndarray

    def car(self, i: int) -> SimState:
        """The SimState of car i."""
        fields = {name: getattr(self, name)[i] for name in _BATCH_FIELDS}
        scalars = {k: v.item() for k, v in fields.items() if isinstance(v, np.generic)}
        return SimState(**{**fields, **scalars, "pose": self.pose[i].copy(), "ranges": self.ranges[i].copy()})


_BATCH_FIELDS = tuple(f.name for f in dataclasses.fields(BatchState))


class BatchedKinematic:
    """n_cars kinematic cars on one track with one set of obstacles, stepped at once with numpy.

    A car that crashes or fails stops where it is until it is reset; the others go on. A car whose state is not
    finite, or that is outside the map's bounds (base.world_bounds) without a crash, has failed.
    """

    def __init__(self, track, n_cars: int, params: VehicleParams | None = None, config: SimConfig | None = None):
        if n_cars < 1:
            raise ValueError(f"n_cars must be >= 1, got {n_cars!r}")
        self.track = track
        self.n_cars = int(n_cars)
        self.params = params or VehicleParams()
        self.config = config or SimConfig()
        spec = scene.track_spec(track, num_obstacle_slots=max(self.config.num_obstacles),
                                obstacle_size=self.config.obstacle_size)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.rays = RayCaster(self.model, self.config)
        self.bounds = world_bounds(track)
        self._half = crash_box(self.params, self.config)
        self._footprint = self.rays.boxes.index(reach=math.hypot(*self._half), cell_size=FOOTPRINT_CELL)
        self.grid = grid_sensor(track, self.config)  # the paper code's point crash test or ray march, if chosen
        self._point = self.config.collision == "point"
        n = self.n_cars
        self._x = np.zeros((n, 5))
        self._time = np.zeros(n)
        self._s = np.zeros(n)
        self._progress = np.zeros(n)
        self._laps = np.zeros(n, dtype=np.int64)
        self._lap_start = np.zeros(n)
        self._lap_times: list[list[float]] = [[] for _ in range(n)]
        self._crashed = np.zeros(n, dtype=bool)
        self._failed = np.zeros(n, dtype=bool)
        self._state: BatchState | None = None
        self.reset()

    def reset(self, poses=None, obstacles=None, cars=None, motion=None) -> BatchState:
        """Place cars (indices, default all) at poses ((len(cars), 3) or (3,); default the start pose), at rest or
        with motion ((len(cars), 2) or (2,): speed and steering angle, e.g. another car's, to predict its future).

        obstacles ((K, 3) x, y, yaw of square centres) replaces the obstacles of all cars when given; a reset
        of all cars without obstacles clears them.
        """
        cars = np.arange(self.n_cars) if cars is None else np.atleast_1d(np.asarray(cars, dtype=np.int64))
        poses = np.asarray(self.track.start_pose if poses is None else poses, dtype=np.float64)
        if poses.shape not in ((3,), (len(cars), 3)):
            raise ValueError(f"poses must have shape (3,) or ({len(cars)}, 3), got {poses.shape}")
        poses = np.broadcast_to(poses, (len(cars), 3))
        if not np.all(np.isfinite(poses)):
            raise ValueError(f"poses must be finite, got {poses.tolist()!r}")
        outside = ~in_world(poses[:, 0], poses[:, 1], self.bounds)
        if outside.any():
            raise outside_error(poses[np.argmax(outside)], self.bounds)
        if obstacles is not None or len(cars) == self.n_cars:
            scene.set_obstacles(self.model, self.data, np.zeros((0, 3)) if obstacles is None else obstacles)
            mujoco.mj_kinematics(self.model, self.data)
            self.rays.boxes.refresh(self.data)
            if self.grid is not None:
                self.grid.set_obstacles(np.zeros((0, 3)) if obstacles is None else obstacles)
        self._x[cars] = 0.0
        self._x[cars, :3] = poses
        if motion is not None:
            self._x[cars, 3:] = np.broadcast_to(np.asarray(motion, dtype=np.float64), (len(cars), 2))
        self._time[cars] = 0.0
        self._progress[cars] = 0.0
        self._laps[cars] = 0
        self._lap_start[cars] = 0.0
        for i in cars:
            self._lap_times[i] = []
        self._crashed[cars] = self._overlapping(poses)
        self._failed[cars] = False
        safe = self._safe(self._trusted(self._x))
        projection = self._project(safe)
        self._s[cars] = projection.s[cars]
        self._state = self._observe(safe, projection)
        return self._state

    def step(self, speed_ref, steering_ref, n_steps: int = 1) -> BatchState:
        """Apply the references (n_cars,) for n_steps control steps (each car stopping on a crash or failure), then scan."""
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps!r}")
        speed_ref = np.broadcast_to(np.asarray(speed_ref, dtype=np.float64), (self.n_cars,))
        steering_ref = np.broadcast_to(np.asarray(steering_ref, dtype=np.float64), (self.n_cars,))
        self._failed |= ~(np.isfinite(speed_ref) & np.isfinite(steering_ref)) & ~self._crashed
        moved = ~(self._crashed | self._failed)
        if self.n_cars == 1:
            if moved[0]:
                self._step_one(float(speed_ref[0]), float(steering_ref[0]), n_steps)
        else:
            self._step_all(speed_ref, steering_ref, n_steps)
        # Checked once per call, not per control step: a car that leaves the world meets nothing out there.
        trusted = self._trusted(self._x)
        self._failed |= moved & ~self._crashed & ~trusted
        safe = self._safe(trusted)
        projection = self._project(safe)
        self._update_laps(np.flatnonzero(moved & ~self._failed), projection.s)
        self._state = self._observe(safe, projection)
        return self._state

    def _step_all(self, speed_ref: np.ndarray, steering_ref: np.ndarray, n_steps: int) -> None:
        """n_steps control steps of every car that has not stopped, on whole arrays."""
        dt = self.config.control_dt
        for _ in range(n_steps):
            live = ~(self._crashed | self._failed)
            if not live.any():
                break
            # Every car is stepped (whole arrays beat gathering the live ones); only the live ones keep the result.
            new = np.column_stack(kinematic_step(*self._x.T, speed_ref, steering_ref, self.params, dt))
            everyone = live.all()
            self._x = new if everyone else np.where(live[:, None], new, self._x)
            self._time += dt if everyone else np.where(live, dt, 0.0)
            finite = np.isfinite(new).all(axis=1)
            self._failed |= live & ~finite
            poses = new[:, :3] if finite.all() else np.where(finite[:, None], new[:, :3], 0.0)
            self._crashed |= live & finite & self._overlapping(poses)

    def _step_one(self, speed_ref: float, steering_ref: float, n_steps: int) -> None:
        """n_steps control steps of a batch of one, on Python floats: the same model, without numpy's overhead."""
        dt, reach = self.config.control_dt, math.hypot(*self._half)
        state, time = tuple(float(v) for v in self._x[0]), float(self._time[0])
        for _ in range(n_steps):
            state = kinematic_step(*state, speed_ref, steering_ref, self.params, dt, xp=_Scalars)
            time += dt
            if not math.isfinite(sum(state)):  # a NaN or an infinity anywhere (or values near overflow)
                self._failed[0] = True
                break
            x, y, yaw = state[:3]
            if self._point:
                crashed = bool(self._overlapping(np.array([[x, y, yaw]]))[0])
            else:
                crashed = not self.rays.boxes.clear(self._footprint, x, y, reach) and \
                    self.rays.boxes.overlaps_one(self._footprint, x, y, yaw, self._half)
            if crashed:
                self._crashed[0] = True
                break
        self._x[0], self._time[0] = state, time

    @property
    def state(self) -> BatchState:
        """The state after the last reset or step."""
        return self._state

    def _overlapping(self, poses: np.ndarray) -> np.ndarray:
        """Whether car footprints at poses (M, 3) overlap a wall or an obstacle (or the points crash, "point")."""
        if self._point:
            return self.grid.blocked(poses[:, :2])
        return self.rays.boxes.overlaps(self._footprint, poses, self._half)

    def _scan(self, poses: np.ndarray) -> np.ndarray:
        """Ranges (n_cars, num_beams) from poses: ray casts, or the grid's ray march ("march")."""
        config = self.config
        if config.range_finder == "march":
            return self.grid.march(poses, config.beam_angles, config.max_range, config.march_steps)
        return self.rays.scan_batch(self.data, poses)

    def _trusted(self, states: np.ndarray) -> np.ndarray:
        """Whether each car's state (n_cars, 5) is finite and inside the world."""
        if len(states) == 1:  # plain floats: numpy's overhead is most of the cost for one car
            x = states[0].tolist()
            return np.array([math.isfinite(sum(x)) and in_world(x[0], x[1], self.bounds)])
        return np.isfinite(states).all(axis=1) & in_world(states[:, 0], states[:, 1], self.bounds)

    def _safe(self, trusted: np.ndarray) -> np.ndarray:
        """The cars' states, the untrusted ones (not `trusted`) zero: scanned and projected from the origin."""
        return np.where(trusted[:, None], self._x, 0.0)

    def _project(self, safe: np.ndarray):
        """Projections (arrays) onto the center line of the cars' positions in safe states (_safe)."""
        xy = safe[:, :2]
        line = self.track.centerline
        if len(xy) == 1:  # the single-point projection is much the faster for one point
            return Projection(*(np.array([value]) for value in line.project(xy[0])))
        return line.project(xy)

    def _update_laps(self, cars: np.ndarray, s: np.ndarray) -> None:
        """Advance the progress of cars to the arc lengths s (n_cars,); count the laps they complete."""
        length = self.track.length
        s = s[cars]
        self._progress[cars] += arc_step(self._s[cars], s, length)
        self._s[cars] = s
        done = cars[lap_completed(self._progress[cars], self._laps[cars], length)]
        for i in done:
            self._lap_times[i].append(float(self._time[i] - self._lap_start[i]))
        self._lap_start[done] = self._time[done]
        self._laps[done] += 1

    def _observe(self, safe: np.ndarray, projection) -> BatchState:
        """The BatchState of the current states (safe: their _safe) and projections, with a scan of every car."""
        x = self._x
        # A failed car's state is not trustworthy; it is reported as it is, but scanned and projected from zeros.
        u, delta = safe[:, 3], safe[:, 4]
        wheelbase = self.params.wheelbase
        beta = np.arctan(self.params.lr / wheelbase * np.tan(delta))
        lateral = u * np.tan(beta)
        slip = np.where(np.hypot(u, lateral) > _MIN_SLIP_SPEED, np.arctan2(lateral, u), 0.0)
        return BatchState(
            time=self._time.copy(),
            pose=x[:, :3].copy(),
            speed=x[:, 3].copy(),
            lateral_speed=lateral,
            yaw_rate=u * np.tan(delta) / wheelbase,
            steering=x[:, 4].copy(),
            slip_angle=slip,
            ranges=self._scan(safe[:, :3]),
            s=projection.s,
            lateral_offset=projection.offset,
            heading_error=(safe[:, 2] - projection.heading + np.pi) % (2 * np.pi) - np.pi,
            progress=self._progress.copy(),
            laps=self._laps.copy(),
            lap_times=tuple(tuple(times) for times in self._lap_times),
            crashed=self._crashed.copy(),
            physics_failure=self._failed.copy(),
        )


class KinematicSim(Simulator):
    """The kinematic bicycle model on a track: a batch of one car behind the Simulator interface."""

    def __init__(self, track, params: VehicleParams | None = None, config: SimConfig | None = None):
        super().__init__(track, params, config)
        self.batch = BatchedKinematic(track, 1, self.params, self.config)
        # Read several times per decision by planner, observation and reward: built once per step, as MujocoSim's.
        self._state = self.batch.state.car(0)

    def reset(self, pose=None, obstacles=None) -> SimState:
        """Place the car at pose (default the track's start pose) at rest, with obstacles ((K, 3) x, y, yaw of square centres, or None)."""
        self._state = self.batch.reset(pose, obstacles).car(0)
        return self._state

    def step(self, speed_ref: float, steering_ref: float, n_steps: int = 1) -> SimState:
        """Apply the references for n_steps control steps (stopping early on a crash or failure), then scan."""
        self._state = self.batch.step(speed_ref, steering_ref, n_steps).car(0)
        return self._state

    @property
    def state(self) -> SimState:
        """The state after the last reset or step."""
        return self._state
