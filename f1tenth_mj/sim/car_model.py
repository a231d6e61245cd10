"""The F1TENTH car as an MjSpec: assets/car/car.xml with VehicleParams applied, its Ackermann geometry, and
its attachment to a track scene."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from f1tenth_mj.vehicle import VehicleParams

CAR_XML = Path(__file__).resolve().parents[2] / "assets" / "car" / "car.xml"

FRONT_WHEELS = ("front_left", "front_right")
REAR_WHEELS = ("rear_left", "rear_right")
WHEELS = FRONT_WHEELS + REAR_WHEELS

# Order of the car's actuators in car.xml (the control vector of a scene holding only this car).
ACTUATORS = ("front_left_steering", "front_right_steering", "front_drive", "rear_drive")

# Bottom and top of the chassis collision box above the ground (m): the footprint of VehicleParams
# (length x width) between them. Clearance well above the tyres' contact softness, never touching the floor.
CHASSIS_BOTTOM = 0.02
CHASSIS_TOP = 0.12

# Tyre contact: stiffer than MuJoCo's default (0.02 s) so that the tyres sink only ~0.1 mm and creep little
# under traction (the wheel surface speed stays the chassis speed); 2 physics steps of 0.005 s, the stiffest
# that step allows (a stiffer value would be raised to it by MuJoCo, and finer steps would simulate another tyre).
TYRE_SOLREF = (0.01, 1.0)
# Torsional and rolling friction of the tyres: small, so steering at rest and rolling cost nothing.
TYRE_SPIN_FRICTION = 0.005
TYRE_ROLL_FRICTION = 0.0001

# Joint range of the steering hinges beyond the inner wheel's angle at full lock, so the servo never
# presses against the joint limit.
_STEERING_RANGE_MARGIN = 1.1


def ackermann_angles(steering: float, params: VehicleParams) -> tuple[float, float]:
    """Left and right front-wheel angles (rad) that turn about the centre of the bicycle model's angle."""
    curvature = math.tan(steering) / params.wheelbase  # of the rear axle's path
    half_track = params.track_width / 2
    left = math.atan(params.wheelbase * curvature / (1 - curvature * half_track))
    right = math.atan(params.wheelbase * curvature / (1 + curvature * half_track))
    return left, right


def bicycle_steering(left: float, right: float, params: VehicleParams) -> float:
    """The bicycle-model angle (rad) implied by two front-wheel angles: the mean of their path curvatures."""
    half_track = params.track_width / 2
    tan_left, tan_right = math.tan(left), math.tan(right)
    curvature_left = tan_left / (params.wheelbase + tan_left * half_track)
    curvature_right = tan_right / (params.wheelbase - tan_right * half_track)
    return math.atan(params.wheelbase * (curvature_left + curvature_right) / 2)


def front_axle_speed_ratio(steering: float) -> float:
    """Mean front-wheel speed over rear-axle speed when rolling without slip at the bicycle angle."""
    return 1.0 / math.cos(steering)


def car_spec(params: VehicleParams | None = None) -> mujoco.MjSpec:
    """The car of car.xml with params applied: geometry, mass and inertia, friction, steering and drive limits."""
    params = params or VehicleParams()
    spec = mujoco.MjSpec.from_file(str(CAR_XML))
    _apply_geometry(spec, params)
    _apply_inertia(spec, params)
    _apply_actuation(spec, params)
    for name in WHEELS:
        spec.geom(f"{name}_tyre").friction = [params.friction, TYRE_SPIN_FRICTION, TYRE_ROLL_FRICTION]
    spec.key("home").qpos[2] = params.cg_height
    return spec


def attach_car(scene: mujoco.MjSpec, params: VehicleParams | None = None, pose=(0.0, 0.0, 0.0),
               prefix: str = "car/") -> mujoco.MjsBody:
    """Attach the car to scene at pose (x, y, yaw of the centre of gravity), tyres on the scene's floor plane.

    Returns the attached chassis body; every car element is named with prefix.
    """
    params = params or VehicleParams()
    floors = [g for g in scene.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    if len(floors) != 1:
        raise ValueError(f"the scene needs exactly one floor plane in its worldbody, found {len(floors)}")
    floor = floors[0]
    if not floor.name:
        floor.name = "floor"
    x, y, yaw = (float(v) for v in pose)
    frame = scene.worldbody.add_frame(pos=[x, y, 0.0], quat=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    car = car_spec(params)
    # The home keyframe only fits the car alone; the simulator sets its own state.
    car.delete(car.key("home"))
    # The stiff wheel servos need their damping integrated implicitly (explicit Euler or RK4 lets wheel and
    # chassis speeds disagree); the scene keeps its own time step.
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # A round friction cone: the pyramidal one grips more along the world axes than between them, so a car
    # launched at full throttle at 16 degrees to x would yaw.
    scene.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    car.option.timestep = scene.option.timestep
    car.option.cone = scene.option.cone
    scene.attach(car, prefix=prefix, frame=frame)
    for name in WHEELS:
        scene.add_pair(
            name=f"{prefix}{name}_tyre_floor",
            geomname1=floor.name,
            geomname2=f"{prefix}{name}_tyre",
            condim=3,
            friction=[params.friction, params.friction, TYRE_SPIN_FRICTION, TYRE_ROLL_FRICTION, TYRE_ROLL_FRICTION],
            solref=list(TYRE_SOLREF),
        )
    return scene.body(f"{prefix}chassis")


def _wheel_positions(params: VehicleParams) -> dict[str, np.ndarray]:
    """Wheel centres in the chassis frame (the centre of gravity, z up)."""
    axle_z = params.wheel_radius - params.cg_height
    half_track = params.track_width / 2
    return {
        "front_left": np.array([params.lf, half_track, axle_z]),
        "front_right": np.array([params.lf, -half_track, axle_z]),
        "rear_left": np.array([-params.lr, half_track, axle_z]),
        "rear_right": np.array([-params.lr, -half_track, axle_z]),
    }


def _apply_geometry(spec: mujoco.MjSpec, params: VehicleParams):
    """Wheel placement and size, the footprint collision box, and the visuals that mark its ends."""
    r, half_width = params.wheel_radius, params.wheel_width / 2
    for name, position in _wheel_positions(params).items():
        body = spec.body(f"{name}_knuckle" if name in FRONT_WHEELS else f"{name}_wheel")
        body.pos = position
        spec.geom(f"{name}_tyre").size[0] = r
        spec.geom(f"{name}_tyre_visual").size[:2] = [r, half_width]
        spec.geom(f"{name}_spoke").size[:2] = [0.7 * r, half_width + 0.001]

    box = spec.geom("chassis_collision")
    margin = box.margin
    height = CHASSIS_TOP - CHASSIS_BOTTOM
    if min(params.length, params.width, height) <= 2 * margin:
        raise ValueError(f"the car footprint {params.length} x {params.width} m is too small "
                         f"for the collision margin {margin}")
    box.size = [params.length / 2 - margin, params.width / 2 - margin, height / 2 - margin]
    box.pos = [0.0, 0.0, (CHASSIS_BOTTOM + CHASSIS_TOP) / 2 - params.cg_height]
    for name, sign in (("front_bumper", 1.0), ("rear_bumper", -1.0)):
        bumper = spec.geom(name)
        bumper.pos[0] = sign * (params.length / 2 - bumper.size[0])
        bumper.size[1] = params.width / 2 - 0.01


def _apply_inertia(spec: mujoco.MjSpec, params: VehicleParams):
    """Chassis mass, centre of mass and inertia such that the whole car has params' mass, CG and yaw inertia."""
    wheels = _wheel_positions(params)
    parts = []  # (mass, position in the chassis frame, diagonal inertia) of every body but the chassis
    for name, position in wheels.items():
        wheel = spec.body(f"{name}_wheel")
        parts.append((wheel.mass, position, np.array(wheel.inertia)))
        if name in FRONT_WHEELS:
            knuckle = spec.body(f"{name}_knuckle")
            parts.append((knuckle.mass, position, np.array(knuckle.inertia)))
    part_mass = sum(mass for mass, _, _ in parts)
    chassis_mass = params.mass - part_mass
    if chassis_mass <= 0.2 * params.mass:
        raise ValueError(f"mass={params.mass} kg leaves too little for the chassis beside {part_mass:.3f} kg of wheels")
    com = -sum(mass * position for mass, position, _ in parts) / chassis_mass
    part_yaw = sum(inertia[2] + mass * (position[0] ** 2 + position[1] ** 2) for mass, position, inertia in parts)
    chassis_yaw = params.yaw_inertia - part_yaw - chassis_mass * (com[0] ** 2 + com[1] ** 2)
    if chassis_yaw <= 0:
        raise ValueError(f"yaw_inertia={params.yaw_inertia} is below what the wheels alone contribute ({part_yaw:.4f})")
    # Roll and pitch inertia: a solid box of the car's size, scaled to the yaw inertia (the mass sits low and
    # central, not spread over the footprint).
    height = CHASSIS_TOP - CHASSIS_BOTTOM
    box = np.array([params.width**2 + height**2, params.length**2 + height**2, params.length**2 + params.width**2])
    chassis = spec.body("chassis")
    chassis.mass = chassis_mass
    chassis.ipos = com
    chassis.inertia = box * chassis_yaw / box[2]


def _apply_actuation(spec: mujoco.MjSpec, params: VehicleParams):
    """Steering ranges from the steering limit; drive gear from the wheel radius, force from the mass."""
    inner = ackermann_angles(params.max_steering, params)[0]
    for name in FRONT_WHEELS:
        spec.joint(f"{name}_steer").range = [-_STEERING_RANGE_MARGIN * inner, _STEERING_RANGE_MARGIN * inner]
        spec.actuator(f"{name}_steering").ctrlrange = [-inner, inner]
    # Each axle's motor can push the whole car at the larger of the acceleration limits; the tyres' friction
    # is what limits it in practice.
    force = params.mass * max(params.max_accel, params.max_decel)
    for name in ("front_drive", "rear_drive"):
        actuator = spec.actuator(name)
        actuator.gear[0] = params.wheel_radius
        actuator.forcerange = [-force, force]
