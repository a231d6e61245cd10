"""The track scene, built in memory with MjSpec: floor, drivable area, walls, obstacle slots, light, top camera.

The car is attached later (MjSpec.attach), so the scene leaves the world free around the track.
Geom groups: 0 floor, 1 wall collision boxes, 2 visuals (wall mesh, drivable area), 3 car collision, 4 obstacles.
"""

from __future__ import annotations

import mujoco
import numpy as np

from f1tenth_mj import walls
from f1tenth_mj.maps import MapSpec

PARK_DEPTH = -10.0
"""Height (m) of unused obstacles: far below the floor, where no ray in the lidar plane reaches."""

TOP_FOVY = 45.0
"""Vertical field of view (degrees, as MJCF has it for cameras) of the top-down camera."""

_WALL_RGBA = (0.55, 0.35, 0.25, 1.0)
_DRIVABLE_RGBA = (0.4, 0.42, 0.45, 1.0)
_DRIVABLE_HEIGHT = (0.001, 0.003)
"""Bottom and top (m) of the drivable-area slab: just above the floor, far below the lidar plane."""
_OBSTACLE_RGBA = (0.9, 0.45, 0.1, 1.0)


def track_spec(track_or_map, num_obstacle_slots: int = 4, obstacle_size: float = 0.6) -> mujoco.MjSpec:
    """The scene of a Track (walls around its drivable region) or of a whole MapSpec (walls around every free cell)."""
    if num_obstacle_slots < 0:
        raise ValueError(f"num_obstacle_slots must be non-negative, got {num_obstacle_slots!r}")
    if obstacle_size <= 0:
        raise ValueError(f"obstacle_size must be positive, got {obstacle_size!r}")
    if isinstance(track_or_map, MapSpec):
        grid, region, name = track_or_map, None, track_or_map.yaml_path.stem
    else:
        grid, name = track_or_map.map, track_or_map.name
        if grid is None:
            raise ValueError(f"track {name!r} has no occupancy grid to build walls from")
        # Only the walls of the drivable ring: the free land outside a race-track map is never reached.
        region = walls.connected_free(grid, track_or_map.centerline.xy)
    boxes = walls.wall_boxes(grid, region)
    lo = (boxes.centers - boxes.half_lengths[:, None]).min(axis=0)
    hi = (boxes.centers + boxes.half_lengths[:, None]).max(axis=0)
    center, half = 0.5 * (lo + hi), 0.5 * (hi - lo)

    spec = mujoco.MjSpec()
    spec.modelname = f"track_{name}"
    spec.compiler.degree = False
    spec.visual.quality.offsamples = 0
    _add_floor(spec, center, half + 2.0)
    if region is not None:
        _add_drivable_area(spec, track_or_map)
    _add_walls(spec, grid, boxes)
    _add_obstacle_slots(spec, num_obstacle_slots, obstacle_size)
    spec.worldbody.add_light(
        name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[*center, 20.0], dir=[0.2, 0.3, -1.0],
        castshadow=False, diffuse=[0.7, 0.7, 0.7],
    )
    # MuJoCo caps fovy below 180 even for orthographic cameras, too little for a 200 m map:
    # a perspective camera high enough to see the whole track instead.
    height = 1.05 * float(half.max()) / np.tan(np.radians(TOP_FOVY) / 2) + boxes.height
    spec.worldbody.add_camera(name="top", pos=[*center, height], fovy=TOP_FOVY)
    return spec


def scene_xml(spec: mujoco.MjSpec) -> str:
    """The MJCF text of a scene; the wall mesh is written inline, so the file stands alone."""
    return spec.to_xml()


def obstacle_mocap_ids(model: mujoco.MjModel) -> np.ndarray:
    """Mocap indices of the bodies obstacle_0, obstacle_1, ... in slot order."""
    ids = []
    while (body := _find_body(model, f"obstacle_{len(ids)}")) is not None:
        ids.append(int(model.body_mocapid[body]))
    return np.array(ids, dtype=np.int64)


def set_obstacles(model: mujoco.MjModel, data: mujoco.MjData, obstacles) -> None:
    """Places obstacles (K, 3) of x, y, yaw in the first K slots and parks the rest; run mj_forward before rays."""
    obstacles = np.asarray(obstacles, dtype=np.float64)
    if obstacles.size == 0:
        obstacles = np.zeros((0, 3))
    if obstacles.ndim != 2 or obstacles.shape[1] != 3:
        raise ValueError(f"obstacles must be (K, 3) rows of x, y, yaw, got shape {obstacles.shape}")
    ids = obstacle_mocap_ids(model)
    if len(obstacles) > len(ids):
        raise ValueError(f"{len(obstacles)} obstacles given, but the scene has {len(ids)} slots")
    if not np.all(np.isfinite(obstacles)):
        raise ValueError(f"obstacle poses must be finite, got {obstacles.tolist()!r}")
    for slot, mocap in enumerate(ids):
        body = int(np.flatnonzero(model.body_mocapid == mocap)[0])
        if slot < len(obstacles):
            x, y, yaw = obstacles[slot]
            half_height = model.geom_size[model.body_geomadr[body], 2]
            data.mocap_pos[mocap] = (x, y, half_height)
            data.mocap_quat[mocap] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        else:
            data.mocap_pos[mocap] = model.body_pos[body]
            data.mocap_quat[mocap] = (1.0, 0.0, 0.0, 0.0)


def _add_floor(spec: mujoco.MjSpec, center: np.ndarray, half: np.ndarray) -> None:
    spec.add_texture(
        name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.32, 0.34, 0.36], rgb2=[0.28, 0.30, 0.32], width=64, height=64,
    )
    floor = spec.add_material(name="floor", reflectance=0.0, texrepeat=[1.0, 1.0], texuniform=True)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    # The plane's third size is its rendering grid: 1 m cells draw ~5x faster offscreen than 5 cm cells.
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[*center, 0.0], size=[*half, 1.0],
        material="floor", group=0, friction=[1.0, 0.005, 0.0001],
    )


def _add_drivable_area(spec: mujoco.MjSpec, track) -> None:
    """A thin lighter slab between the track's width bounds, so the top view reads as a track; visual only."""
    line = track.centerline
    edges = [line.xy + track.w_left[:, None] * line.normals, line.xy - track.w_right[:, None] * line.normals]
    n = len(line.xy)
    # Layers bottom-left, bottom-right, top-left, top-right; each ring of quads joins two of them.
    vertices = np.concatenate([np.column_stack([edge, np.full(n, z)]) for z in _DRIVABLE_HEIGHT for edge in edges])
    i, j = np.arange(n), (np.arange(n) + 1) % n
    faces = []
    for a, b in ((2, 3), (1, 0), (0, 2), (3, 1)):  # top, bottom, left side, right side, all facing out
        faces += [np.column_stack([a * n + i, b * n + i, b * n + j]), np.column_stack([a * n + i, b * n + j, a * n + j])]
    spec.add_mesh(name="drivable", uservert=vertices.ravel().tolist(), userface=np.concatenate(faces).ravel().tolist())
    spec.worldbody.add_geom(
        name="drivable_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="drivable", group=2,
        contype=0, conaffinity=0, rgba=_DRIVABLE_RGBA,
    )


def _add_walls(spec: mujoco.MjSpec, grid: MapSpec, boxes: walls.WallBoxes) -> None:
    # Static geoms never collide with each other (all welded to the world), so the default
    # contype/conaffinity of 1 makes the walls collide with the car only.
    for i, (center, half_length, yaw) in enumerate(zip(boxes.centers, boxes.half_lengths, boxes.yaws)):
        spec.worldbody.add_geom(
            name=f"wall_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, group=1, rgba=_WALL_RGBA,
            pos=[center[0], center[1], 0.5 * boxes.height],
            quat=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)],
            size=[half_length, boxes.half_thickness, 0.5 * boxes.height],
        )
    mesh = walls.wall_mesh(grid, boxes)
    spec.add_mesh(name="walls", uservert=mesh.vertices.ravel().tolist(), userface=mesh.faces.ravel().tolist())
    spec.worldbody.add_geom(
        name="walls_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="walls", group=2,
        contype=0, conaffinity=0, rgba=_WALL_RGBA,
    )


def _add_obstacle_slots(spec: mujoco.MjSpec, count: int, size: float) -> None:
    for i in range(count):
        body = spec.worldbody.add_body(name=f"obstacle_{i}", mocap=True, pos=[0.0, 0.0, PARK_DEPTH])
        body.add_geom(
            name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[size / 2] * 3, group=4, rgba=_OBSTACLE_RGBA,
        )


def _find_body(model: mujoco.MjModel, name: str) -> int | None:
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    return body if body >= 0 else None
