"""A closed curve resampled evenly, and the one projection of points onto it that everything uses."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import ndimage
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

# Nearest vertices whose two adjacent segments are searched for the nearest segment; more than one so that
# a point about equally far from two stretches of the line still finds the nearer one.
_CANDIDATES = 4
# Largest distance (m) from the line at which the single-point descent can vouch for its answer.
_SAFE_MAX = 3.0
# Most segments the single-point descent walks before handing over to the tree search.
_MAX_WALK = 32
# Most cells of the seed grid of the single-point descent, its smallest cell side and its margin (m).
_GRID_CELLS = 250_000
_GRID_MIN_CELL = 0.2
_GRID_MARGIN = 2.0
# Spline samples per output vertex when measuring the arc length of the fitted curve.
_FINE = 8


class Projection(NamedTuple):
    """Where points fall on a line: arc length, signed lateral offset (left positive), line heading."""

    s: float | np.ndarray
    offset: float | np.ndarray
    heading: float | np.ndarray


def _wrap_angle(angle):
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _closed_points(xy) -> np.ndarray:
    """Validated (M, 2) points of a closed curve without a repeated end point or repeated vertices."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"a closed line needs points of shape (M, 2), got {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("a closed line needs finite points, got NaN or infinity")
    step = np.linalg.norm(np.diff(xy, axis=0, append=xy[:1]), axis=1)
    xy = xy[step > 1e-12]
    if len(xy) < 4:
        raise ValueError(f"a closed line needs at least 4 distinct points, got {len(xy)}")
    return xy


class ClosedLine:
    """A closed curve (no repeated end point) fitted with a periodic cubic spline and resampled evenly.

    `spacing` is the vertex spacing in metres (None keeps the number of input points); `smoothing` is the
    standard deviation in metres of a Gaussian applied along the curve before fitting (0 interpolates).
    """

    def __init__(self, xy, spacing: float | None = None, smoothing: float = 0.0):
        xy = _closed_points(xy)
        if spacing is not None and not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be a positive number of metres, got {spacing!r}")
        if not (np.isfinite(smoothing) and smoothing >= 0):
            raise ValueError(f"smoothing must be a non-negative number of metres, got {smoothing!r}")
        count = len(xy)
        if smoothing > 0:
            xy = _smooth(xy, smoothing)
        spline = _periodic_spline(xy)
        total = spline.x[-1]
        fine_u = np.linspace(0.0, total, _FINE * max(count, len(xy)) + 1)
        fine = spline(fine_u)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
        if spacing is not None:
            count = max(int(round(arc[-1] / spacing)), 4)
        u = np.interp(np.linspace(0.0, arc[-1], count, endpoint=False), arc, fine_u)
        d1, d2 = spline(u, 1), spline(u, 2)

        self.xy: np.ndarray = spline(u)
        """Vertices (N, 2), evenly spaced, s = 0 at the first."""
        self.heading: np.ndarray = np.arctan2(d1[:, 1], d1[:, 0])
        """Direction of travel (N,) at the vertices, radians counter-clockwise from +x."""
        speed = np.linalg.norm(d1, axis=1)
        self.curvature: np.ndarray = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
        """Signed curvature (N,) in 1/m, positive where the line turns left."""
        self.normals: np.ndarray = np.stack([-np.sin(self.heading), np.cos(self.heading)], axis=1)
        """Unit normals (N, 2), pointing left of the direction of travel."""
        self._segments = np.roll(self.xy, -1, axis=0) - self.xy
        self._segment_lengths = np.linalg.norm(self._segments, axis=1)
        self._segment_sq = self._segment_lengths**2
        self._heading_steps = _wrap_angle(np.roll(self.heading, -1) - self.heading)
        self.s: np.ndarray = np.concatenate([[0.0], np.cumsum(self._segment_lengths[:-1])])
        """Arc length (N,) of the vertices along the polyline through them."""
        self.length: float = float(self._segment_lengths.sum())
        """Length of the closed polyline (m)."""
        self._tree = cKDTree(self.xy)
        self._k = min(_CANDIDATES, len(self.xy))
        self._local: _LocalSearch | None = None  # built on the first single-point projection
        self._last_point: tuple[float, float] | None = None
        self._last_projection: Projection | None = None

    def __len__(self) -> int:
        """Number of vertices."""
        return len(self.xy)

    def __repr__(self) -> str:
        return f"ClosedLine(vertices={len(self)}, length={self.length:.3f} m)"

    def project(self, points) -> Projection:
        """Arc length, signed offset (left positive) and line heading of one point (2,) or a batch (M, 2)."""
        points = np.asarray(points, dtype=np.float64)
        if points.shape == (2,):
            return self._project_one(float(points[0]), float(points[1]))
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f"project needs a point (2,) or points (M, 2), got shape {points.shape}")
        n = len(self.xy)
        _, nearest = self._tree.query(points, k=self._k)
        nearest = nearest.reshape(len(points), -1)
        segments = np.concatenate([nearest, (nearest - 1) % n], axis=1)
        start = self.xy[segments]
        direction = self._segments[segments]
        rel = points[:, None, :] - start
        t = np.clip(np.einsum("mkj,mkj->mk", rel, direction) / self._segment_sq[segments], 0.0, 1.0)
        gap = rel - t[..., None] * direction
        best = np.argmin(np.einsum("mkj,mkj->mk", gap, gap), axis=1)
        rows = np.arange(len(points))
        segment, t, gap = segments[rows, best], t[rows, best], gap[rows, best]
        direction = direction[rows, best]
        side = np.sign(direction[:, 0] * gap[:, 1] - direction[:, 1] * gap[:, 0])
        s = (self.s[segment] + t * self._segment_lengths[segment]) % self.length
        heading = _wrap_angle(self.heading[segment] + t * self._heading_steps[segment])
        return Projection(s, side * np.linalg.norm(gap, axis=1), heading)

    def _project_one(self, x: float, y: float) -> Projection:
        """The single-point projection (see _LocalSearch). The last point's is kept: a task's planner, reward and
        next step's progress each project the same pose onto the same line."""
        if (x, y) != self._last_point:
            if self._local is None:
                self._local = _LocalSearch(self)
            self._last_point, self._last_projection = (x, y), self._local.project(x, y)
        return self._last_projection

    def _locate(self, s):
        """Segment index and fraction along it for arc lengths s (wrapped modulo the length)."""
        s = np.asarray(s, dtype=np.float64) % self.length
        segment = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 1)
        return segment, (s - self.s[segment]) / self._segment_lengths[segment]

    def point_at(self, s) -> np.ndarray:
        """Points (..., 2) on the line at arc lengths s (wrapped modulo the length)."""
        segment, t = self._locate(s)
        return self.xy[segment] + t[..., None] * self._segments[segment]

    def heading_at(self, s):
        """Line heading at arc lengths s (wrapped modulo the length), interpolated between vertices."""
        segment, t = self._locate(s)
        return _wrap_angle(self.heading[segment] + t * self._heading_steps[segment])


class PeriodicTable:
    """Values at arc lengths s of a closed line, interpolated: np.interp(at, s, values, period=length) to the
    last bit, with the periodic extension np.interp sorts and copies on every call made once (it is read
    several times per control decision)."""

    def __init__(self, s, values, length: float):
        xp = np.asarray(s, dtype=np.float64) % length
        order = np.argsort(xp)
        xp, fp = xp[order], np.asarray(values, dtype=np.float64)[order]
        self.length = abs(length)
        self.xp = np.concatenate((xp[-1:] - self.length, xp, xp[0:1] + self.length))
        self.fp = np.concatenate((fp[-1:], fp, fp[0:1]))

    def __call__(self, at):
        """The values interpolated at arc lengths `at` (wrapped modulo the length)."""
        return np.interp(np.asarray(at, dtype=np.float64) % self.length, self.xp, self.fp)


def _smooth(xy: np.ndarray, smoothing: float) -> np.ndarray:
    """The closed polyline resampled finely and evenly, then blurred along its arc length."""
    closed = np.vstack([xy, xy[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    step = min(smoothing / 4.0, np.median(np.diff(arc)))
    count = max(int(np.ceil(arc[-1] / step)), 8)
    even = np.linspace(0.0, arc[-1], count, endpoint=False)
    resampled = np.stack([np.interp(even, arc, closed[:, k]) for k in range(2)], axis=1)
    return ndimage.gaussian_filter1d(resampled, smoothing / (arc[-1] / count), axis=0, mode="wrap")


def _periodic_spline(xy: np.ndarray) -> CubicSpline:
    """A periodic cubic spline through the closed polyline, parametrised by chord length."""
    closed = np.vstack([xy, xy[:1]])
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    return CubicSpline(u, closed, bc_type="periodic")


class _LocalSearch:
    """The single-point projection in plain floats, where numpy's per-call overhead would dominate.

    A descent starts at a vertex near the point's cell of a coarse grid and walks along the line while
    the distance falls. Its answer is certain when the point is nearer than the segment's safe radius on
    the point's side: the radius of the largest ball tangent to the line there that holds no other part
    of it. Otherwise it falls back, like the batch projection, on the segments around the tree's nearest
    vertices.
    """

    def __init__(self, line: ClosedLine):
        self.length = line.length
        self.xy = line.xy.tolist()
        self.segments = line._segments.tolist()
        self.segment_sq = line._segment_sq.tolist()
        self.segment_lengths = line._segment_lengths.tolist()
        self.s = line.s.tolist()
        self.heading = line.heading.tolist()
        self.heading_steps = line._heading_steps.tolist()
        self.safe_left_sq, self.safe_right_sq = (radii.tolist() for radii in _safe_radii(line))
        self.grid = _SeedGrid(line)
        self.tree, self.k = line._tree, line._k

    def project(self, x: float, y: float) -> Projection:
        """The projection of (x, y): the descent where it is certain, else the tree's nearest vertices."""
        found = self.descend(x, y)
        if found is None:
            n = len(self.xy)
            nearest = self.tree.query((x, y), k=self.k)[1].tolist()
            candidates = ((self.gap(i, x, y), i) for v in nearest for i in (v, (v - 1) % n))
            found = min(candidates, key=lambda candidate: candidate[0][0])
        (dist2, t, cross), i = found
        s = (self.s[i] + t * self.segment_lengths[i]) % self.length
        heading = (self.heading[i] + t * self.heading_steps[i] + math.pi) % (2.0 * math.pi) - math.pi
        return Projection(s, math.copysign(math.sqrt(dist2), cross) if cross else 0.0, heading)

    def descend(self, x: float, y: float):
        """((squared distance, fraction, cross product), segment) of the nearest segment, or None."""
        i = self.grid.seed(x, y)
        if i < 0:
            return None
        n = len(self.xy)
        best = self.gap(i, x, y)
        for direction in (1, -1):
            moved = False
            for _ in range(_MAX_WALK):
                j = (i + direction) % n
                candidate = self.gap(j, x, y)
                if candidate[0] >= best[0]:
                    break
                i, best, moved = j, candidate, True
            else:
                return None
            if moved:
                break
        if best[0] >= (self.safe_left_sq[i] if best[2] > 0 else self.safe_right_sq[i]):
            return None
        return best, i

    def gap(self, i: int, x: float, y: float) -> tuple[float, float, float]:
        """(squared distance, fraction along, cross product) from segment i to the point (x, y)."""
        ax, ay = self.xy[i]
        dx, dy = self.segments[i]
        rx, ry = x - ax, y - ay
        t = min(max((rx * dx + ry * dy) / self.segment_sq[i], 0.0), 1.0)
        gx, gy = rx - t * dx, ry - t * dy
        return gx * gx + gy * gy, t, dx * gy - dy * gx


def _safe_radii(line: ClosedLine) -> tuple[np.ndarray, np.ndarray]:
    """Squared safe radii (see _LocalSearch) of the segments, left and right; negative where none.

    The ball tangent to the line at vertex i, of radius r on the side of unit normal n, holds vertex j
    exactly when |v_j - v_i|^2 < 2 r (v_j - v_i).n: the largest empty one has the smallest such ratio.
    The neighbours bring in the radius of curvature, the rest of the line the gaps to other stretches.
    """
    pairs = line._tree.query_pairs(2.0 * _SAFE_MAX, output_type="ndarray")
    i, j = np.concatenate([pairs, pairs[:, ::-1]]).T
    delta = line.xy[j] - line.xy[i]
    chord_sq = np.einsum("pj,pj->p", delta, delta)
    rise = np.einsum("pj,pj->p", delta, line.normals[i])
    # The margin covers the foot point lying up to a segment away from the vertex.
    margin = 1.5 * line._segment_lengths.max()
    radii = []
    for side in (1.0, -1.0):
        towards = side * rise > 0
        radius = np.full(len(line.xy), _SAFE_MAX)
        np.minimum.at(radius, i[towards], chord_sq[towards] / (2.0 * side * rise[towards]))
        radius = np.minimum(radius, np.roll(radius, -1)) - margin
        radii.append(np.where(radius > 0, radius**2, -1.0))
    return radii[0], radii[1]


class _SeedGrid:
    """A regular grid over the line's bounding box holding, per cell, a vertex near its centre."""

    def __init__(self, line: ClosedLine):
        low = line.xy.min(axis=0) - _GRID_MARGIN
        extent = line.xy.max(axis=0) + _GRID_MARGIN - low
        self.cell = max(_GRID_MIN_CELL, float(np.sqrt(np.prod(extent) / _GRID_CELLS)))
        self.shape = tuple(int(v) for v in np.ceil(extent / self.cell))
        self.x0, self.y0 = (float(v) for v in low)
        # The feature transform gives every cell the nearest cell holding a vertex: near enough for a seed.
        cells = tuple(((line.xy - low) // self.cell).astype(np.int64).T)
        owner = np.full(self.shape, -1, dtype=np.int64)
        owner[cells] = np.arange(len(line.xy))
        nearest = ndimage.distance_transform_edt(owner < 0, return_distances=False, return_indices=True)
        self.nearest = owner[tuple(nearest)]

    def seed(self, x: float, y: float) -> int:
        """A vertex near the cell holding (x, y), or -1 off the grid."""
        i, j = int((x - self.x0) // self.cell), int((y - self.y0) // self.cell)
        if 0 <= i < self.shape[0] and 0 <= j < self.shape[1]:
            return int(self.nearest[i, j])
        return -1
