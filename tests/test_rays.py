"""The shared range finder against MuJoCo's own ray casting, and the footprint overlap test it shares its boxes with."""

import mujoco
import numpy as np
import pytest

from f1tenth_mj import scene
from f1tenth_mj.sim.base import FOOTPRINT_CELL, SimConfig
from f1tenth_mj.sim.obstacles import sample_obstacles
from f1tenth_mj.sim.rays import RAY_HEIGHT, Boxes, RayCaster
from f1tenth_mj.track import load_track
from conftest import REAL_MAPS

GROUPS = np.array([0, 1, 0, 0, 1, 0], dtype=np.uint8)


def _box(spec_body, pos, half, yaw=0.0, group=1, **kw):
    return spec_body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=half, group=group,
                              quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], **kw)


def _wall_model(with_car: bool = False) -> mujoco.MjModel:
    """A wall whose near face is the plane x = 2, and optionally a car box (group 3) around the origin."""
    spec = mujoco.MjSpec()
    _box(spec.worldbody, [2.05, 0.0, 0.125], [0.05, 3.0, 0.125])
    if with_car:
        car = spec.worldbody.add_body(name="car", pos=[0, 0, 0.1])
        car.add_freejoint()
        _box(car, [0, 0, 0], [0.29, 0.155, 0.08], group=3)
    return spec.compile()


def _mj_ranges(model, data, pose, angles, max_range):
    out = []
    for a in pose[2] + angles:
        d = mujoco.mj_ray(model, data, np.array([pose[0], pose[1], RAY_HEIGHT]), np.array([np.cos(a), np.sin(a), 0.0]),
                          GROUPS, 1, -1, np.zeros(1, np.int32))
        out.append(max_range if d < 0 or d > max_range else d)
    return np.array(out)


@pytest.fixture(scope="module")
def porto():
    track = load_track(REAL_MAPS["porto"])
    model = scene.track_spec(track).compile()
    data = mujoco.MjData(model)
    return track, model, data


def test_wall_at_known_distance():
    model = _wall_model()
    config = SimConfig(num_beams=7, fov=np.pi / 2)
    ranges = RayCaster(model, config).scan(mujoco.MjData(model), (0.0, 0.0, 0.0))
    # Beams within +-45 degrees meet the face x = 2 at 2 / cos(angle).
    np.testing.assert_allclose(ranges, 2.0 / np.cos(config.beam_angles), atol=1e-9)


def test_miss_reads_max_range_and_backwards_sees_nothing():
    model = _wall_model()
    ranges = RayCaster(model, SimConfig()).scan(mujoco.MjData(model), (0.0, 0.0, np.pi))
    np.testing.assert_array_equal(ranges, 4.0)


def test_beams_never_hit_the_car():
    model = _wall_model(with_car=True)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ranges = RayCaster(model, SimConfig(num_beams=1)).scan(data, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(ranges, [2.0], atol=1e-9)


def test_non_box_walls_are_refused():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.1, 0.2, 0], group=1, name="post")
    with pytest.raises(ValueError, match="post"):
        RayCaster(spec.compile(), SimConfig())


@pytest.mark.parametrize("num_beams, fov", [(10, np.pi), (1080, 1.5 * np.pi), (9, 2 * np.pi)])
def test_matches_mujoco_on_a_real_track_with_obstacles(porto, num_beams, fov):
    track, model, data = porto
    rng = np.random.default_rng(num_beams)
    s = np.array([4.0, 9.0, 15.0, 22.0])
    xy = track.centerline.point_at(s)
    scene.set_obstacles(model, data, np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(s))]))
    mujoco.mj_forward(model, data)
    config = SimConfig(num_beams=num_beams, fov=fov)
    caster = RayCaster(model, config)
    checked = 0
    for _ in range(40 if num_beams < 100 else 8):
        s0 = rng.uniform(0, track.length)
        pose = np.array([*track.centerline.point_at(s0) + rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)])
        ranges = caster.scan(data, pose)
        if np.any(ranges == 0):
            continue  # inside a wall or an obstacle, where MuJoCo reports the way out
        np.testing.assert_allclose(ranges, _mj_ranges(model, data, pose, config.beam_angles, 4.0), atol=1e-6)
        checked += 1
    assert checked >= 4


@pytest.mark.parametrize("num_beams", [10, 21, 200])
def test_batched_scan_equals_single_scans(porto, num_beams):
    # A single scan of a few beams is MuJoCo's (mj_multiRay), a batch numpy's: the same to rounding, with the
    # obstacles where data has them now, and 0 from a pose inside an obstacle.
    track, model, data = porto
    caster = RayCaster(model, SimConfig(num_beams=num_beams, fov=1.5 * np.pi))
    s = np.linspace(0, track.length, 17, endpoint=False)
    poses = np.column_stack([track.centerline.point_at(s), track.centerline.heading_at(s) + 0.3])
    scans = []
    for obstacles in (np.zeros((0, 3)), np.column_stack([track.centerline.point_at(s[[2, 9]] + 1.0), [0.4, 1.0]])):
        scene.set_obstacles(model, data, obstacles)
        mujoco.mj_forward(model, data)
        caster.boxes.refresh(data)  # as the kinematic model does when it places obstacles, before any scan
        inside = np.vstack([poses, [[*obstacles[0, :2], 0.0]]]) if len(obstacles) else poses
        batch = caster.scan_batch(data, inside)
        np.testing.assert_allclose(batch, [caster.scan(data, p) for p in inside], rtol=0, atol=1e-12)
        assert np.all(batch[:len(poses)] > 0) and np.any(batch < 4.0)
        scans.append(batch)
    # The obstacles 1 m ahead of poses 2 and 9 are seen, from inside one every beam reads 0.
    assert np.all(scans[1][-1] == 0.0)
    assert np.all(scans[1][[2, 9]].min(axis=1) < scans[0][[2, 9]].min(axis=1))


def test_dense_scan_matches_mujoco_at_wall_corners_and_inside():
    # Poses a centimetre off the corners of wall boxes of a generated track, and a few metres of wall in
    # reach: beams graze corners and meet short end faces, the cases of a side's ends and which sides face the
    # origin. From inside a box every beam reads 0.
    track = load_track("narrow")
    model = scene.track_spec(track).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    config = SimConfig(num_beams=1080, fov=1.5 * np.pi)
    caster = RayCaster(model, config)
    boxes = caster.boxes.fixed
    rng = np.random.default_rng(3)
    checked = 0
    for i in rng.choice(len(boxes), 6, replace=False):
        cx, cy, c0, c1, s0, s1, hx, hy, _ = boxes[i]
        corner = rng.choice([-1.0, 1.0], 2) * (hx + 0.01, hy + 0.01)
        xy = [cx + corner[0] * c0 + corner[1] * c1, cy + corner[0] * s0 + corner[1] * s1]
        pose = np.array([*xy, rng.uniform(-np.pi, np.pi)])
        ranges = caster.scan(data, pose)
        if np.any(ranges == 0):
            continue  # the corner lies inside the next box of the wall
        np.testing.assert_allclose(ranges, _mj_ranges(model, data, pose, config.beam_angles, 4.0), atol=1e-6)
        checked += 1
    assert checked >= 3
    np.testing.assert_array_equal(caster.scan(data, [*boxes[0, :2], 0.5]), 0.0)


def test_dense_scan_sees_obstacles_placed_in_the_same_cell(porto):
    # A single dense scan keeps its cell's boxes for the next scan from the cell: obstacles placed since (a new
    # version of the moving boxes) and a new origin in the cell must both be cast.
    track, model, data = porto
    config = SimConfig(num_beams=1080, fov=1.5 * np.pi)
    caster = RayCaster(model, config)
    s0 = 12.0
    pose = np.array([*track.centerline.point_at(s0), track.centerline.heading_at(s0)])
    scene.set_obstacles(model, data, np.zeros((0, 3)))
    mujoco.mj_forward(model, data)
    clear = caster.scan(data, pose)
    scene.set_obstacles(model, data, np.array([[*track.centerline.point_at(s0 + 1.2), 0.3]]))
    mujoco.mj_forward(model, data)
    for shift in ([0.0, 0.0, 0.0], [0.02, -0.03, 0.4]):
        moved = pose + shift
        ranges = caster.scan(data, moved)
        np.testing.assert_allclose(ranges, _mj_ranges(model, data, moved, config.beam_angles, 4.0), atol=1e-6)
    ahead = np.abs(config.beam_angles) < 0.1
    assert np.all(caster.scan(data, pose)[ahead] < 1.2) and np.all(clear[ahead] > 1.2)


def _overlap(box_pose, half, car_pose, car_half=(0.29, 0.155)):
    spec = mujoco.MjSpec()
    _box(spec.worldbody, [box_pose[0], box_pose[1], 0.2], [*half, 0.2], yaw=box_pose[2])
    boxes = Boxes(spec.compile())
    index = boxes.index(reach=float(np.hypot(*car_half)), cell_size=0.25)
    overlapping = bool(boxes.overlaps(index, np.array([car_pose], dtype=float), car_half)[0])
    assert boxes.overlaps_one(index, *car_pose, car_half) == overlapping
    return overlapping


def test_footprint_overlap_is_exact():
    half = (0.5, 0.05)
    # Face of the box at y = 0.05 (touching at 0.205 is not overlapping), car lying along x.
    assert _overlap((0, 0, 0), half, (0, 0.2049, 0))
    assert not _overlap((0, 0, 0), half, (0, 0.2051, 0))
    # A car standing on its corner: a diagonal reaches hypot(0.29, 0.155) = 0.3288 below its centre.
    yaw = np.arctan2(0.155, 0.29) + np.pi / 2
    assert _overlap((0, 0, 0), half, (0, 0.05 + 0.3287, yaw))
    assert not _overlap((0, 0, 0), half, (0, 0.05 + 0.3289, yaw))
    # Separated only along the box's own axis: past the end of a rotated box.
    assert not _overlap((0, 0, np.pi / 4), half, (0.9, 0.9, 0.0))
    assert _overlap((0, 0, np.pi / 4), half, (0.45, 0.45, 0.0))


def test_one_car_overlap_equals_the_batch_test_beside_walls_and_obstacles(porto):
    track, _, _ = porto
    model = scene.track_spec(track).compile()
    data = mujoco.MjData(model)
    scene.set_obstacles(model, data, sample_obstacles(track, np.random.default_rng(3), 4))
    mujoco.mj_kinematics(model, data)
    boxes, half = Boxes(model), (0.29, 0.155)
    boxes.refresh(data)
    index = boxes.index(reach=float(np.hypot(*half)), cell_size=FOOTPRINT_CELL)
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length, 3000)
    w_left, w_right = track.width_at(s)
    offset = rng.uniform(-w_right - 0.2, w_left + 0.2)  # inside the track, grazing its walls, and through them
    heading = track.centerline.heading_at(s)
    xy = track.centerline.point_at(s) + offset[:, None] * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    poses = np.column_stack([xy, heading + rng.normal(0, 0.6, len(s))])
    batch = boxes.overlaps(index, poses, half)
    one = [boxes.overlaps_one(index, *pose, half) for pose in poses.tolist()]
    np.testing.assert_array_equal(one, batch)
    assert 0.1 < batch.mean() < 0.9  # both outcomes, many times
