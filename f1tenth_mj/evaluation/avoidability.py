"""Whether the range finder sees obstacles in time: an upper bound on any agent's completion with obstacles.

Each episode's layout is the task's own (its sampler, preset and seed), and each square is judged alone:

- *sight*: how far ahead along the racing line the range finder, carried along the line, first reads the square
  (one beam shorter than the same scan without it);
- *need*: the sideways shift of the car off the racing line that clears the square through a side wide enough
  for the car, and the travel the car needs for that shift from straight driving at the line's planned speed,
  steering at its limits through the kinematic model's steering loop, its leading corner counted; `_grip`
  figures also keep the turn within the tyres' grip (the MuJoCo car's limit, which the kinematic model lacks).

A square is avoidable when the travel fits between the first sight and the square's near face; a layout when all
of its squares are. The share of avoidable layouts bounds the completion of every policy that steers around the
squares with this sensor at the racing line's speed (the testbed's speed rule). Everything left out makes the
bound looser: the 0.1 s between decisions, the line's curvature, the way back to the line, the rear corner
swinging in, and squares met one after another.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import tasks
from f1tenth_mj.sim.kinematic import BatchedKinematic, kinematic_step
from f1tenth_mj.sim.laps import arc_step
from f1tenth_mj.vehicle import VehicleParams

SPACING = 0.05
"""Distance (m) between the poses along the racing line at which the range finder is read."""
WINDOW = 6.0
"""How far (m) before a square its sight is looked for (beyond the 4 m range)."""
SEEN = 0.02
"""A reading this much (m) shorter than the scan without the square sees it."""


def swerve_travel(params: VehicleParams, control_dt: float, speed: float, shift: float, grip: bool = False) -> float:
    """Forward travel (m) of the car's leading corner until it has moved `shift` sideways, from straight driving
    at `speed` with the steering reference at its limit (inf if the car never gets there within 10 m); with
    `grip`, at the steering whose turn asks the tyres for no more than params.max_lateral_accel (the kinematic
    model itself turns as tightly at any speed)."""
    if shift <= 0:
        return 0.0
    steering = params.max_steering
    if grip and speed > 0:
        steering = min(steering, math.atan(params.max_lateral_accel * params.wheelbase / speed**2))
    state = (0.0, 0.0, 0.0, float(speed), 0.0)
    half_length, half_width = params.length / 2, params.width / 2
    while True:
        state = tuple(float(v) for v in kinematic_step(*state, speed, steering, params, control_dt))
        x, y, yaw = state[:3]
        # The corner on the inside of the swerve, nearest the square it passes.
        forward = x + half_length * math.cos(yaw) + half_width * math.sin(yaw) - half_length
        sideways = y + half_length * math.sin(yaw) - half_width * math.cos(yaw) + half_width
        if sideways >= shift:
            return forward
        if forward > 10.0 or abs(yaw) > math.pi / 2:
            return math.inf


def _across(track, square: np.ndarray) -> tuple[float, float, float]:
    """(the square's offset (m) from the center line, left positive; the track's left and right widths there)."""
    centre = track.centerline.project(square[:2])
    w_left, w_right = (float(w) for w in track.width_at(float(centre.s)))
    return float(centre.offset), w_left, w_right


def clearing_shift(course, square: np.ndarray, size: float, car_width: float) -> float:
    """The least sideways shift (m) off the racing line that takes the car past the square (x, y, yaw) through a
    side wide enough for it, inf when neither side is."""
    track, line = course.track, course.mincurve.line
    offset, w_left, w_right = _across(track, square)
    # The racing line's offset from the center line beside the square.
    line_point = line.point_at(float(line.project(square[:2]).s))
    racing = float(track.centerline.project(np.asarray(line_point)).offset)
    half = size / 2 + car_width / 2
    shifts = []
    if offset + size / 2 + car_width <= w_left:
        shifts.append(max(0.0, offset + half - racing))
    if offset - size / 2 - car_width >= -w_right:
        shifts.append(max(0.0, racing - (offset - half)))
    return min(shifts, default=math.inf)


class Sight:
    """The range finder of a task's simulator carried along its racing line (a batch of kinematic cars)."""

    def __init__(self, course, params: VehicleParams, config):
        self.course = course
        self.offsets = np.arange(WINDOW, 0.0, -SPACING)  # distance ahead of the square's arc length, far first
        self.cars = BatchedKinematic(course.track, len(self.offsets), params, config)

    def distance(self, square: np.ndarray, behind: float) -> tuple[float, float]:
        """(sight distance (m) from the car's centre to the square's arc length on the racing line, the line's
        speed there); 0 when the square is first seen within `behind` of it."""
        raceline = self.course.mincurve
        line = raceline.line
        s = (float(line.project(square[:2]).s) - self.offsets) % line.length
        poses = np.column_stack([line.point_at(s), line.heading_at(s)])
        free = self.cars.reset(poses).ranges
        seen = np.flatnonzero((self.cars.reset(poses, square[None, :]).ranges < free - SEEN).any(axis=1))
        if not len(seen) or self.offsets[seen[0]] <= behind:
            return 0.0, float(raceline.speed_at(s[-1]))
        return float(self.offsets[seen[0]]), float(raceline.speed_at(s[seen[0]]))


def avoidability(task: str = "cth_mincurve", track: str = "oval_small", preset: str = "testbed", episodes: int = 200,
                 seed: int = 0, num_beams: int | None = None) -> dict[str, Any]:
    """The share of the task's obstacle layouts (and of squares) that the range finder sees in time (module doc)."""
    options = {} if num_beams is None else {"num_beams": num_beams}
    env = tasks.load(task, track=track, simulator="kinematic", obstacles=True, seed=seed, preset=preset, **options)
    sim, course = env.physics.sim, env.task.course
    params, config = sim.params, sim.config
    sight = Sight(course, params, config)
    size = config.obstacle_size
    behind = size / 2 + params.length / 2  # the car's front touches the square's near face
    # Per square: whether it is avoidable by the kinematic model's steering and within the tyres' grip.
    layouts, squares, needless = [], [], 0
    for _ in range(episodes):
        env.reset()
        judged = []
        for square in np.asarray(env.task.obstacle_positions):
            shift = clearing_shift(course, square, size, params.width)
            if shift == 0.0:
                needless += 1
                judged.append((True, True))
                continue
            distance, speed = sight.distance(square, behind)
            room = distance - behind if distance > 0 else -math.inf
            judged.append(tuple(swerve_travel(params, config.control_dt, speed, shift, grip) <= room for grip in (False, True)))
        squares += judged
        layouts.append(np.all(np.array(judged, dtype=bool).reshape(-1, 2), axis=0))
    share = lambda flags: round(100.0 * float(np.mean(flags)), 1) if len(flags) else None  # noqa: E731
    return {
        "task": task,
        "track": str(track),
        "preset": preset,
        "num_beams": config.num_beams,
        "episodes": episodes,
        "seed": seed,
        "avoidable_layouts": share([fine for fine, _ in layouts]),
        "avoidable_layouts_grip": share([fine for _, fine in layouts]),
        "avoidable_squares": share([fine for fine, _ in squares]),
        "avoidable_squares_grip": share([fine for _, fine in squares]),
        "squares": len(squares),
        "squares_off_the_line": round(100.0 * needless / len(squares), 1) if squares else None,
    }


CRASH_CAUSES = ("completed", "square_on_line", "square_off_line", "wall", "timeout", "physics_failure")
"""How crash_causes sorts episodes: a lap, a crash into a square the racing line runs through (one to swerve
round), into a square the line clears, into a wall, a timeout, a physics failure."""


def side_gaps(course, square: np.ndarray, size: float, point: np.ndarray) -> tuple[float, float]:
    """(free width (m) between the square and the track's edge on the side of `point`, the same on its other
    side), measured across the center line at the square."""
    track = course.track
    offset, w_left, w_right = _across(track, square)
    left, right = w_left - (offset + size / 2), w_right + (offset - size / 2)
    on_left = float(track.centerline.project(np.asarray(point, float)[:2]).offset) > offset
    return (left, right) if on_left else (right, left)


ALONGSIDE = (-0.5, 1.5)
"""Where (m along the center line, ahead of the car's centre) a square's centre lies when the car is passing it:
from the car's nose reaching its near face to its tail leaving it."""


def square_alongside(line, point, squares, window: tuple[float, float] = ALONGSIDE) -> int | None:
    """The index of the square (rows x, y, ...) whose centre lies within `window` (m along the closed `line`, ahead
    of `point`'s arc length, across the start too) nearest `point` along it; None when none does."""
    if len(squares) == 0:
        return None
    squares = np.asarray(squares)
    ahead = arc_step(float(line.project(np.asarray(point, float)[:2]).s), np.asarray(line.project(squares[:, :2]).s),
                     line.length)
    inside = np.flatnonzero((ahead >= window[0]) & (ahead <= window[1]))
    return int(inside[np.argmin(np.abs(ahead[inside]))]) if len(inside) else None


def crash_causes(evaluator, laps: int) -> dict[str, int]:
    """How the episodes 0..laps-1 of a benchmark evaluation with obstacles (`benchmark.Evaluator`) end
    (CRASH_CAUSES); `square_narrower_side`: of the crashes into squares, those where the car was passing the
    square on its side with less room (the wrong side to choose); `wall_passing_square`: of the crashes into walls,
    those while passing a square (`square_alongside`), and `wall_narrower_side` of them on its narrower side;
    `square_out_of_view`: of the crashes into squares, those where the square's centre lay outside the range
    finder's field of view at the crash (beside or behind its origin, the car's pose: a square it could only
    have remembered). A crash is the nearest square's when the car's centre is within the square's half diagonal
    and the car's half length of it, else the wall's."""
    task, course = evaluator.env.task, evaluator.course
    config, params = evaluator.config, evaluator.params
    size = config.obstacle_size
    reach = size / math.sqrt(2) + params.length / 2
    counts = dict.fromkeys((*CRASH_CAUSES, "square_narrower_side", "square_out_of_view", "wall_passing_square",
                            "wall_narrower_side"), 0)
    for index in range(laps):
        episode = evaluator.episode(index)
        cause = episode.outcome
        if cause == "crashed":
            squares = np.asarray(task.obstacle_positions).reshape(-1, 3)
            car = np.array([episode.x, episode.y])
            distances = np.hypot(squares[:, 0] - episode.x, squares[:, 1] - episode.y)
            near = int(np.argmin(distances)) if len(squares) else None
            if near is None or distances[near] > reach:
                cause = "wall"
                near = square_alongside(course.track.centerline, car, squares)
                counts["wall_passing_square"] += int(near is not None)
            else:
                on_line = clearing_shift(course, squares[near], size, params.width) > 0
                cause = "square_on_line" if on_line else "square_off_line"
                x, y, yaw = evaluator.env.physics.state.pose[:3]
                bearing = math.atan2(squares[near, 1] - y, squares[near, 0] - x) - yaw
                counts["square_out_of_view"] += int(abs(math.remainder(bearing, 2 * math.pi)) > config.fov / 2)
            if near is not None:
                mine, other = side_gaps(course, squares[near], size, car)
                counts["square_narrower_side" if cause != "wall" else "wall_narrower_side"] += int(mine < other)
        counts[cause] += 1
    return counts
