"""Walls and the track scene: the MuJoCo geometry agrees with the occupancy grid it came from."""

import mujoco
import numpy as np
import pytest
from scipy import ndimage

from conftest import REAL_MAPS
from f1tenth_mj import scene, walls
from f1tenth_mj.assets import builtin_tracks
from f1tenth_mj.maps import load_map
from f1tenth_mj.track import load_track

TRACKS = [*builtin_tracks(), "porto", "f1_aut", "Spielberg"]
RAY_GROUPS = np.array([0, 1, 0, 0, 1, 0], dtype=np.uint8)  # walls and obstacles
RAY_RANGE = 10.0
RAY_HEIGHT = 0.1


@pytest.fixture(scope="module", params=TRACKS)
def built(request, shared_maps):
    """(track, compiled scene, data) per track."""
    track = load_track(REAL_MAPS.get(request.param, request.param))
    model = scene.track_spec(track).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return track, model, data


def _cast(model, data, origins, angles) -> np.ndarray:
    """mj_ray distances in the lidar plane against walls and obstacles; inf beyond RAY_RANGE."""
    geom = np.zeros(1, dtype=np.int32)
    hits = np.array([
        mujoco.mj_ray(model, data, [x, y, RAY_HEIGHT], [np.cos(a), np.sin(a), 0.0], RAY_GROUPS, 1, -1, geom)
        for (x, y), a in zip(origins, angles)
    ])
    return np.where((hits < 0) | (hits > RAY_RANGE), np.inf, hits)


def _march(grid, origins, angles) -> np.ndarray:
    """Distance to the first non-free cell along each ray, stepping a tenth of a cell; inf beyond RAY_RANGE."""
    steps = np.arange(0.0, RAY_RANGE, 0.1 * grid.resolution)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = origins[:, None, :] + steps[None, :, None] * directions[:, None, :]
    blocked = ~grid.is_free(points)
    return np.where(blocked.any(axis=1), steps[np.argmax(blocked, axis=1)], np.inf)


def _random_rays(track, rng, count):
    """Origins inside the track (free cells) and random directions."""
    s = rng.uniform(0.0, track.length, count)
    w_left, w_right = track.width_at(s)
    offset = rng.uniform(-0.8 * w_right, 0.8 * w_left)
    line = track.centerline
    normal = np.stack([-np.sin(line.heading_at(s)), np.cos(line.heading_at(s))], axis=1)
    origins = line.point_at(s) + offset[:, None] * normal
    origins = origins[track.map.is_free(origins)]
    return origins, rng.uniform(-np.pi, np.pi, len(origins))


def test_scene_compiles_with_named_walls_groups_and_parked_obstacles(built):
    track, model, data = built
    groups = {name: model.geom(name).group[0] for name in ("floor", "wall_0", "walls_visual", "obstacle_0")}
    assert groups == {"floor": 0, "wall_0": 1, "walls_visual": 2, "obstacle_0": 4}
    assert model.geom("walls_visual").contype[0] == model.geom("walls_visual").conaffinity[0] == 0
    assert len(scene.obstacle_mocap_ids(model)) == 4
    assert np.all(data.mocap_pos[:, 2] == scene.PARK_DEPTH)
    assert model.cam("top").pos[2] > 0 and model.light("sun").castshadow[0] == 0


def test_rays_agree_with_the_grid(built):
    """mj_ray against the boxes vs ray marching on the grid, from random points on the track."""
    track, model, data = built
    grid = track.map
    origins, angles = _random_rays(track, np.random.default_rng(0), 300)
    mj, marched = _cast(model, data, origins, angles), _march(grid, origins, angles)
    both = np.isfinite(mj) & np.isfinite(marched)
    assert np.mean(np.isfinite(mj) == np.isfinite(marched)) > 0.97
    error = np.abs(mj[both] - marched[both]) / grid.resolution
    # Grazing rays turn the sub-cell offset of a simplified segment into a long error along the ray.
    assert np.median(error) < 0.6
    assert np.mean(error < 2.0) > 0.9
    # Every mj_ray hit lies on a wall of the grid: within 1.5 cells of a cell that is not free.
    hit = origins[both] + mj[both, None] * np.stack([np.cos(angles[both]), np.sin(angles[both])], axis=1)
    rows, cols = grid.world_to_pixel(hit)
    to_wall = ndimage.distance_transform_edt(grid.free)[rows.clip(0, grid.shape[0] - 1), cols.clip(0, grid.shape[1] - 1)]
    assert to_wall.max() <= 1.5


def test_real_race_track_stays_within_the_box_budget(shared_maps):
    spielberg = load_map(REAL_MAPS["Spielberg"])
    assert len(walls.wall_boxes(spielberg)) < 1600  # the whole map, outside walls included
    assert len(walls.wall_boxes(spielberg, walls.connected_free(spielberg, [[0.0, 0.0]]))) < 800


def test_box_free_faces_face_the_track(built):
    track, _, _ = built
    boxes = walls.wall_boxes(track.map, walls.connected_free(track.map, track.centerline.xy))
    into_wall = np.stack([-np.sin(boxes.yaws), np.cos(boxes.yaws)], axis=1)
    face = boxes.centers - boxes.half_thickness * into_wall
    step = 1.5 * track.map.resolution  # beyond the simplification's sub-cell offset
    assert np.mean(track.map.is_free(face - step * into_wall)) > 0.97
    assert np.mean(track.map.is_free(face + 0.5 * step * into_wall)) < 0.05
    assert boxes.half_thickness == pytest.approx(0.5 * track.map.resolution)


def test_wall_mesh_is_closed_and_stands_on_the_floor():
    grid = load_track("oval_small").map
    boxes = walls.wall_boxes(grid)
    mesh = walls.wall_mesh(grid, boxes)
    assert mesh.is_watertight
    assert mesh.bounds[0, 2] == 0.0 and mesh.bounds[1, 2] == pytest.approx(boxes.height)
    assert len(mesh.faces) == 12 * len(boxes)


def test_obstacles_move_and_park(built):
    track, model, data = built
    x, y, yaw = track.start_pose
    ahead = np.array([x + 1.5 * np.cos(yaw), y + 1.5 * np.sin(yaw)])
    scene.set_obstacles(model, data, [[*ahead, 0.3]])
    mujoco.mj_forward(model, data)
    ids = scene.obstacle_mocap_ids(model)
    assert data.mocap_pos[ids[0]] == pytest.approx([*ahead, 0.3])
    assert np.all(data.mocap_pos[ids[1:], 2] == scene.PARK_DEPTH)
    # A ray from the start straight ahead stops on the cube's face, nearer than the centre.
    distance = _cast(model, data, [[x, y]], [yaw])[0]
    assert 1.5 - 0.3 * np.sqrt(2) - 1e-6 <= distance <= 1.5 - 0.3 + 1e-6
    scene.set_obstacles(model, data, np.zeros((0, 3)))
    mujoco.mj_forward(model, data)
    assert np.all(data.mocap_pos[:, 2] == scene.PARK_DEPTH)
    assert _cast(model, data, [[x, y]], [yaw])[0] > 1.5
    with pytest.raises(ValueError, match="5 obstacles"):
        scene.set_obstacles(model, data, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="shape"):
        scene.set_obstacles(model, data, np.zeros((3, 2)))


def test_bad_arguments_are_named():
    grid = load_track("oval_small").map
    with pytest.raises(ValueError, match="thickness"):
        walls.wall_boxes(grid, thickness=0.0)
    with pytest.raises(ValueError, match="free cell"):
        walls.connected_free(grid, [[1e3, 1e3]])
    with pytest.raises(ValueError, match="obstacle_size"):
        scene.track_spec(grid, obstacle_size=-1.0)


def test_a_car_sized_box_touches_walls_only_where_the_grid_has_them():
    track = load_track("hairpins")
    spec = scene.track_spec(track)
    probe = spec.worldbody.add_body(name="probe")
    probe.add_freejoint()
    probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.25, 0.15, 0.05], group=3)
    model = spec.compile()
    data = mujoco.MjData(model)
    wall_geoms = {model.geom(i).name for i in range(model.ngeom)} - {"floor", "probe"}

    def touched(x, y, yaw):
        data.qpos[:7] = [x, y, 0.06, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        mujoco.mj_forward(model, data)
        pairs = {(model.geom(c.geom1).name, model.geom(c.geom2).name) for c in data.contact[: data.ncon]}
        return {name for pair in pairs for name in pair} & wall_geoms

    x, y, yaw = track.start_pose
    assert not touched(x, y, yaw)
    # Sideways to the left edge: touching once the box's half width passes the free width.
    w_left = track.w_left[0]
    left = np.array([-np.sin(yaw), np.cos(yaw)])
    for reach, expect in ((w_left - 0.15 - 2 * track.map.resolution, False), (w_left - 0.15 + 2 * track.map.resolution, True)):
        hit = touched(*(np.array([x, y]) + reach * left), yaw)
        assert bool(hit) == expect and "walls_visual" not in hit
