"""The MuJoCo car: speed and steering loops, kinematic turning radius, crashes, physics failures, the track simulator."""

import math

import mujoco
import numpy as np
import pytest

from f1tenth_mj import scene
from f1tenth_mj.maps import save_map
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.sim.mujoco_sim import MAX_STEP_TRAVEL, MujocoCar, MujocoSim
from f1tenth_mj.track import Track
from f1tenth_mj.vehicle import VehicleParams

PARAMS = VehicleParams()
WALL_X = 30.0
WALL_THICKNESS = 0.05  # one cell of a 0.05 m map, as the track walls are


def _floor(wall: bool = False) -> mujoco.MjSpec:
    """A floor, and a wall across the x axis at WALL_X."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    if wall:
        spec.worldbody.add_geom(name="wall_0", type=mujoco.mjtGeom.mjGEOM_BOX, group=1, pos=[WALL_X, 0, 0.15],
                                size=[WALL_THICKNESS / 2, 3.0, 0.15])
    return spec


def _car(pose=(0.0, 0.0, 0.0), wall=False, params=PARAMS) -> MujocoCar:
    car = MujocoCar(_floor(wall), params, pose=pose)
    car.reset(pose)
    car.forward()
    return car


@pytest.fixture(scope="module")
def stadium(tmp_path_factory) -> Track:
    """A 2 m wide ring around a 10 m straight segment: two straights joined by half circles."""
    resolution, r_in, r_out = 0.05, 1.5, 3.5
    x, y = np.meshgrid(np.arange(-4.5, 14.5, resolution), np.arange(-4.5, 4.5, resolution)[::-1])
    r = np.hypot(x - np.clip(x, 0.0, 10.0), y)
    path = save_map(tmp_path_factory.mktemp("stadium") / "stadium.yaml", (r > r_in) & (r < r_out), resolution,
                    origin=(-4.5, -4.5, 0.0))
    return Track.from_map(path)


@pytest.fixture(scope="module")
def sim(stadium) -> MujocoSim:
    return MujocoSim(stadium)


def test_straight_line_speed_tracking():
    yaw = 0.3  # off the world axes: the friction cone must not prefer them
    car = _car((0.0, 0.0, yaw))
    car.step(3.0, 0.0, 200)
    speed, lateral, yaw_rate = car.velocity
    assert speed == pytest.approx(3.0, rel=0.01)
    x, y, heading = car.pose
    assert abs(lateral) < 1e-3 and abs(yaw_rate) < 1e-3
    assert heading == pytest.approx(yaw, abs=1e-4)
    assert abs(-math.sin(yaw) * x + math.cos(yaw) * y) < 1e-3  # no drift off the line driven
    # The wheels roll: their surface speeds are the chassis speed.
    np.testing.assert_allclose(car.wheel_speeds, speed, rtol=0.01)
    # Braking back to rest.
    car.step(0.0, 0.0, 150)
    assert abs(car.velocity[0]) < 0.02


def test_full_throttle_and_braking_neither_bounce_nor_lift_a_wheel():
    car = _car()
    rest = car.data.qpos[2]
    heave = []
    for k in range(300):
        car.step(PARAMS.max_speed if k < 150 else 0.0, 0.0, 1)
        heave.append(car.data.qpos[2] - rest)
        assert car.data.ncon == 4  # every tyre on the floor, and nothing else touching
    assert np.max(np.abs(heave)) < 2e-3
    assert abs(car.velocity[0]) < 0.05


@pytest.mark.parametrize("steering", [0.1, 0.25, 0.4])
def test_low_speed_turning_radius_is_the_kinematic_one(steering):
    car = _car()
    car.step(1.0, steering, 300)
    speed, lateral, yaw_rate = car.velocity
    radius = math.hypot(speed, lateral) / yaw_rate  # of the centre of gravity
    kinematic = math.hypot(PARAMS.wheelbase / math.tan(steering), PARAMS.lr)
    assert radius == pytest.approx(kinematic, rel=0.05)
    assert car.steering == pytest.approx(steering, abs=1e-4)
    # The slip angle of the centre of gravity is the kinematic one too.
    kinematic_slip = math.atan(PARAMS.lr / PARAMS.wheelbase * math.tan(steering))
    assert math.atan2(lateral, speed) == pytest.approx(kinematic_slip, abs=0.01)


def test_steering_follows_the_rate_limit():
    car = _car()
    car.step(1.0, 0.4, 5)
    # 3.2 rad/s for 0.05 s, less the servo's lag.
    assert 0.12 < car.steering <= PARAMS.max_steering_rate * 0.05 + 1e-6


@pytest.mark.parametrize("speed", [7.0, 20.0])
@pytest.mark.parametrize("phase", [0.0, 0.4, 0.8])
def test_driving_into_a_wall_is_a_crash_not_a_tunnel(speed, phase):
    # Starts a fraction of a physics step's travel apart: where the last step before the wall ends varies.
    car = _car(pose=(phase * MAX_STEP_TRAVEL, 0.0, 0.0), wall=True, params=VehicleParams(max_speed=speed))
    assert speed * car.model.opt.timestep <= MAX_STEP_TRAVEL + 1e-12
    steps = 0
    while not car.crashed and steps < 600:
        steps += car.step(speed, 0.0, 1)
    assert car.crashed and not car.failed
    # At most a physics step of travel into the wall, then stopped; and still stopped short of its far side
    # with the drive pushing on for half a second.
    assert car.pose[0] + PARAMS.length / 2 < WALL_X - WALL_THICKNESS / 2 + speed * car.model.opt.timestep
    for _ in range(50):
        mujoco.mj_step(car.model, car.data, nstep=round(car.config.control_dt / car.model.opt.timestep))
        assert car.pose[0] + PARAMS.length / 2 < WALL_X + WALL_THICKNESS / 2
    assert car.step(speed, 0.0, 1) == 0  # the episode is over


def test_nan_control_is_a_physics_failure():
    car = _car()
    car.step(2.0, 0.0, 10)
    assert car.step(float("nan"), 0.0, 1) == 0
    assert car.failed


def test_divergent_state_is_a_physics_failure():
    car = _car()
    car.step(2.0, 0.0, 10)
    car.data.qvel[car.model.jnt_dofadr[car.model.joint("car/chassis").id]] = 1e12
    car.step(2.0, 0.0, 5)
    assert car.failed


def test_random_driving_gives_no_warning():
    car = _car()
    rng = np.random.default_rng(1)
    for _ in range(50):
        car.step(rng.uniform(-2.0, PARAMS.max_speed), rng.uniform(-0.5, 0.5), 10)
    assert not car.failed and not car.data.warning.number.any()


def test_reset_state(sim, stadium):
    state = sim.reset()
    np.testing.assert_allclose(state.pose, stadium.start_pose, atol=1e-9)
    assert state.time == 0.0 and abs(state.speed) < 1e-6 and abs(state.steering) < 1e-9
    assert state.ranges.shape == (sim.config.num_beams,)
    assert np.all((state.ranges > 0) & (state.ranges <= sim.config.max_range))
    assert not state.crashed and not state.physics_failure
    assert state.progress == 0.0 and state.laps == 0 and state.lap_times == ()
    assert abs(state.lateral_offset) < 1e-6 and abs(state.heading_error) < 1e-6
    # Side beams: the centre line lies 1 m from either wall.
    assert state.ranges[0] == pytest.approx(1.0, abs=0.06) and state.ranges[-1] == pytest.approx(1.0, abs=0.06)


def _follow_centerline(sim, track, state, speed=3.0, lookahead=1.0):
    """Pure pursuit on the centre line: the references for the next planner step."""
    target = track.centerline.point_at(state.s + lookahead)
    x, y, yaw = state.pose
    alpha = math.atan2(target[1] - y, target[0] - x) - yaw
    return speed, math.atan2(2 * PARAMS.wheelbase * math.sin(alpha), lookahead)


def test_drives_the_track_deterministically(sim, stadium):
    trajectories = []
    for _ in range(2):
        state = sim.reset()
        poses = []
        for _ in range(40):
            state = sim.step(*_follow_centerline(sim, stadium, state), n_steps=sim.config.planner_every)
            poses.append(np.concatenate([state.pose, state.ranges, [state.speed, state.steering]]))
        trajectories.append(np.array(poses))
        assert not state.crashed and not state.physics_failure
        assert state.time == pytest.approx(4.0)
        assert state.progress > 9.0 and abs(state.lateral_offset) < 0.3
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


def _straight_into_the_wall(step):
    """Control steps run and poses (straight ahead from the start at 5 m/s) until the car crashes."""
    poses, steps, crashed = [], 0, False
    while not crashed and steps < 300:
        pose, crashed = step()
        poses.append(pose)
        steps += 1
    return steps, np.array(poses)


def test_nearby_walls_are_the_whole_track(sim, stadium):
    """The physics against the few walls near the car is the physics against all of them."""
    def sim_step():
        state = sim.step(5.0, 0.0, 1)
        return state.pose, state.crashed

    def whole_step():
        whole.step(5.0, 0.0, 1)
        return whole.pose, whole.crashed

    sim.reset()
    steps, poses = _straight_into_the_wall(sim_step)
    whole = MujocoCar(scene.track_spec(stadium), pose=stadium.start_pose)
    whole.reset(stadium.start_pose)
    whole.forward()
    reference_steps, reference = _straight_into_the_wall(whole_step)
    assert steps == reference_steps < 300
    np.testing.assert_allclose(poses, reference, atol=1e-9)
    # The crash is where the footprint (the kinematic model's crash test) first meets a wall.
    boxes = sim.rays.boxes
    index = boxes.index(reach=math.hypot(PARAMS.length, PARAMS.width) / 2)
    half = (PARAMS.length / 2, PARAMS.width / 2)
    assert boxes.overlaps(index, poses[-1:], half)[0]
    assert not boxes.overlaps(index, poses[-3:-2], half)[0]


def test_obstacle_ahead_is_seen_and_crashed_into(sim, stadium):
    x, y, yaw = stadium.start_pose
    ahead = 1.5
    obstacle = [x + ahead * math.cos(yaw), y + ahead * math.sin(yaw), yaw]
    state = sim.reset(obstacles=[obstacle])
    # The two beams either side of the heading meet the obstacle's near face.
    forward = np.argsort(np.abs(sim.config.beam_angles))[:2]
    face = ahead - sim.config.obstacle_size / 2
    np.testing.assert_allclose(state.ranges[forward], face / np.cos(sim.config.beam_angles[forward]), atol=0.01)
    for _ in range(30):
        state = sim.step(3.0, 0.0, 10)
        if state.crashed:
            break
    assert state.crashed and not state.physics_failure
    assert state.progress < ahead
    assert sim.step(3.0, 0.0, 10).time == state.time  # the episode is over
    # The next episode is clean again.
    assert not sim.reset().crashed


def test_a_crash_margin_makes_a_near_pass_a_crash(sim, stadium):
    x, y, yaw = stadium.start_pose
    # A square 5 cm beside the body: clear of the chassis, inside a 10 cm margin.
    offset = PARAMS.width / 2 + 0.05 + sim.config.obstacle_size / 2
    square = [[x - offset * math.sin(yaw), y + offset * math.cos(yaw), yaw]]
    margin = MujocoSim(stadium, config=SimConfig(crash_margin=0.1))
    assert not sim.reset(obstacles=square).crashed
    assert margin.reset(obstacles=square).crashed
    state = margin.reset()  # in the clear, the margin meets nothing
    for _ in range(20):
        state = margin.step(2.0, 0.0, 10)
    assert not state.crashed and state.progress > 2.0


def test_nan_reference_ends_the_episode_as_a_physics_failure(sim):
    sim.reset()
    sim.step(2.0, 0.0, 10)
    state = sim.step(2.0, float("nan"), 10)
    assert state.physics_failure
    assert not sim.reset().physics_failure


def test_bad_steps_raise(sim):
    with pytest.raises(ValueError, match="n_steps"):
        sim.step(1.0, 0.0, 0)
    with pytest.raises(ValueError, match="pose"):
        sim.reset(pose=(0.0, float("inf"), 0.0))


def test_other_rates(stadium):
    config = SimConfig(physics_dt=0.005, control_dt=0.02, num_beams=5)
    sim = MujocoSim(stadium, config=config)
    state = sim.step(2.0, 0.0, 10)
    assert state.time == pytest.approx(0.2) and state.ranges.shape == (5,)
    assert 1.2 < state.speed < 2.0 and not state.physics_failure
