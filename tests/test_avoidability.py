"""The sight test of obstacles: what the range finder sees ahead, what a swerve needs, which side clears a square."""

import dataclasses
import math

import numpy as np
import pytest

from f1tenth_mj.envs import load_course
from f1tenth_mj.evaluation import benchmark
from f1tenth_mj.evaluation.agreement import oracle_agreement
from f1tenth_mj.evaluation.avoidability import (CRASH_CAUSES, Sight, clearing_shift, crash_causes, side_gaps,
                                                square_alongside, swerve_travel)
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.vehicle import VehicleParams

CAR = VehicleParams()


def _square_on_line(course, s):
    line = course.mincurve.line
    x, y = line.point_at(s)
    return np.array([x, y, float(line.heading_at(s))])


def test_a_swerve_needs_more_room_when_faster_wider_or_steered_slowly():
    travel = lambda speed, shift, params=CAR: swerve_travel(params, 0.01, speed, shift)  # noqa: E731
    assert travel(5.0, 0.0) == 0.0
    assert 0 < travel(3.0, 0.4) < travel(7.0, 0.4)
    assert travel(5.0, 0.2) < travel(5.0, 0.6)
    assert travel(5.0, 0.4, dataclasses.replace(CAR, max_steering_rate=0.05)) > 4 * travel(5.0, 0.4)
    assert travel(5.0, 0.4, dataclasses.replace(CAR, max_steering=1e-4)) == math.inf
    # Within the tyres' grip, a fast swerve needs several times the kinematic model's room.
    assert swerve_travel(CAR, 0.01, 7.0, 0.4, grip=True) > 2 * travel(7.0, 0.4)


def test_one_beam_straight_ahead_sees_a_square_on_the_line_within_its_range_and_more_beams_no_later():
    course = load_course("oval_small")
    s = 0.5 * course.mincurve.line.length
    square = _square_on_line(course, s)
    single = Sight(course, CAR, SimConfig(num_beams=1)).distance(square, behind=0.6)[0]
    assert 0.6 < single <= 4.0 + 0.3 + 0.05  # the beam reaches the near face from at most its range
    assert Sight(course, CAR, SimConfig()).distance(square, behind=0.6)[0] >= single - 0.05


def test_a_square_on_the_line_needs_a_shift_of_about_its_half_side_and_the_car_half_width():
    course = load_course("oval_small")
    s = 0.5 * course.mincurve.line.length
    square = _square_on_line(course, s)
    assert clearing_shift(course, square, 0.6, CAR.width) == pytest.approx(0.3 + CAR.width / 2, abs=0.05)
    # Moved off the line by more than the car needs, it asks for no shift at all.
    normal = course.mincurve.line.normals[int(np.argmin(np.abs(course.mincurve.line.s - s)))]
    beside = square + np.r_[0.5 * normal, 0.0]
    half_width = min(course.track.width_at(s))
    if 0.5 + 0.3 < half_width:  # the square still lies inside the track
        assert clearing_shift(course, beside, 0.6, CAR.width) == 0.0


def test_pure_pursuit_alone_crashes_head_on_into_squares_on_its_line_and_never_into_a_wall():
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", "oval_small", "kinematic", True, 3))
    endings = crash_causes(evaluator, 20)
    narrower, out_of_view = endings.pop("square_narrower_side"), endings.pop("square_out_of_view")
    passing, wall_narrower = endings.pop("wall_passing_square"), endings.pop("wall_narrower_side")
    assert sum(endings.values()) == 20 and set(endings) == set(CRASH_CAUSES)
    assert 0 <= narrower <= endings["square_on_line"] + endings["square_off_line"]
    assert passing == wall_narrower == 0
    # It drives into each square nose first, so every square it hits lay in the range finder's view.
    assert out_of_view == 0
    # Steering nowhere but along the racing line (cutting it by a few cm in bends), it meets the squares the
    # line runs through, and never a wall.
    assert endings["wall"] == 0 and endings["square_on_line"] >= 4 * max(endings["square_off_line"], 1)


def test_the_gaps_beside_a_square_are_measured_on_the_side_of_the_car_first():
    course = load_course("oval_small")
    s = 0.25 * course.track.length
    centre = course.track.centerline
    point, normal = centre.point_at(s), centre.normals[int(np.argmin(np.abs(centre.s - s)))]
    w_left, w_right = (float(w) for w in course.track.width_at(s))
    square = np.r_[point + 0.2 * normal, 0.0]  # 0.2 m left of the center line
    left, right = w_left - 0.2 - 0.3, w_right + 0.2 - 0.3
    car_left, car_right = point + (0.2 + 0.5) * normal, point - 0.5 * normal
    assert side_gaps(course, square, 0.6, car_left) == pytest.approx((left, right), abs=0.02)
    assert side_gaps(course, square, 0.6, car_right) == pytest.approx((right, left), abs=0.02)


def test_a_square_is_alongside_from_just_behind_the_car_to_a_little_ahead_of_it_across_the_start():
    centre = load_course("oval_small").track.centerline
    assert centre.length > 20.0

    def at(s):
        return np.r_[centre.point_at(s % centre.length), 0.0]

    car = at(10.0)[:2]
    assert square_alongside(centre, car, [at(16.0), at(11.0), at(10.2)]) == 2  # the nearest of two alongside
    assert square_alongside(centre, car, [at(9.7)]) == 0  # beside the car's tail
    assert square_alongside(centre, car, [at(12.0), at(9.0)]) is None  # too far ahead, already passed
    assert square_alongside(centre, at(-0.5)[:2], [at(0.5)]) == 0  # across the start line
    assert square_alongside(centre, car, []) is None


def test_the_oracle_as_its_own_pupil_agrees_with_every_label_it_gives():
    """Each decision is labelled on the state the agent acts in: the oracle driving agrees with itself exactly."""
    setup = benchmark.Setup("search", "oval_small", "kinematic", True, 0,
                            preset_changes=(("lookahead", 1.75), ("speed_scale", 0.85)))
    agreement = oracle_agreement(benchmark.Evaluator(setup), 2)
    assert agreement["completed"] == 2 and agreement["decisions"] > 100
    assert 0 < agreement["oracle_corrects"] < 1  # it swerves round the squares pure pursuit meets, and only then
    assert agreement["same_side"] == 1.0 and agreement["distance_where_correcting"] == 0.0
    assert agreement["action_where_not"] == 0.0
