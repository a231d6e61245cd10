"""The MuJoCo simulator: the Ackermann car of assets/car attached to the track scene.

`MujocoCar` is the car in any compiled scene (the paper's speed and steering loops, physics steps, crash and
failure checks); `MujocoSim` puts it on a track with the shared range finder, lap counter and projection.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from f1tenth_mj import scene as scene_lib
from f1tenth_mj.sim import car_model
from f1tenth_mj.sim.base import (
    FOOTPRINT_CELL, SimConfig, SimState, Simulator, crash_box, in_world, outside_error, world_bounds,
)
from f1tenth_mj.sim.grid_sensors import grid_sensor
from f1tenth_mj.sim.laps import LapCounter
from f1tenth_mj.sim.rays import WALL_GROUP, Boxes, RayCaster
from f1tenth_mj.vehicle import VehicleParams

PREFIX = "car/"
"""Name prefix of the car's elements in the scene."""

SETTLE_TIME = 0.3
"""Time (s) the car rests on the floor once after compiling, to find the rest pose every reset starts from."""

# Distance (m) beyond the car's reach in one control step within which walls take part in the physics.
_WALL_REACH_MARGIN = 0.2

# Most travel (m) at max_speed in one physics step: below the contact margin plus half a 0.05 m wall, so that
# the chassis box is always caught inside a wall's near half (a faster car takes more, shorter steps).
MAX_STEP_TRAVEL = 0.035

_GRAVITY = 9.81

# Share of an axle's friction limit its motor may use: a margin below the cone, where MuJoCo's contacts slide.
_TRACTION = 1.0

# The drive's speed setpoint stays within this many control steps of full acceleration of the chassis speed.
_SETPOINT_BAND = 2.0

# Below this planar speed (m/s) the slip angle reads 0: the direction of a car at rest is meaningless.
_MIN_SLIP_SPEED = 1e-3

# Least share of the wheelbase between the centre of gravity and either axle: nearer, an axle carries no load.
_MIN_AXLE_SHARE = 0.1


def _yaw_quat(yaw: float) -> np.ndarray:
    """Unit quaternion of a rotation by yaw about z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class NearbyWalls:
    """The wall boxes within reach of the car, moved each control step into a few mocap proxy boxes.

    MuJoCo computes the pose of every geom at every physics step, so the hundreds of wall boxes of a track
    would cost more than the car itself. Only the walls that the car can touch before the next control step
    take part in the physics: the range finder's grid (rays.Boxes.index) lists, per cell, the wall boxes
    within `reach` of the cell, and the proxies take their poses and sizes whenever the car enters another cell.
    """

    def __init__(self, scene: mujoco.MjModel, boxes: Boxes, reach: float, cell_size: float = 0.5):
        self.index = boxes.index(reach, cell_size)
        # The scene's wall geoms in the order of the grid's rows (matched by centre), then an idle proxy's
        # place for the grid's padding: small and buried.
        walls = np.flatnonzero(scene.geom_group == WALL_GROUP)
        _, nearest = cKDTree(scene.geom_pos[walls, :2]).query(boxes.fixed[:, :2])
        walls = walls[nearest]
        self._pos = np.vstack([scene.geom_pos[walls], [0.0, 0.0, scene_lib.PARK_DEPTH]])
        self._quat = np.vstack([scene.geom_quat[walls], [1.0, 0.0, 0.0, 0.0]])
        self._size = np.vstack([scene.geom_size[walls], [0.01, 0.01, 0.01]])
        self._rbound = np.linalg.norm(self._size, axis=1)
        self._cell = None

    @property
    def count(self) -> int:
        """Proxies needed: the most boxes any cell lists."""
        return self.index.table.shape[1]

    def add_proxies(self, spec: mujoco.MjSpec) -> None:
        """Add the proxy boxes (geom group 1, like the walls; invisible) to a scene spec."""
        for i in range(self.count):
            body = spec.worldbody.add_body(name=f"wall_proxy_{i}", mocap=True, pos=self._pos[-1])
            body.add_geom(name=f"wall_proxy_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=self._size[-1],
                          group=WALL_GROUP, rgba=[0.0, 0.0, 0.0, 0.0])

    def bind(self, model: mujoco.MjModel) -> None:
        """Find the proxies in the compiled model."""
        self._mocap = _as_slice([model.body(f"wall_proxy_{i}").mocapid[0] for i in range(self.count)])
        self._geoms = _as_slice([model.geom(f"wall_proxy_{i}").id for i in range(self.count)])
        self._cell = None

    def update(self, model: mujoco.MjModel, data: mujoco.MjData, x: float, y: float, force: bool = False) -> None:
        """Give the proxies the boxes listed for the cell of (x, y), if it is another cell than last time (or force)."""
        # NaN reads as cell 0 and an infinity as an edge cell (the step fails).
        cell = self.index.cell(x, y)
        if cell == self._cell and not force:
            return
        self._cell = cell
        rows = self.index.table[cell]
        data.mocap_pos[self._mocap] = self._pos[rows]
        data.mocap_quat[self._mocap] = self._quat[rows]
        size = self._size[rows]
        # The collision detector reads a box's size, bounding radius and bounding box from the model.
        model.geom_size[self._geoms] = size
        model.geom_rbound[self._geoms] = self._rbound[rows]
        model.geom_aabb[self._geoms, 3:] = size


def _as_slice(ids) -> slice | np.ndarray:
    """Consecutive indices as a slice (far cheaper to assign through), others as an array."""
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) and np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):
        return slice(int(ids[0]), int(ids[0]) + len(ids))
    return ids


class MujocoCar:
    """The car of car_model attached to a scene spec (compiled here, once): references in, physics out.

    The car is steered and driven as in the paper: the bicycle angle follows steering_gain (ref - angle) at
    most max_steering_rate, the speed setpoint follows speed_gain (ref - setpoint) within the acceleration
    limits; stiff servos then turn the front wheels to the Ackermann angles and the axles to the setpoint.
    bounds (base.world_bounds) is the world: a car outside it that has not crashed has failed (None: no limit).
    """

    def __init__(self, scene: mujoco.MjSpec, params: VehicleParams | None = None, config: SimConfig | None = None,
                 pose=(0.0, 0.0, 0.0), walls: NearbyWalls | None = None,
                 bounds: tuple[float, float, float, float] | None = None):
        self.params = params or VehicleParams()
        self.config = config or SimConfig()
        self.bounds = bounds
        self._substeps = max(round(self.config.control_dt / self.config.physics_dt),
                             math.ceil(self.config.control_dt * self.params.max_speed / MAX_STEP_TRAVEL - 1e-9))
        scene.option.timestep = self.config.control_dt / self._substeps
        if walls is not None:
            walls.add_proxies(scene)
        car_model.attach_car(scene, self.params, pose, prefix=PREFIX)
        self.model = scene.compile()
        self.data = mujoco.MjData(self.model)
        self._walls = walls
        if walls is not None:
            walls.bind(self.model)

        m = self.model
        self._chassis = m.body(f"{PREFIX}chassis").id
        self._root_qpos = m.jnt_qposadr[m.joint(f"{PREFIX}chassis").id]
        self._root_qvel = m.jnt_dofadr[m.joint(f"{PREFIX}chassis").id]
        self._steer_qpos = [m.jnt_qposadr[m.joint(f"{PREFIX}{w}_steer").id] for w in car_model.FRONT_WHEELS]
        self._wheel_dof = [m.jnt_dofadr[m.joint(f"{PREFIX}{w}_wheel").id] for w in car_model.WHEELS]
        first = m.actuator(f"{PREFIX}{car_model.ACTUATORS[0]}").id
        if [m.actuator(f"{PREFIX}{name}").id for name in car_model.ACTUATORS] != list(range(first, first + 4)):
            raise ValueError("the car's actuators must be consecutive in the scene")
        self._ctrl = slice(first, first + 4)
        self._drive = (first + 2, first + 3)  # front, rear
        self._kv = float(m.actuator_gainprm[first + 2, 0] + m.actuator_gainprm[first + 3, 0])
        self._gain, self._bias, self._force = m.actuator_gainprm, m.actuator_biasprm, m.actuator_forcerange
        self._contacts = m.sensor_adr[m.sensor(f"{PREFIX}chassis_contacts").id]
        p = self.params
        self._load_terms = (p.mass, p.mass * _GRAVITY, _GRAVITY * p.lr, p.cg_height, p.wheelbase, _TRACTION * p.friction)
        # Views into the state that the control loop reads every step.
        d = self.data
        self._position = d.qpos[self._root_qpos:self._root_qpos + 2]
        self._axes = d.xmat[self._chassis]
        self._velocity = d.qvel[self._root_qvel:self._root_qvel + 6]
        self._linear_velocity = self._velocity[:3]
        self._contact = d.sensordata[self._contacts:self._contacts + 1]
        self._qpos, self._qvel, self._warnings = d.qpos, d.qvel, d.warning.number

        self.crash_test = self._touching
        """What counts as a crash after a control step: the chassis touching a wall or an obstacle (replaceable)."""
        self._speed = 0.0  # speed setpoint of the drive (m/s)
        self._steering = 0.0  # commanded bicycle angle (rad)
        self.crashed = False
        self.failed = False
        self._rest = self._settle(pose)

    def _settle(self, pose) -> np.ndarray:
        """The car's qpos at rest on the floor, relative to pose: sunk into the tyre contacts, joints settled."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        mujoco.mj_step(self.model, d, nstep=round(SETTLE_TIME / self.model.opt.timestep))
        if d.warning.number.any():
            raise RuntimeError("the car did not come to rest on the floor: its model is unstable")
        rest = d.qpos.copy()
        root = slice(self._root_qpos, self._root_qpos + 7)
        # Express the settled pose relative to pose, so that any reset pose gets the same sink and tilt.
        relative = np.empty(4)
        mujoco.mju_mulQuat(relative, _yaw_quat(-float(pose[2])), rest[root][3:])
        rest[root] = [0.0, 0.0, rest[root][2], *relative]
        return rest

    def reset(self, pose) -> None:
        """The car at rest at pose (x, y, yaw of the centre of gravity); place obstacles, then call forward()."""
        x, y, yaw = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ValueError(f"pose must be finite, got {pose!r}")
        if self.bounds is not None and not in_world(x, y, self.bounds):
            raise outside_error(pose, self.bounds)
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self._rest
        root = self._root_qpos
        d.qpos[root:root + 2] = x, y
        mujoco.mju_mulQuat(d.qpos[root + 3:root + 7], _yaw_quat(yaw), self._rest[root + 3:root + 7].copy())
        if self._walls is not None:
            self._walls.update(self.model, d, x, y, force=True)
        self._speed = self._steering = 0.0
        self.crashed = self.failed = False

    def forward(self) -> None:
        """Recompute the derived quantities (positions, contacts) of the current state, and check it."""
        mujoco.mj_forward(self.model, self.data)
        self.crashed = self.crash_test()
        self.failed = self._state_failed()

    def step(self, speed_ref: float, steering_ref: float, n_steps: int = 1) -> int:
        """Run n_steps control steps; stop after one that crashes or fails. Returns the steps run."""
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps!r}")
        if self.crashed or self.failed:
            return 0
        speed_ref, steering_ref = float(speed_ref), float(steering_ref)
        if not (math.isfinite(speed_ref) and math.isfinite(steering_ref)):
            self.failed = True
            return 0
        p, dt = self.params, self.config.control_dt
        speed_ref = min(max(speed_ref, -p.max_speed), p.max_speed)
        steering_ref = min(max(steering_ref, -p.max_steering), p.max_steering)
        # The loop runs once per control step: plain floats, and views into the MuJoCo state read with tolist(),
        # cost a fraction of numpy scalars.
        m, d, ctrl, walls, substeps = self.model, self.data, self.data.ctrl, self._walls, self._substeps
        position, axes, velocity, crash_test = self._position, self._axes, self._linear_velocity, self.crash_test
        left_ctrl, right_ctrl, front_ctrl, rear_ctrl = range(self._ctrl.start, self._ctrl.stop)
        speed_gain, max_accel, max_decel = p.speed_gain, p.max_accel, p.max_decel
        steering_gain, max_rate, max_steering = p.steering_gain, p.max_steering_rate, p.max_steering
        band = _SETPOINT_BAND * max(max_accel, max_decel) * dt
        setpoint, steering = self._speed, self._steering
        for i in range(n_steps):
            if walls is not None:
                walls.update(m, d, *position.tolist())
            accel = min(max(speed_gain * (speed_ref - setpoint), -max_decel), max_accel)
            # Anti-windup: the setpoint stays within `band` of the chassis speed (the body x axis dotted with
            # the velocity), so that wheels the friction cannot follow are not driven ever further from it.
            r00, _, _, r10, _, _, r20, _, _ = axes.tolist()
            vx, vy, vz = velocity.tolist()
            speed = r00 * vx + r10 * vy + r20 * vz
            new_setpoint = min(max(setpoint + accel * dt, speed - band), speed + band)
            self._share_drive((new_setpoint - setpoint) / dt)
            setpoint = new_setpoint
            rate = min(max(steering_gain * (steering_ref - steering), -max_rate), max_rate)
            steering = min(max(steering + rate * dt, -max_steering), max_steering)
            ctrl[left_ctrl], ctrl[right_ctrl] = car_model.ackermann_angles(steering, p)
            ctrl[front_ctrl] = setpoint * car_model.front_axle_speed_ratio(steering)
            ctrl[rear_ctrl] = setpoint
            time = d.time
            mujoco.mj_step(m, d, nstep=substeps)
            # MuJoCo resets a diverging state (time restarts from 0); other warnings are checked below.
            if d.time < time:
                self._speed, self._steering = setpoint, steering
                self.failed = True
                return i + 1
            if crash_test():
                self.crashed = True
                break
        self._speed, self._steering = setpoint, steering
        self.failed = self._state_failed()
        return i + 1

    def _share_drive(self, accel: float) -> None:
        """Split the drive between the axles by their load under accel, each within what its tyres can take.

        A wheel spinning or locked against MuJoCo's friction cone makes the rigid car hop (sliding contacts
        feed its pitch), so the axles' motors act as an ideal traction control: the servo stiffness of each
        axle is its share of the weight (after the load transfer of accel) and its force at most friction
        times its load. Beyond the friction limit the car still slides sideways, as it should.
        """
        mass, weight, front_moment, cg_height, wheelbase, grip = self._load_terms
        front = min(max(mass * (front_moment - accel * cg_height) / wheelbase, 0.0), weight)
        rear = weight - front
        front_drive, rear_drive = self._drive
        gain, bias, force, kv = self._gain, self._bias, self._force, self._kv
        # Element by element: assigning a tuple to a row costs numpy a conversion, twice the time.
        front_gain, rear_gain = kv * front / weight, kv * rear / weight
        gain[front_drive, 0], gain[rear_drive, 0] = front_gain, rear_gain
        bias[front_drive, 2], bias[rear_drive, 2] = -front_gain, -rear_gain
        force[front_drive, 0], force[front_drive, 1] = -grip * front, grip * front
        force[rear_drive, 0], force[rear_drive, 1] = -grip * rear, grip * rear

    def _touching(self) -> bool:
        """Whether the chassis touches anything (a wall, an obstacle; the floor only if the car rolled over)."""
        return bool(self._contact[0] > 0)

    def _state_failed(self) -> bool:
        """Whether MuJoCo warned (it resets a diverging state silently), the state is not finite, or the car is
        out of bounds without a crash (a crash off the grid is the "point" crash test's)."""
        # A NaN or an infinity anywhere makes the sum one (so do finite values near overflow, as unstable). Summed
        # as lists: numpy's reductions cost more than the sums for so few numbers.
        if any(self._warnings.tolist()) or not math.isfinite(sum(self._qpos.tolist()) + sum(self._qvel.tolist())):
            return True
        return self.bounds is not None and not self.crashed and not in_world(*self._position.tolist(), self.bounds)

    @property
    def pose(self) -> np.ndarray:
        """(x, y, yaw) of the chassis frame, the centre of gravity."""
        xpos, xmat = self.data.xpos[self._chassis], self.data.xmat[self._chassis]
        return np.array([xpos[0], xpos[1], math.atan2(xmat[3], xmat[0])])

    @property
    def velocity(self) -> tuple[float, float, float]:
        """(longitudinal, lateral) speed of the centre of gravity in the body frame (m/s), and yaw rate (rad/s)."""
        # The free joint's linear velocity is in the world frame (into the body frame by the transposed rotation
        # xmat), its angular velocity in the body frame (the yaw rate is its world z component).
        r00, r01, _, r10, r11, _, r20, r21, r22 = self._axes.tolist()
        vx, vy, vz, wx, wy, wz = self._velocity.tolist()
        return r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r20 * wx + r21 * wy + r22 * wz

    @property
    def steering(self) -> float:
        """The bicycle-model angle (rad) implied by the two front-wheel steering joints."""
        qpos = self.data.qpos
        return car_model.bicycle_steering(float(qpos[self._steer_qpos[0]]), float(qpos[self._steer_qpos[1]]), self.params)

    @property
    def wheel_speeds(self) -> np.ndarray:
        """Surface speed of each wheel (m/s), in car_model.WHEELS order."""
        return self.data.qvel[self._wheel_dof] * self.params.wheel_radius


class MujocoSim(Simulator):
    """The MuJoCo car on a track: the scene compiled once, obstacles moved at reset."""

    def __init__(self, track, params: VehicleParams | None = None, config: SimConfig | None = None):
        super().__init__(track, params, config)
        p = self.params
        if min(p.lf, p.lr) < _MIN_AXLE_SHARE * p.wheelbase:
            raise ValueError(
                f"the MuJoCo car needs its centre of gravity between its axles (lf={p.lf}, lr={p.lr}): an axle "
                "under it carries next to no load (the paper_code preset's car is a point for the kinematic simulator)"
            )
        spec = scene_lib.track_spec(track, num_obstacle_slots=max(self.config.num_obstacles),
                                    obstacle_size=self.config.obstacle_size)
        # The whole scene, walls and obstacles, for the range finder (its data follows the obstacles at reset).
        self.scene_model = spec.compile()
        self.scene_data = mujoco.MjData(self.scene_model)
        self.rays = RayCaster(self.scene_model, self.config)
        # The physics sees only the walls near the car: the car's reach in one control step, at a good margin.
        travel = 2 * self.params.max_speed * self.config.control_dt
        reach = math.hypot(self.params.length, self.params.width) / 2 + travel
        nearby = NearbyWalls(self.scene_model, self.rays.boxes, reach + _WALL_REACH_MARGIN)
        spec = spec.copy()  # deleting from a copy is faster
        for geom in spec.worldbody.geoms:
            if geom.group == WALL_GROUP:
                spec.delete(geom)
        self.car = MujocoCar(spec, self.params, self.config, pose=track.start_pose, walls=nearby,
                             bounds=world_bounds(track))
        self.laps = LapCounter(track.centerline)
        self.grid = grid_sensor(track, self.config)  # the paper code's point crash test or ray march, if chosen
        if self.config.collision == "point":
            # The chassis still meets the walls in the physics, and a car pinned to a wall has crashed too.
            touching = self.car.crash_test
            self.car.crash_test = lambda: touching() or bool(self.grid.blocked(self.car.pose[:2]))
        elif self.config.crash_margin:
            # Contacts cannot see a margin: the grown box is tested against the walls and squares as the
            # kinematic simulator tests its footprint.
            half, boxes = crash_box(self.params, self.config), self.rays.boxes
            index = boxes.index(reach=math.hypot(*half), cell_size=FOOTPRINT_CELL)
            touching = self.car.crash_test
            self.car.crash_test = lambda: touching() or bool(boxes.overlaps(index, self.car.pose[None], half)[0])
        self._state: SimState | None = None
        self.reset()

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled scene."""
        return self.car.model

    @property
    def data(self) -> mujoco.MjData:
        """The scene's state."""
        return self.car.data

    def reset(self, pose=None, obstacles=None) -> SimState:
        """Place the car at pose (default the track's start pose) at rest, with obstacles.

        obstacles: (K, 3) x, y, yaw of square centres, or None.
        """
        pose = self.track.start_pose if pose is None else pose
        obstacles = np.zeros((0, 3)) if obstacles is None else obstacles
        self.car.reset(pose)
        scene_lib.set_obstacles(self.model, self.data, obstacles)
        scene_lib.set_obstacles(self.scene_model, self.scene_data, obstacles)
        if self.grid is not None:
            self.grid.set_obstacles(obstacles)
        mujoco.mj_kinematics(self.scene_model, self.scene_data)
        self.rays.boxes.refresh(self.scene_data)  # before the crash test of a margin reads them
        self.car.forward()
        pose = self.car.pose
        trusted = self._trusted(pose)
        projection = self._project(trusted)
        self.laps.reset(projection.s, time=0.0)
        self._state = self._observe(pose, trusted, projection)
        return self._state

    def step(self, speed_ref: float, steering_ref: float, n_steps: int = 1) -> SimState:
        """Apply the references for n_steps control steps (stopping early on a crash or failure), then scan."""
        stepped = self.car.step(speed_ref, steering_ref, n_steps)
        pose = self.car.pose
        trusted = self._trusted(pose)
        projection = self._project(trusted)
        if stepped and not self.car.failed:
            self.laps.update(projection.s, self.data.time)
        self._state = self._observe(pose, trusted, projection)
        return self._state

    @property
    def state(self) -> SimState:
        """The state after the last reset or step."""
        return self._state

    def _project(self, pose):
        return self.track.centerline.project(pose[:2])

    def _trusted(self, pose: np.ndarray) -> np.ndarray:
        """pose, or the origin's for a failed car's pose that is not finite or lies outside the world (as
        KinematicSim's): what it projects and scans from."""
        x, y, yaw = pose.tolist()
        if in_world(x, y, self.car.bounds) and math.isfinite(yaw):
            return pose
        return np.zeros(3)

    def _scan(self, pose) -> np.ndarray:
        """Ranges (num_beams,) from pose: ray casts, or the grid's ray march ("march")."""
        config = self.config
        if config.range_finder == "march":
            return self.grid.march(pose, config.beam_angles, config.max_range, config.march_steps)[0]
        return self.rays.scan(self.scene_data, pose)

    def _observe(self, pose: np.ndarray, trusted: np.ndarray, projection) -> SimState:
        """The SimState of the current MuJoCo state, given the car's pose, its trusted pose and its projection."""
        car = self.car
        speed, lateral, yaw_rate = car.velocity
        slip = math.atan2(lateral, speed) if math.hypot(speed, lateral) > _MIN_SLIP_SPEED else 0.0
        return SimState(
            time=float(self.data.time),
            pose=pose,
            speed=speed,
            lateral_speed=lateral,
            yaw_rate=yaw_rate,
            steering=car.steering,
            slip_angle=slip,
            ranges=self._scan(trusted),
            s=float(projection.s),
            lateral_offset=float(projection.offset),
            heading_error=float((trusted[2] - projection.heading + np.pi) % (2 * np.pi) - np.pi),
            progress=float(self.laps.progress),
            laps=int(self.laps.laps),
            lap_times=tuple(self.laps.lap_times),
            crashed=car.crashed,
            physics_failure=car.failed,
        )
