"""The one range finder of both simulators, and the plane geometry of walls and obstacles it shares.

Walls (geom group 1) and obstacles (group 4) are upright boxes, so a horizontal ray at a fixed height meets
them exactly where it meets their rectangular footprints in the plane. Casting against those rectangles
with numpy gives MuJoCo's `mj_ray` distances (to rounding) at a fraction of its cost. A grid of cells,
built once, lists per cell the wall boxes a ray from the cell can reach; moving boxes (obstacles) are
tested always. Two casts share it:

- a dense fan (`Boxes.cast`, e.g. a 1080-beam LiDAR): of each listed box only the sides facing the origin
  are kept; a beam meets such a side exactly when its direction lies between the directions to the side's
  ends, and the beams in that angle follow from the even beam spacing by index arithmetic, so each beam is
  only tested against the sides it crosses: distance d / cos(theta - phi), d the distance to the side's
  line and phi its inward normal; the nearest per beam wins. The sides (normal, line offset, ends, inward
  angle) are tabled once per box, and a single pose keeps its cell's rows for the next scans from that cell:
  numpy's per-call cost, not the arithmetic, is most of a scan;
- a few beams (`Boxes.cast_beams`, e.g. the paper's 10): the grid also splits directions into sectors,
  and each beam is slab-tested against the few boxes listed for its cell and sector.

The same boxes give the exact footprint test of the kinematic model (`Boxes.overlaps`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from f1tenth_mj.sim.base import SimConfig

WALL_GROUP = 1
OBSTACLE_GROUP = 4
RAY_HEIGHT = 0.1
"""Height of the beams above the floor (m)."""
SPARSE_BEAMS = 64
"""Scans of at most this many beams test each beam on its own (`Boxes.cast_beams`), larger ones side by side (`Boxes.cast`)."""

# Cell size (m) and direction sectors of the cell lists of sparse scans.
_SPARSE_CELL = 0.5
_SECTORS = 32
# Cell size (m) of the grid telling a single sparse scan whether its origin may lie inside a box: fine, so that
# only poses within a few centimetres of a wall take the numpy cast.
_INSIDE_CELL = 0.1

# Beams within this angle of a side's end count as meeting it (a beam through a corner meets both sides).
_ANGLE_EPS = 1e-9
# Outward normal angles of the sides -x, +x, -y, +y of a box in its coordinates.
_NORMAL_ANGLE = np.array([np.pi, 0.0, -np.pi / 2, np.pi / 2])
# A side's angular interval and its copy one turn earlier.
_COPIES = np.array([[0.0], [2 * np.pi]])


class _CellIndex:
    """A uniform grid that lists, per cell (and per direction sector), the boxes within `reach` of the cell.

    With sectors > 1, row cell * sectors + q lists only the boxes that a ray from a point of the cell, heading
    into sector q (directions [q, q + 1) 2 pi / sectors), could meet. Row r lists flat[start[r]:start[r] + count[r]];
    without sectors, `table` (rows, width) holds the same lists padded with the index one past the last box.
    """

    def __init__(self, boxes: np.ndarray, reach: float, cell_size: float, sectors: int = 1):
        """boxes: packed rows (M, 9) as in Boxes."""
        self.cell_size = float(cell_size)
        self.sectors = sectors
        radius = np.hypot(boxes[:, 6], boxes[:, 7])
        if len(boxes):
            lo = boxes[:, :2].min(axis=0) - radius.max() - reach
            hi = boxes[:, :2].max(axis=0) + radius.max() + reach
        else:
            lo, hi = np.zeros(2), np.full(2, cell_size)
        self.origin = lo
        self.shape = tuple(int(n) for n in np.maximum(np.ceil((hi - lo) / cell_size).astype(int), 1))
        self._last = np.array(self.shape) - 1
        # The same in plain floats for `cell`: numpy's scalars cost more than its whole arithmetic.
        self._origin_xy = tuple(float(v) for v in lo)
        self._last_xy = tuple(float(n - 1) for n in self.shape)
        rows, ids = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
        # Box by box over the block of cells its reach covers: far fewer pairs than all cells with all boxes.
        for i, box in enumerate(boxes):
            first = np.maximum(((box[:2] - radius[i] - reach - lo) // cell_size).astype(int), 0)
            last = np.minimum(((box[:2] + radius[i] + reach - lo) // cell_size).astype(int), self._last)
            ix, iy = np.meshgrid(np.arange(first[0], last[0] + 1), np.arange(first[1], last[1] + 1), indexing="ij")
            cells = (ix * self.shape[1] + iy).ravel()
            centers = lo + (np.stack([ix.ravel(), iy.ravel()], axis=1) + 0.5) * cell_size
            reached = _reachable(centers, box, reach, cell_size, sectors)
            cell, sector = np.nonzero(reached)
            rows.append(cells[cell] * sectors + sector)
            ids.append(np.full(len(cell), i))
        row, box_id = np.concatenate(rows), np.concatenate(ids)
        order = np.argsort(row, kind="stable")
        n_rows = self.shape[0] * self.shape[1] * sectors
        self.count = np.bincount(row, minlength=n_rows)
        self.start = np.cumsum(self.count) - self.count
        self.flat = box_id[order]
        self.flat_list = self.flat.tolist()
        self.table = None
        if sectors == 1:
            self.table = np.full((n_rows, max(int(self.count.max(initial=0)), 1)), len(boxes))
            sorted_rows = row[order]
            self.table[sorted_rows, np.arange(len(order)) - self.start[sorted_rows]] = self.flat

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Cell numbers (B,) of points (B, 2); points off the grid get a border cell (no box in reach)."""
        cells = np.clip((xy - self.origin) // self.cell_size, 0, self._last)
        return (cells[:, 0] * self.shape[1] + cells[:, 1]).astype(np.int64)

    def cell(self, x: float, y: float) -> int:
        """The cell number of one point (floats), as `cells`; NaN reads as cell 0, an infinity as an edge cell."""
        # Clamped before the floor, with 0.0 first, so that NaN reads 0 (max(0.0, nan) is 0.0).
        ix = math.floor(min(max(0.0, (x - self._origin_xy[0]) / self.cell_size), self._last_xy[0]))
        iy = math.floor(min(max(0.0, (y - self._origin_xy[1]) / self.cell_size), self._last_xy[1]))
        return ix * self.shape[1] + iy


_CORNERS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float64)


def _reachable(points: np.ndarray, box: np.ndarray, reach: float, cell_size: float, sectors: int) -> np.ndarray:
    """(P, sectors): whether a ray from within the cell of side cell_size centred at each point, heading into each
    sector, may meet the box (a packed row) within reach."""
    rel = points - box[:2]
    local = rel[:, :1] * box[2:4] + rel[:, 1:] * box[4:6]
    distance = np.linalg.norm(np.maximum(np.abs(local) - box[6:8], 0.0), axis=1)
    cell_radius = cell_size / np.sqrt(2.0)
    near = distance <= reach + cell_radius
    if sectors == 1:
        return near[:, None]
    # Directions from the cell to the box span those to the corners of box - cell (a Minkowski difference):
    # the 4 box corners less the 4 cell corners, relative to the bearing of the box's centre.
    half = box[6:8] * _CORNERS
    box_corners = half[:, :1] * box[[2, 4]] + half[:, 1:] * box[[3, 5]]
    offsets = (box_corners[:, None, :] - 0.5 * cell_size * _CORNERS[None]).reshape(16, 2)
    bearing = np.arctan2(-rel[:, 1], -rel[:, 0])
    vectors = offsets[None] - rel[:, None, :]
    spread = (np.arctan2(vectors[..., 1], vectors[..., 0]) - bearing[:, None] + np.pi) % (2 * np.pi) - np.pi
    lo, hi = spread.min(axis=1), spread.max(axis=1)
    # A box within a cell's radius of its centre may surround part of the cell: every direction.
    outside = distance > cell_radius
    center = bearing + np.where(outside, (lo + hi) / 2, 0.0)
    halfwidth = np.where(outside, (hi - lo) / 2, np.pi)
    width = 2 * np.pi / sectors
    middle = (np.arange(sectors) + 0.5) * width
    gap = np.abs((center[:, None] - middle[None, :] + np.pi) % (2 * np.pi) - np.pi)
    return near[:, None] & (gap <= halfwidth[:, None] + width / 2)


def _sides(packed: np.ndarray) -> np.ndarray:
    """(8, M, 4): the four sides (-x, +x, -y, +y) of each packed box: outward normal (nx, ny) and offset c of the
    side's line n . p = c, ends (x0, x1, y0, y1) in counter-clockwise order as seen from outside, inward normal angle."""
    cx, cy, cos, _, sin, _, half_x, half_y, yaw = packed.T[:, :, None]
    nx = np.concatenate([-cos, cos, sin, -sin], axis=1)
    ny = np.concatenate([-sin, sin, -cos, cos], axis=1)
    depth = np.concatenate([half_x, half_x, half_y, half_y], axis=1)
    length = np.concatenate([half_y, half_y, half_x, half_x], axis=1)
    # The side's middle, and its ends along the tangent (-ny, nx): the + end comes first seen from outside.
    mx, my = cx + depth * nx, cy + depth * ny
    return np.stack([nx, ny, nx * cx + ny * cy + depth, mx - length * ny, mx + length * ny, my + length * nx,
                     my - length * nx, yaw + _NORMAL_ANGLE + np.pi])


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
        self.moving_ids = ids[~fixed]
        # Consecutive ids (the obstacle slots of a scene) as a slice: every scan reads them, a view is cheaper.
        consecutive = len(self.moving_ids) and np.array_equal(np.diff(self.moving_ids), np.ones(len(self.moving_ids) - 1))
        self._moving_rows = (slice(int(self.moving_ids[0]), int(self.moving_ids[-1]) + 1) if consecutive
                             else self.moving_ids)
        self._moving_key = None
        self.version = 0
        self._listed = None  # (index, cell, version) of a single pose's last cast, and its pairs
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self.fixed = self._planar(data, ids[fixed])
        self.moving = self._planar(data, self.moving_ids)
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

    def index(self, reach: float, cell_size: float = 1.0, sectors: int = 1) -> _CellIndex:
        """A grid listing, per cell (and direction sector), the fixed boxes within reach; the casts add the moving ones."""
        return _CellIndex(self.fixed, reach, cell_size, sectors)

    def _pack(self) -> None:
        # Row len(fixed) stands for the padding of the cell tables (index.table): far away, it meets nothing.
        pad = np.array([[1e9, 1e9, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
        self.packed = np.concatenate([self.fixed, pad, self.moving])
        # The same rows as columns (9, M): gathering boxes for many pairs then reads each quantity contiguously.
        self._columns = np.ascontiguousarray(self.packed.T)
        self._sides = _sides(self.packed)
        self._moving_circles = [(cx, cy, math.hypot(hx, hy)) for cx, cy, hx, hy in self.moving[:, [0, 1, 6, 7]].tolist()]
        # Python floats for overlaps_one: each box's packed columns and its circumradius.
        self._rows = [(*row, math.hypot(row[6], row[7])) for row in self.packed[:, :8].tolist()]

    def refresh(self, data: mujoco.MjData) -> None:
        """Re-read the moving boxes from data, if they moved (then `version` counts one more)."""
        ids = self._moving_rows
        # Compared as bytes: a few times cheaper than numpy's comparisons of so small arrays.
        key = data.geom_xpos[ids].tobytes() + data.geom_xmat[ids].tobytes()
        if key == self._moving_key:
            return
        self.moving = self._planar(data, self.moving_ids)
        self._moving_key = key
        self.version += 1
        self._pack()

    def clear(self, index: _CellIndex, x: float, y: float, reach: float) -> bool:
        """Whether no box comes within reach of the point (x, y), reach at most the index's: a cheap test on floats."""
        if index.count[index.cell(x, y)]:
            return False
        return all(math.hypot(x - cx, y - cy) > reach + radius for cx, cy, radius in self._moving_circles)

    def cast(self, index: _CellIndex, poses: np.ndarray, beam_angles: np.ndarray, max_range: float) -> np.ndarray:
        """Distances (B, N) along evenly spaced beam_angles (relative to each yaw) from poses (B, 3); misses read max_range.

        index must reach max_range.

        A beam starting inside a box reads 0 (MuJoCo would report the way out).
        """
        n_cars, n_beams = len(poses), len(beam_angles)
        step = (beam_angles[-1] - beam_angles[0]) / (n_beams - 1) if n_beams > 1 else 2 * np.pi
        owner, sides = self._listed_sides(index, poses)
        single = n_cars == 1
        origins = poses if single else poses[owner]
        # Distance from each pair's origin to the lines of the box's four sides, positive outside: the sides that
        # face the origin (at most two of a box), and the boxes around it.
        dist = sides[0] * origins[:, :1] + sides[1] * origins[:, 1:2] - sides[2]
        ranges = np.full(n_cars * n_beams, max_range)
        pair = np.flatnonzero((dist > 0) & (dist < max_range))
        if len(pair):
            # A single pose's pairs are all car 0's: its origin and beam offsets are scalars.
            car = 0 if single else owner[pair >> 2]
            x, y, first = poses[0] if single else poses[car].T
            first = first + beam_angles[0]
            facing = sides.reshape(8, -1)[3:, pair]
            # Directions to the side's ends, counter-clockwise as seen from the origin, relative to the first beam.
            ends = np.arctan2(facing[2:4] - y, facing[:2] - x) - first
            width = np.mod(ends[1] - ends[0], 2 * np.pi)
            # A side's angle, relative to the first beam, may wrap past 2 pi: its copy one turn earlier is cast too.
            start = np.mod(ends[0], 2 * np.pi) - _COPIES
            k_lo = np.maximum(np.ceil((start - _ANGLE_EPS) / step), 0)
            k_hi = np.minimum(np.floor((start + width + _ANGLE_EPS) / step), n_beams - 1)
            counts = np.maximum(k_hi - k_lo + 1, 0).astype(np.int64).ravel()
            # The beam meets a side's line at d / cos(theta - inward) with theta = first + k step; the flat beam
            # index car N + k carries the car's offset, which `base` takes back out. Both copies of a side carry
            # its d and base, repeated for the beams they meet.
            per_side = np.empty((2, 2, len(pair)))
            per_side[0] = dist.ravel()[pair]
            per_side[1] = first - facing[4] - car * (n_beams * step)
            d, base = np.repeat(per_side.reshape(2, -1), counts, axis=1)
            first_beam = (k_lo + car * n_beams).astype(np.int64).ravel()
            beam = np.arange(len(d)) - np.repeat(np.cumsum(counts) - counts - first_beam, counts)
            np.minimum.at(ranges, beam, d / np.cos(base + beam * step))
        ranges = ranges.reshape(n_cars, n_beams)
        ranges[owner[dist.max(axis=1) < 0]] = 0.0
        return ranges

    def cast_beams(self, index: _CellIndex, poses: np.ndarray, beam_angles: np.ndarray, max_range: float) -> np.ndarray:
        """Distances (B, N) along beam_angles (relative to each yaw) from poses (B, 3); misses read max_range.

        Each beam is slab-tested against the boxes index lists for its cell and direction sector, and against
        the moving boxes: cheaper than `cast` for a few beams. index must reach max_range. A beam starting
        inside a box reads 0.
        """
        n_cars, n_beams = len(poses), len(beam_angles)
        theta = (poses[:, 2:3] + beam_angles).ravel()
        sector = np.minimum(np.mod(theta, 2 * np.pi) * (index.sectors / (2 * np.pi)), index.sectors - 1).astype(np.int64)
        row = np.repeat(index.cells(poses[:, :2]) * index.sectors, n_beams) + sector
        ray, columns, n_listed = self._pairs(index, row)
        cx, cy, c0, c1, s0, s1, hx, hy, _ = columns
        x, y = (np.repeat(poses[:, k], n_beams)[ray] for k in (0, 1))
        dx, dy = x - cx, y - cy
        cos, sin = np.cos(theta)[ray], np.sin(theta)[ray]
        with np.errstate(divide="ignore", invalid="ignore"):
            # Ray origin and inverse direction in each box's coordinates, and the slabs' entry and exit distances.
            ox, oy = dx * c0 + dy * s0, dx * c1 + dy * s1
            ix, iy = 1.0 / (cos * c0 + sin * s0), 1.0 / (cos * c1 + sin * s1)
            low_x, high_x = (-hx - ox) * ix, (hx - ox) * ix
            low_y, high_y = (-hy - oy) * iy, (hy - oy) * iy
        # fmin/fmax drop the NaN of a ray running exactly along a face (0 * inf): that slab then does not limit it.
        enter = np.fmax(np.fmin(low_x, high_x), np.fmin(low_y, high_y))
        leave = np.fmin(np.fmax(low_x, high_x), np.fmax(low_y, high_y))
        distance = np.where((enter <= leave) & (leave >= 0), np.maximum(enter, 0.0), max_range)
        ranges = np.full(len(row), max_range)
        # The listed pairs come in runs per ray: a reduction per run; the moving ones form a (rays, moving) block.
        if n_listed:
            first = np.flatnonzero(np.concatenate([[True], ray[1:n_listed] != ray[:n_listed - 1]]))
            listed = ray[first]
            ranges[listed] = np.minimum(np.minimum.reduceat(distance[:n_listed], first), max_range)
        if len(distance) > n_listed:
            ranges = np.minimum(ranges, distance[n_listed:].reshape(len(row), -1).min(axis=1))
        return ranges.reshape(n_cars, n_beams)

    def overlaps(self, index: _CellIndex, poses: np.ndarray, half: tuple[float, float]) -> np.ndarray:
        """Whether rectangles of half extents (along, across) centred at poses (B, 3) overlap any box (B,); touching is not overlapping.

        index must reach the rectangle's circumradius. Separating axis test on the four side directions.
        """
        car, columns, _ = self._pairs(index, index.cells(poses[:, :2]))
        cx, cy, c0, c1, s0, s1, hx, hy, _ = columns
        rx, ry = cx - poses[car, 0], cy - poses[car, 1]
        # Boxes beyond the sum of the circumradii cannot touch: often none is that close, and the test ends here.
        near = np.flatnonzero(rx * rx + ry * ry <= (math.hypot(*half) + np.hypot(hx, hy)) ** 2)
        overlapping = np.zeros(len(poses), dtype=bool)
        if not len(near):
            return overlapping
        car, rx, ry, c0, c1, s0, s1, hx, hy = (v[near] for v in (car, rx, ry, c0, c1, s0, s1, hx, hy))
        cos_c, sin_c = np.cos(poses[car, 2]), np.sin(poses[car, 2])
        in_car_x, in_car_y = np.abs(rx * cos_c + ry * sin_c), np.abs(ry * cos_c - rx * sin_c)
        in_box_x, in_box_y = np.abs(rx * c0 + ry * s0), np.abs(rx * c1 + ry * s1)
        # Cosine and sine of the box's yaw relative to the car's.
        c = np.abs(s1 * cos_c + s0 * sin_c)
        s = np.abs(s0 * cos_c - s1 * sin_c)
        a, b = half
        apart = (
            (in_car_x > a + hx * c + hy * s)
            | (in_car_y > b + hx * s + hy * c)
            | (in_box_x > hx + a * c + b * s)
            | (in_box_y > hy + a * s + b * c)
        )
        overlapping[car[~apart]] = True
        return overlapping

    def overlaps_one(self, index: _CellIndex, x: float, y: float, yaw: float, half: tuple[float, float]) -> bool:
        """`overlaps` of one rectangle at (x, y, yaw), on Python floats: the same test, without numpy's overhead on
        the handful of boxes near one car, which is most of a crash test's cost when the car runs beside a wall."""
        cell = index.cell(x, y)
        first = int(index.start[cell])
        listed = index.flat_list[first:first + int(index.count[cell])]
        a, b = half
        cos_c, sin_c = math.cos(yaw), math.sin(yaw)
        car_radius = math.hypot(a, b)
        for box in (*listed, *range(len(self.fixed) + 1, len(self.packed))):
            cx, cy, c0, c1, s0, s1, hx, hy, radius = self._rows[box]
            rx, ry = cx - x, cy - y
            if rx * rx + ry * ry > (car_radius + radius) ** 2:
                continue
            c = abs(s1 * cos_c + s0 * sin_c)
            s = abs(s0 * cos_c - s1 * sin_c)
            if not (abs(rx * cos_c + ry * sin_c) > a + hx * c + hy * s or abs(ry * cos_c - rx * sin_c) > b + hx * s + hy * c
                    or abs(rx * c0 + ry * s0) > hx + a * c + b * s or abs(rx * c1 + ry * s1) > hy + a * s + b * c):
                return True
        return False

    def _listed_sides(self, index: _CellIndex, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(owner (P,), sides (8, P, 4) as in `_sides`) of the pairs of poses (B, 3) with the boxes that index lists for
        their cells and the moving boxes. A single pose's are kept for the next cast from the same cell."""
        if len(poses) > 1:
            owner, box_id, _ = self._pair_ids(index, index.cells(poses[:, :2]))
            return owner, self._sides[:, box_id]
        key = (index, index.cell(*poses[0, :2].tolist()), self.version)
        if self._listed is None or self._listed[0] is not index or self._listed[1:3] != key[1:]:
            owner, box_id, _ = self._pair_ids(index, np.array([key[1]]))
            self._listed = (*key, owner, self._sides[:, box_id])
        return self._listed[3:]

    def _pairs(self, index: _CellIndex, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """(owner, box columns (9, P)) of the pairs of each row (R,) of index's cells with the boxes it lists (sorted by
        owner), then with every moving box; and the number of listed pairs.
        """
        owner, box_id, n_listed = self._pair_ids(index, rows)
        return owner, self._columns[:, box_id], n_listed

    def _pair_ids(self, index: _CellIndex, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """(owner, box row in packed) of the pairs of `_pairs`, and the number of listed pairs."""
        count = index.count[rows]
        if len(rows) == 1:
            # One row's boxes are a slice of the lists: far cheaper than the index arithmetic for many.
            first = index.start[rows[0]]
            box_id = index.flat[first:first + count[0]]
            owner = np.zeros(len(box_id), dtype=np.int64)
        else:
            owner = np.repeat(np.arange(len(rows)), count)
            box_id = index.flat[np.arange(len(owner)) - np.repeat(np.cumsum(count) - count - index.start[rows], count)]
        moving = np.arange(len(self.fixed) + 1, len(self.packed))
        if len(moving):
            owner = np.concatenate([owner, np.repeat(np.arange(len(rows)), len(moving))])
            box_id = np.concatenate([box_id, np.tile(moving, len(rows))])
        return owner, box_id, int(count.sum())


def _geom_name(model: mujoco.MjModel, geom: int) -> str:
    """A geom's name, or its number when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or f"#{geom}"


class RayCaster:
    """The range finder of SimConfig (beam count, field of view, range) against the walls and obstacles of a model.

    A scan of a few beams from one pose goes to MuJoCo's `mj_multiRay` (the same distances to rounding, a few
    times faster than numpy for so few rays), unless the pose lies within a box or near one, where MuJoCo would
    report the way out and the beam must read 0: there, and for many poses or beams, the numpy casts of Boxes
    (`mj_multiRay` tests every geom for every ray: 1080 beams take it about four times as long).
    """

    def __init__(self, model: mujoco.MjModel, config: SimConfig, height: float = RAY_HEIGHT):
        self.config = config
        self.beam_angles = config.beam_angles
        self.boxes = Boxes(model, height=height)
        self._model = model
        # A few beams are cast one by one against the boxes of their cell and direction; a dense fan side by side.
        self._sparse = config.num_beams <= SPARSE_BEAMS
        if self._sparse:
            self._index = self.boxes.index(config.max_range, cell_size=_SPARSE_CELL, sectors=_SECTORS)
            self._cast = self.boxes.cast_beams
            self._near = self.boxes.index(0.0, cell_size=_INSIDE_CELL)
            # MuJoCo's rays read the poses of an MjData: the caster keeps its own, its mocap bodies (obstacles)
            # following each scan's data when they move.
            self._data = mujoco.MjData(model)
            mujoco.mj_kinematics(model, self._data)
            self._version = -1
            self._origin = np.array([0.0, 0.0, height])
            self._directions = np.zeros((config.num_beams, 3))
            self._geoms = np.zeros(config.num_beams, dtype=np.int32)
            self._distances = np.zeros(config.num_beams)
            self._groups = np.zeros(6, dtype=np.uint8)
            self._groups[[WALL_GROUP, OBSTACLE_GROUP]] = 1
        else:
            self._index = self.boxes.index(config.max_range)
            self._cast = self.boxes.cast

    def scan(self, data: mujoco.MjData, pose) -> np.ndarray:
        """Ranges (num_beams,) from pose (x, y, yaw), with the obstacles where data has them."""
        return self.scan_batch(data, np.asarray(pose, dtype=np.float64)[None])[0]

    def scan_batch(self, data: mujoco.MjData, poses) -> np.ndarray:
        """Ranges (B, num_beams) from poses (B, 3) at once, against the same walls and obstacles."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must have shape (B, 3), got {poses.shape}")
        self.boxes.refresh(data)
        if self._sparse and self._version != self.boxes.version:
            # The boxes moved since MuJoCo's copy of them was posed (by this scan's data or an earlier refresh).
            self._data.qpos[:] = data.qpos
            self._data.mocap_pos[:] = data.mocap_pos
            self._data.mocap_quat[:] = data.mocap_quat
            mujoco.mj_kinematics(self._model, self._data)
            self._version = self.boxes.version
        if self._sparse and len(poses) == 1:
            x, y, yaw = (float(v) for v in poses[0])
            if self.boxes.clear(self._near, x, y, 0.0):
                return self._multi_ray(x, y, yaw)[None]
        return self._cast(self._index, poses, self.beam_angles, self.config.max_range)

    def _multi_ray(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Ranges (num_beams,) from (x, y, yaw) by mj_multiRay, the origin outside every box."""
        angles = yaw + self.beam_angles
        self._directions[:, 0] = np.cos(angles)
        self._directions[:, 1] = np.sin(angles)
        self._origin[:2] = x, y
        max_range = self.config.max_range
        mujoco.mj_multiRay(self._model, self._data, self._origin, self._directions.ravel(), self._groups, 1, -1,
                           self._geoms, self._distances, None, len(angles), max_range)
        return np.where((self._geoms < 0) | (self._distances > max_range), max_range, self._distances)
