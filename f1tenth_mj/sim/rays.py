"""The one range finder of both simulators, and the plane geometry of walls and obstacles it shares.

Walls (geom group 1) and obstacles (group 4) are upright boxes, so a horizontal ray at a fixed height meets
them exactly where it meets their rectangular footprints in the plane. Casting against those rectangles
with numpy gives MuJoCo's `mj_ray` distances (to rounding) at a fraction of its cost:

- a grid of cells lists, per cell, the wall boxes within reach of any point of the cell (built once);
- of each candidate box only the sides facing the ray origin are kept, and a beam meets such a side exactly
  when its direction lies between the directions to the side's two ends; the beams in that angle follow
  from the evenly spaced beam layout by index arithmetic, so each beam is tested only against the few sides
  it actually crosses (no per-beam, per-box slab test);
- the distance to a side along beam angle theta is d / cos(theta - phi) (d the distance to the side's line,
  phi the direction of its inward normal), and the nearest per beam wins.
"""

from __future__ import annotations

import mujoco
import numpy as np

from f1tenth_mj.sim.base import SimConfig

WALL_GROUP = 1
OBSTACLE_GROUP = 4
RAY_HEIGHT = 0.1
"""Height of the beams above the floor (m)."""

# Cell-box pairs per chunk when the cell tables are built.
_CHUNK = 1 << 22
# Beams within this angle of a side's end count as meeting it (a beam through a corner meets both sides).
_ANGLE_EPS = 1e-9
# Outward normal of a side in box coordinates, by 2 kind + (sign > 0): -x, +x, -y, +y.
_NORMAL_ANGLE = np.array([np.pi, 0.0, -np.pi / 2, np.pi / 2])
# A side's angular interval and its copy one turn earlier.
_COPIES = np.array([[0.0], [2 * np.pi]])


class _CellIndex:
    """A uniform grid that lists, per cell, the boxes within `reach` of any point of the cell."""

    def __init__(self, centers: np.ndarray, radii: np.ndarray, distance, reach: float, cell_size: float):
        """distance(points (P, 2)) -> (P, M) distances from points to the M boxes, whose centres and circumradii are given."""
        self.cell_size = cell_size
        if len(centers) == 0:
            self.origin = np.zeros(2)
            self.shape = (1, 1)
            self.table = np.zeros((1, 0), dtype=np.int64)
            return
        lo = centers.min(axis=0) - radii.max() - reach
        hi = centers.max(axis=0) + radii.max() + reach
        self.origin = lo
        self.shape = tuple(np.maximum(np.ceil((hi - lo) / cell_size).astype(int), 1))
        ix, iy = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        cell_centers = lo + (np.stack([ix.ravel(), iy.ravel()], axis=1) + 0.5) * cell_size
        # A box can reach a point of a cell only if it comes this close to the cell's centre.
        limit = reach + cell_size / np.sqrt(2.0)
        near = np.concatenate([distance(chunk) <= limit for chunk in np.array_split(
            cell_centers, max(1, len(cell_centers) * len(radii) // _CHUNK))])
        width = max(int(near.sum(axis=1).max()), 1)
        # Pad with an index one past the last box: callers append a box that never hits.
        order = np.argsort(~near, axis=1, kind="stable")[:, :width]
        self.table = np.where(np.take_along_axis(near, order, axis=1), order, len(radii))

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Cell numbers (B,) of points (B, 2), rows of `table`; points off the grid get a border cell (no box in reach)."""
        cells = np.floor((xy - self.origin) / self.cell_size).astype(np.int64)
        return np.ravel_multi_index((cells[:, 0], cells[:, 1]), self.shape, mode="clip")


class Boxes:
    """The plane footprints of the upright wall and obstacle boxes of a compiled MuJoCo model, cut at one height.

    Boxes are packed as rows (centre x, centre y, cos yaw, -sin yaw, sin yaw, cos yaw, half length x,
    half length y, yaw): the two rotation columns give box coordinates of a world offset (dx, dy) as
    dx (cos, -sin) + dy (sin, cos);
    the fixed ones (walls) are read once, the moving ones (obstacles on mocap bodies) by `refresh`.
    """

    def __init__(self, model: mujoco.MjModel, height: float = RAY_HEIGHT):
        ids = np.flatnonzero(np.isin(model.geom_group, (WALL_GROUP, OBSTACLE_GROUP)))
        bad = ids[model.geom_type[ids] != mujoco.mjtGeom.mjGEOM_BOX]
        if len(bad):
            raise ValueError(f"wall and obstacle geoms must be boxes; geom {_geom_name(model, bad[0])} is not")
        body = model.geom_bodyid[ids]
        fixed = (model.body_weldid[body] == 0) & (model.body_mocapid[body] == -1)
        self.height = height
        self._model = model
        self._moving_ids = ids[~fixed]
        self._moving_key = None
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self.fixed = self._planar(data, ids[fixed])
        self.moving = self._planar(data, self._moving_ids)
        self._indexes: list[_CellIndex] = []
        self._pack()

    def _planar(self, data: mujoco.MjData, ids: np.ndarray) -> np.ndarray:
        """Packed rows (K, 7) of the boxes among ids that the height plane cuts."""
        xmat = data.geom_xmat[ids].reshape(-1, 3, 3)
        pos = data.geom_xpos[ids]
        size = self._model.geom_size[ids]
        upright = np.abs(xmat[:, 2, 2]) > 1.0 - 1e-9
        # A tilted box near the plane would cut it in some other polygon; a parked or sunken one does not matter.
        tilted = ids[~upright & (np.abs(pos[:, 2] - self.height) < np.linalg.norm(size, axis=1))]
        if len(tilted):
            raise ValueError(f"geom {_geom_name(self._model, tilted[0])} is not upright: boxes must turn about z only")
        cut = upright & (np.abs(pos[:, 2] - self.height) <= size[:, 2])
        yaw = np.arctan2(xmat[cut, 1, 0], xmat[cut, 0, 0])
        cos, sin = np.cos(yaw), np.sin(yaw)
        return np.column_stack([pos[cut, :2], cos, -sin, sin, cos, size[cut, :2], yaw])

    def index(self, reach: float, cell_size: float = 1.0) -> _CellIndex:
        """A grid listing, per cell, the fixed boxes within reach (a ray's range, a footprint's radius) and all moving ones."""
        fixed = self.fixed
        index = _CellIndex(fixed[:, :2], np.hypot(fixed[:, 6], fixed[:, 7]), self._fixed_distance, reach, cell_size)
        self._indexes.append(index)
        index.rows = self._with_moving(index.table)
        return index

    def _fixed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distances (P, M) from points (P, 2) to the rectangles of the fixed boxes."""
        fixed = self.fixed
        rel = points[:, None, :] - fixed[None, :, :2]
        local = rel[..., :1] * fixed[:, 2:4] + rel[..., 1:] * fixed[:, 4:6]
        return np.linalg.norm(np.maximum(np.abs(local) - fixed[:, 6:8], 0.0), axis=-1)

    def _pack(self) -> None:
        # Row len(fixed) is the padding of the cell tables: far away, so that it faces nothing and meets nothing.
        pad = np.array([[1e9, 1e9, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
        self.packed = np.concatenate([self.fixed, pad, self.moving])
        for index in self._indexes:
            index.rows = self._with_moving(index.table)

    def _with_moving(self, table: np.ndarray) -> np.ndarray:
        """A cell table (cells, C) of fixed-box rows, with the rows of every moving box appended to each cell."""
        moving = np.arange(len(self.fixed) + 1, len(self.packed))
        return np.concatenate([table, np.broadcast_to(moving, (len(table), len(moving)))], axis=1)

    def refresh(self, data: mujoco.MjData) -> None:
        """Re-read the moving boxes from data, if they moved."""
        ids = self._moving_ids
        key = np.concatenate([data.geom_xpos[ids].ravel(), data.geom_xmat[ids].ravel()])
        if self._moving_key is None or not np.array_equal(key, self._moving_key):
            self.moving = self._planar(data, ids)
            self._moving_key = key
            self._pack()

    def cast(self, index: _CellIndex, poses: np.ndarray, beam_angles: np.ndarray, max_range: float) -> np.ndarray:
        """Distances (B, N) along evenly spaced beam_angles (relative to each yaw) from poses (B, 3); misses read max_range.

        index must reach max_range.

        A beam starting inside a box reads 0 (MuJoCo would report the way out).
        """
        n_cars, n_beams = len(poses), len(beam_angles)
        step = (beam_angles[-1] - beam_angles[0]) / (n_beams - 1) if n_beams > 1 else 2 * np.pi
        first = poses[:, 2] + beam_angles[0]
        rows = index.rows[index.cells(poses[:, :2])]
        n_cand = rows.shape[1]
        box = self.packed[rows.ravel()]
        rel = np.repeat(poses[:, :2], n_cand, axis=0) - box[:, :2]
        local = rel[:, :1] * box[:, 2:4] + rel[:, 1:] * box[:, 4:6]
        # Distance from the origin to the line of the x side and of the y side that face it (if positive).
        dist = np.abs(local) - box[:, 6:8]
        ranges = np.full(n_cars * n_beams, max_range)
        pair, kind = np.nonzero((dist > 0) & (dist < max_range))
        if len(pair):
            car = pair // n_cand
            d = dist[pair, kind]
            ox, oy = local[pair].T
            sign = np.sign(local[pair, kind])
            hx, hy, yaw = box[pair, 6:9].T
            # Ends of a side in counter-clockwise order as seen from outside: x side sign*(hx, hy) -> sign*(hx, -hy),
            # y side sign*(-hx, hy) -> sign*(hx, hy).
            flip = 1 - 2 * kind
            lo = np.arctan2(sign * hy - oy, sign * flip * hx - ox) + yaw
            hi = np.arctan2(-sign * flip * hy - oy, sign * hx - ox) + yaw
            width = np.mod(hi - lo, 2 * np.pi)
            # A side's angle, relative to the first beam, may wrap past 2 pi: its copy one turn earlier is cast too.
            start = np.mod(lo - first[car], 2 * np.pi) - _COPIES
            k_lo = np.maximum(np.ceil((start - _ANGLE_EPS) / step), 0)
            k_hi = np.minimum(np.floor((start + width + _ANGLE_EPS) / step), n_beams - 1)
            counts = np.maximum(k_hi - k_lo + 1, 0).astype(np.int64).ravel()
            # The beam meets a side's line at d / cos(theta - normal - pi) with theta = first + k step; the flat
            # beam index car N + k carries the car's offset, which `base` takes back out.
            normal = yaw + _NORMAL_ANGLE[2 * kind + (sign > 0)]
            base = first[car] - normal - np.pi - car * (n_beams * step)
            offset = (k_lo + car * n_beams).astype(np.int64).ravel()
            side = np.repeat(np.arange(2 * len(pair)) % len(pair), counts)
            beam = np.arange(len(side)) - np.repeat(np.cumsum(counts) - counts - offset, counts)
            np.minimum.at(ranges, beam, d[side] / np.cos(base[side] + beam * step))
        ranges = ranges.reshape(n_cars, n_beams)
        inside = (dist.max(axis=1) < 0).reshape(n_cars, n_cand).any(axis=1)
        ranges[inside] = 0.0
        return ranges


    def overlaps(self, index: _CellIndex, poses: np.ndarray, half: tuple[float, float]) -> np.ndarray:
        """Whether rectangles of half extents (along, across) centred at poses (B, 3) overlap any box (B,); touching is not overlapping.

        index must reach the rectangle's circumradius. Separating axis test on the four side directions.
        """
        rows = index.rows[index.cells(poses[:, :2])]
        n_cand = rows.shape[1]
        box = self.packed[rows.ravel()]
        rel = box[:, :2] - np.repeat(poses[:, :2], n_cand, axis=0)
        cos_c, sin_c = np.repeat(np.cos(poses[:, 2]), n_cand), np.repeat(np.sin(poses[:, 2]), n_cand)
        in_car = np.abs([rel[:, 0] * cos_c + rel[:, 1] * sin_c, rel[:, 1] * cos_c - rel[:, 0] * sin_c])
        in_box = np.abs(rel[:, :1] * box[:, 2:4] + rel[:, 1:] * box[:, 4:6]).T
        # Cosine and sine of the box's yaw relative to the car's.
        c = np.abs(box[:, 5] * cos_c + box[:, 4] * sin_c)
        s = np.abs(box[:, 4] * cos_c - box[:, 5] * sin_c)
        a, b = half
        hx, hy = box[:, 6], box[:, 7]
        apart = (
            (in_car[0] > a + hx * c + hy * s)
            | (in_car[1] > b + hx * s + hy * c)
            | (in_box[0] > hx + a * c + b * s)
            | (in_box[1] > hy + a * s + b * c)
        )
        return ~apart.reshape(len(poses), n_cand).all(axis=1)


def _geom_name(model: mujoco.MjModel, geom: int) -> str:
    """A geom's name, or its number when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or f"#{geom}"


class RayCaster:
    """The range finder of SimConfig (beam count, field of view, range) against the walls and obstacles of a model."""

    def __init__(self, model: mujoco.MjModel, config: SimConfig, height: float = RAY_HEIGHT):
        self.config = config
        self.beam_angles = config.beam_angles
        self.boxes = Boxes(model, height=height)
        self._index = self.boxes.index(reach=config.max_range)

    def scan(self, data: mujoco.MjData, pose) -> np.ndarray:
        """Ranges (num_beams,) from pose (x, y, yaw), with the obstacles where data has them."""
        return self.scan_batch(data, np.asarray(pose, dtype=np.float64)[None])[0]

    def scan_batch(self, data: mujoco.MjData, poses) -> np.ndarray:
        """Ranges (B, num_beams) from poses (B, 3) at once, against the same walls and obstacles."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must have shape (B, 3), got {poses.shape}")
        self.boxes.refresh(data)
        return self.boxes.cast(self._index, poses, self.beam_angles, self.config.max_range)
