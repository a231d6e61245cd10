"""Random square obstacles along a track: inside it, clear of the start, never blocking its whole width.

Each square's place along the line is drawn among those that can still hold one, and its lateral offset from
the offsets feasible there (intervals worked out from the widths and the squares already placed), so that a
narrow track's few passable positions are found at once; exact checks then confirm the square.
`check_capacity` says, before any episode, whether a track can hold the count asked for.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from f1tenth_mj.sim.laps import arc_step
from f1tenth_mj.vehicle import VehicleParams

_CAR = VehicleParams()
# How far (m) a square's centre may project from the arc length and offset it was drawn at.
_CONSISTENT = 0.05
# Spacing (m) of the arc lengths at which the feasible offsets are worked out.
_STEP = 0.1
# Fresh starts of a layout whose squares leave no room for the next one.
_RESTARTS = 20


def sample_obstacles(
    track,
    rng: np.random.Generator,
    count: int,
    size: float = 0.6,
    ahead: float = 3.0,
    behind: float = 1.0,
    min_gap: float = _CAR.width + 0.4,
    window: float = _CAR.length,
    margin: float = 0.05,
    max_tries: int = 200,
    start_s: float = 0.0,
) -> np.ndarray:
    """Squares (count, 3) as x, y, yaw of their centres, yaw along the center line's heading (sides along the track).

    Each square lies wholly inside the track widths (with `margin` to spare), no part of it within `ahead`
    metres ahead of the start (arc length `start_s`, default the start line) or `behind` metres behind it, and
    squares do not overlap. Among the
    squares less than `size + window` apart along the line, a gap of at least `min_gap` (default: the car's
    width and 0.4 m) stays free across the width, so the car can always pass. At most `max_tries` draws per
    square; raises ValueError when the track leaves no room (check_capacity says how many fit).
    """
    if count < 0:
        raise ValueError(f"count must be non-negative, got {count!r}")
    if not max_tries > 0:
        raise ValueError(f"max_tries must be positive, got {max_tries!r}")
    layout = _Layout.of(track, size, ahead, behind, min_gap, window, margin, float(start_s))
    for _ in range(_RESTARTS):
        placed = layout.draw(rng, count, max_tries)
        if len(placed) == count:
            return layout.poses(placed)
    raise ValueError(
        f"could not place obstacle {len(placed) + 1} of {count} (size {size} m, gap {min_gap} m) on track "
        f"{track.name!r} in {max_tries} tries: the track is too narrow or short for them"
    )


def obstacle_capacity(track, up_to: int, size: float = 0.6, ahead: float = 3.0, behind: float = 1.0,
                      min_gap: float = _CAR.width + 0.4, window: float = _CAR.length, margin: float = 0.05,
                      start_s: float = 0.0) -> int:
    """How many squares (at most `up_to`) the track holds under sample_obstacles' rules, packed along the line.

    Squares are placed from the start line on, each as soon as one fits and against the nearer wall.
    """
    layout = _Layout.of(track, size, ahead, behind, min_gap, window, margin, float(start_s))
    squares: list[tuple[float, float]] = []
    placed = layout.placed(squares)
    own_gaps = layout.own_gaps(placed)
    for i in range(len(layout.s)):
        if len(squares) >= up_to:
            break
        # The ends of the feasible intervals, a millimetre inside, nearest a wall first.
        ends = [end for lo, hi in layout.feasible(i, placed, own_gaps)
                for end in (lo + min(1e-3, (hi - lo) / 2), hi - min(1e-3, (hi - lo) / 2))]
        for offset in sorted(ends, key=abs, reverse=True):
            if layout.acceptable(squares, float(layout.s[i]), offset):
                squares.append((float(layout.s[i]), offset))
                placed = layout.placed(squares)
                own_gaps = layout.own_gaps(placed)
                break
    return len(squares)


def check_capacity(track, count: int, size: float = 0.6, **rules) -> None:
    """Raises ValueError naming the largest count that fits when the track cannot hold `count` squares of `size`.

    `rules` are sample_obstacles' other keywords (ahead, behind, min_gap, window, margin, start_s).
    """
    fits = obstacle_capacity(track, count, size, **rules)
    if fits < count:
        gap = rules.get("min_gap", _CAR.width + 0.4)
        raise ValueError(
            f"track {track.name!r} holds at most {fits} obstacles of {size} m that leave the car a {gap:.2f} m "
            f"gap, not {count}: ask for {fits} or fewer, smaller obstacles, or a wider track"
        )


@dataclasses.dataclass(frozen=True)
class _Layout:
    """The rules of a layout and, at arc lengths s every _STEP, the widths and the offsets a lone square may take."""

    track: object
    half: float
    ahead: float
    behind: float
    min_gap: float
    reach: float
    """Arc length (m) over which squares share a gap: size + window."""
    margin: float
    start_s: float
    s: np.ndarray
    widths: np.ndarray
    """(w_left, w_right) at each s, (N, 2)."""
    alone: list[list[tuple[float, float]]]
    """Feasible offset intervals at each s for a square with no other near it."""

    @classmethod
    @functools.lru_cache(maxsize=16)  # once per track and rules: every episode of a task draws from the same
    def of(cls, track, size, ahead, behind, min_gap, window, margin, start_s) -> _Layout:
        for name, value in (("size", size), ("min_gap", min_gap)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        half, length = size / 2, track.length
        n = max(int(np.ceil(length / _STEP)), 1)
        s = np.arange(n) * (length / n)
        widths = np.column_stack(track.width_at(s))
        # Inside the narrowest width under the square's length, on each side.
        w_left, w_right = (w.min(axis=1) for w in track.width_at(s[:, None] + np.linspace(-half, half, 7)))
        low, high = -w_right + half + margin, w_left - half - margin
        from_start = arc_step(start_s, s, length)
        clear = ~((-behind - half < from_start) & (from_start < ahead + half))
        # Alone, a square leaves min_gap on its left or on its right.
        left_gap, right_gap = widths[:, 0] - half - min_gap, -widths[:, 1] + half + min_gap
        alone = [_union([(lo, min(hi, lg)), (max(lo, rg), hi)]) if ok else []
                 for lo, hi, lg, rg, ok in zip(low, high, left_gap, right_gap, clear)]
        return cls(track, half, ahead, behind, min_gap, size + window, margin, start_s, s, widths, alone)

    def gap_keeping(self, offsets, w_left: float, w_right: float) -> list[tuple[float, float]]:
        """Offsets at which one more square leaves a gap of min_gap beside the squares at `offsets` across a width."""
        half, gap = self.half, self.min_gap
        keeping = []
        edges = [-w_right, *sorted(o for offset in offsets for o in (offset - half, offset + half)), w_left]
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a >= gap:
                # The new square leaves this stretch whole, or a piece of it at least min_gap wide.
                keeping += [(-np.inf, b - half - gap), (a + half + gap, np.inf)]
        return _union(keeping)

    def feasible(self, i: int, placed: np.ndarray, own_gaps) -> list[tuple[float, float]]:
        """Offset intervals where a square at s[i] keeps every rule, given the squares placed (K, 4) by `placed`
        and their `own_gaps`."""
        if not self.alone[i] or not len(placed):
            return self.alone[i]
        ds = np.abs(arc_step(float(self.s[i]), placed[:, 0], self.track.length))
        return self._feasible_apart(i, ds.tolist(), placed[:, 1].tolist(), own_gaps)

    def _feasible_apart(self, i: int, ds: list[float], offsets: list[float], own_gaps) -> list[tuple[float, float]]:
        """feasible(i) from the placed squares' distances along the line from s[i], their offsets and own_gaps, as
        Python floats: a layout has a handful of squares, and numpy's overhead on arrays that small is most of
        the cost of a draw."""
        intervals = self.alone[i]
        near = [j for j, d in enumerate(ds) if d < self.reach]
        if not intervals or not near:
            return intervals
        intervals = _intersect(intervals, self.gap_keeping([offsets[j] for j in near], *self.widths[i]))
        # The squares near s must keep their own gaps too.
        for j in near:
            intervals = _intersect(intervals, own_gaps[j])
        # Squares whose circumscribed circles would meet.
        apart = 2 * math.sqrt(2) * self.half
        for o_j, d in zip(offsets, ds):
            if d < apart:
                reach = math.sqrt(apart**2 - d**2)
                intervals = _intersect(intervals, [(-np.inf, o_j - reach), (o_j + reach, np.inf)])
        return intervals

    def own_gaps(self, placed: np.ndarray) -> list[list[tuple[float, float]]]:
        """For each square placed (K, 4), the offsets at its s at which one more square leaves the squares near it
        their gap (the same for every s the new square is tried at)."""
        length = self.track.length
        return [self.gap_keeping(placed[np.abs(arc_step(s_j, placed[:, 0], length)) < self.reach, 1], w_left, w_right)
                for s_j, _, w_left, w_right in placed]

    def placed(self, squares) -> np.ndarray:
        """Squares (s, offset) as rows (K, 4) of s, offset and the widths there, as `feasible` takes them."""
        squares = np.array(squares, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([squares, *self.track.width_at(squares[:, 0])])

    def draw(self, rng: np.random.Generator, count: int, max_tries: int) -> list[tuple[float, float]]:
        """Up to `count` squares (s, offset), each drawn uniformly over the feasible places; fewer when none is left."""
        squares: list[tuple[float, float]] = []
        step = self.track.length / len(self.s)
        options = list(self.alone)
        room = np.array([sum(hi - lo for lo, hi in option) for option in options])
        for _ in range(count):
            if squares:
                # A new square changes the offsets feasible within two reaches of it (its neighbours' gaps).
                placed = self.placed(squares)
                own_gaps, offsets = self.own_gaps(placed), placed[:, 1].tolist()
                near = np.abs(arc_step(squares[-1][0], self.s, self.track.length)) < 2 * self.reach
                changed = np.flatnonzero(near & (room > 0))
                apart = np.abs(arc_step(self.s[changed][:, None], placed[:, 0][None, :], self.track.length)).tolist()
                for i, ds in zip(changed, apart):
                    options[i] = self._feasible_apart(i, ds, offsets, own_gaps)
                    room[i] = sum(hi - lo for lo, hi in options[i])
            if not room.sum() > 0:
                return squares
            for _ in range(max_tries):
                i = int(rng.choice(len(room), p=room / room.sum()))
                offset = _uniform_in(rng, options[i])
                s = float(self.s[i] + rng.uniform(-0.5, 0.5) * step) % self.track.length
                if self.acceptable(squares, s, offset):
                    squares.append((s, offset))
                    break
            else:
                return squares
        return squares

    def acceptable(self, squares, s: float, offset: float) -> bool:
        """Whether a square at (s, offset) keeps every rule exactly, given the squares (s, offset) placed."""
        return _acceptable(self.track, squares, s, offset, self.half, self.ahead, self.behind, self.min_gap,
                           self.reach - 2 * self.half, self.margin, self.start_s)

    def poses(self, squares) -> np.ndarray:
        """(x, y, yaw) of the squares placed at (s, offset)."""
        if not squares:
            return np.zeros((0, 3))
        line = self.track.centerline
        s, offset = np.array(squares).T
        xy = line.point_at(s) + offset[:, None] * _normals_at(line, s)
        return np.column_stack([xy, line.heading_at(s)])


def _union(intervals) -> list[tuple[float, float]]:
    """Sorted disjoint intervals covering the given ones."""
    merged: list[tuple[float, float]] = []
    for lo, hi in sorted(intervals):
        if lo > hi:
            continue
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return merged


def _intersect(a, b) -> list[tuple[float, float]]:
    """The intersection of two sets of sorted disjoint intervals; empty pieces dropped."""
    return _union([(max(lo, lo2), min(hi, hi2)) for lo, hi in a for lo2, hi2 in b if max(lo, lo2) < min(hi, hi2)])


def _uniform_in(rng: np.random.Generator, intervals) -> float:
    """A number drawn uniformly from finite disjoint intervals."""
    lengths = np.array([hi - lo for lo, hi in intervals])
    k = int(rng.choice(len(lengths), p=lengths / lengths.sum()))
    return float(rng.uniform(*intervals[k]))


def _normals_at(line, s: np.ndarray) -> np.ndarray:
    """Left unit normals (M, 2) of the line at arc lengths s."""
    heading = line.heading_at(s)
    return np.stack([-np.sin(heading), np.cos(heading)], axis=-1)


def _acceptable(track, placed, s, offset, half, ahead, behind, min_gap, window, margin, start_s=0.0) -> bool:
    """Whether a square at (s, offset) keeps every rule, given the squares already placed."""
    length = track.length
    if -behind - half < arc_step(start_s, s, length) < ahead + half:
        return False
    line = track.centerline
    center = line.point_at(s) + offset * _normals_at(line, np.array([s]))[0]
    # Inside a corner tighter than the offset the normals cross: the point belongs to another part of the line.
    own = line.project(center)
    if abs(arc_step(s, own.s, length)) > _CONSISTENT or abs(own.offset - offset) > _CONSISTENT:
        return False
    heading = float(line.heading_at(s))
    # Corners and edge midpoints: a square this small against the track's curvature cannot bulge out between them.
    unit = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.float64)
    c, si = np.cos(heading), np.sin(heading)
    points = center + half * unit @ np.array([[c, si], [-si, c]])
    projection = line.project(points)
    w_left, w_right = track.width_at(projection.s)
    if np.any(projection.offset > w_left - margin) or np.any(projection.offset < -w_right + margin):
        return False
    others = np.array(placed).reshape(-1, 2)
    if len(others):
        xy = line.point_at(others[:, 0]) + others[:, 1:] * _normals_at(line, others[:, 0])
        # Disjoint circumscribed circles: squares that cannot overlap at any relative yaw.
        if np.any(np.linalg.norm(xy - center, axis=1) < 2 * np.sqrt(2) * half):
            return False
    squares = np.concatenate([others, [[s, offset]]])
    return all(_passable(track, squares, s_i, half, min_gap, half * 2 + window) for s_i in squares[:, 0])


def _passable(track, squares: np.ndarray, s: float, half: float, min_gap: float, window: float) -> bool:
    """Whether the squares within `window` along the line of arc length s leave a lateral gap of min_gap at s."""
    near = np.abs(arc_step(s, squares[:, 0], track.length)) < window
    w_left, w_right = track.width_at(s)
    # Equal squares: sorted by offset, each one's gap to the next is a free stretch (or negative, none).
    offsets = np.sort(squares[near, 1])
    gaps = np.concatenate([offsets - half, [w_left]]) - np.concatenate([[-w_right], offsets + half])
    return bool(np.max(gaps) >= min_gap)


def sample_waypoint_obstacles(
    waypoints: np.ndarray,
    rng: np.random.Generator,
    size: float = 0.55,
    draws: int = 8,
    skip: int = 5,
    spacing: int = 4,
    first: int = 0,
    grid=None,
) -> np.ndarray:
    """The paper code's obstacles: axis-aligned squares (K, 3) (x, y, yaw = 0 of their centres) on a path.

    `draws` waypoint indices are drawn uniformly from [skip, N - skip) of the N waypoints (N, 2), counted from
    waypoint `first` (the one at the start), and sorted; an index within `spacing` of the one before it in that
    order is dropped (1 to 6 of 8 remain on the authors' 38-waypoint Porto path, 2.7 on average). Each square's
    lower-left corner is at its waypoint, snapped to the corner of the grid cell (a MapSpec) that holds it when
    a grid is given: the obstacles sit on the path itself, and may block it.
    """
    waypoints = np.asarray(waypoints, dtype=np.float64)
    n = len(waypoints)
    if waypoints.ndim != 2 or waypoints.shape[1] != 2 or n <= 2 * skip:
        raise ValueError(f"waypoints must be (N, 2) with N > 2 skip = {2 * skip}, got shape {waypoints.shape}")
    for name, value in (("size", size), ("draws", draws), ("spacing", spacing)):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    indices = np.sort(rng.integers(skip, n - skip, draws))
    kept = indices[np.diff(indices, prepend=indices[0] - spacing - 1) > spacing]
    corners = waypoints[(kept + first) % n]
    if grid is not None:
        rows, cols = grid.world_to_pixel(corners)
        # The corner of the cell, not its centre: back from pixel_to_world's centres by half a cell.
        corners = grid.pixel_to_world(rows, cols) - grid.resolution / 2
    return np.column_stack([corners + size / 2, np.zeros(len(corners))])
