"""Each reward signal equals the paper's formula on hand-computed cases."""

import numpy as np
import pytest

from f1tenth_mj import rewards


def make_step(**overrides):
    values = dict(
        s_before=10.0, s_after=10.5, line_length=50.0, cross_track=0.3, heading_error=0.2, speed=3.5,
        track_width=1.5, steering_ref=-0.1, max_speed=7.0, max_steering=0.4,
    )
    values.update(overrides)
    return rewards.RewardStep(**values)


def test_no_racing_is_zero():
    assert rewards.no_racing(make_step()) == 0.0


def test_distance_is_scaled_progress():
    # 0.5 m of 50 m with beta 0.5: 0.5 * 0.01.
    assert rewards.distance(make_step()) == pytest.approx(0.005)


def test_distance_across_the_start_line_is_the_short_way_round():
    # From 49.8 m to 0.2 m is 0.4 m forwards, not 49.6 m backwards.
    assert rewards.distance(make_step(s_before=49.8, s_after=0.2)) == pytest.approx(0.5 * 0.4 / 50)
    assert rewards.distance(make_step(s_before=0.2, s_after=49.8)) == pytest.approx(-0.5 * 0.4 / 50)


def test_cross_track_heading_matches_formula():
    # 0.04 * (3.5 / 7) * cos(0.2) - 0.004 * 0.3 / 1.5
    expected = 0.04 * 0.5 * np.cos(0.2) - 0.004 * 0.2
    assert rewards.cross_track_heading(make_step()) == pytest.approx(expected)
    # The cross-track term is symmetric: left and right of the line cost the same.
    assert rewards.cross_track_heading(make_step(cross_track=-0.3)) == pytest.approx(expected)


def test_cross_track_heading_driving_backwards_is_penalised():
    assert rewards.cross_track_heading(make_step(heading_error=np.pi, cross_track=0.0)) == pytest.approx(-0.02)


def test_min_steering_matches_formula():
    assert rewards.min_steering(make_step()) == pytest.approx(-0.01 * 0.1 / 0.4)
    assert rewards.min_steering(make_step(steering_ref=0.4)) == pytest.approx(-0.01)


def test_paper_hyper_parameters():
    assert (rewards.BETA_DISTANCE, rewards.BETA_HEADING, rewards.BETA_CROSS_TRACK, rewards.BETA_STEERING) == (
        0.5, 0.04, 0.004, 0.01,
    )
