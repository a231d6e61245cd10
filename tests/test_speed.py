"""Speed profiles: TOPPRA against the forward-backward pass, the friction circle, the README's reference lap times."""

import numpy as np
import pytest

from conftest import SHARED_MAPS
from f1tenth_mj.line import ClosedLine
from f1tenth_mj.plan.raceline import Raceline
from f1tenth_mj.plan.speed import SpeedLimits, forward_backward, lap_time, speed_profile
from f1tenth_mj.vehicle import VehicleParams


def _stadium(spacing=0.05) -> ClosedLine:
    """Two 10 m straights joined by half circles of radius 2 m: braking, cornering and accelerating."""
    t = np.linspace(0, np.pi, 200, endpoint=False)
    right = np.c_[5 + 2 * np.sin(t), -2 * np.cos(t)]
    left = np.c_[-5 - 2 * np.sin(t), 2 * np.cos(t)]
    return ClosedLine(np.vstack([right, left]), spacing=spacing)


def test_toppra_agrees_with_forward_backward_on_a_fine_grid():
    line = _stadium()
    limits = SpeedLimits(v_max=7.0, a_max=9.81, accel=6.0, decel=8.0)
    v_toppra, _ = speed_profile(line.s, line.curvature, line.length, limits)
    v_check, _ = forward_backward(line.s, line.curvature, line.length, limits)
    t_toppra = lap_time(line.s, v_toppra, line.length)
    t_check = lap_time(line.s, v_check, line.length)
    assert t_toppra == pytest.approx(t_check, rel=2e-3)
    assert np.max(np.abs(v_toppra - v_check)) < 0.1


def test_profile_respects_the_limits_and_the_friction_circle():
    line = _stadium(spacing=0.1)
    limits = SpeedLimits(v_max=7.0, a_max=9.81, accel=4.0, decel=6.0)
    v, ax = speed_profile(line.s, line.curvature, line.length, limits)
    assert v.max() <= 7.0 + 1e-6
    assert ax.max() <= 4.0 + 1e-3 and ax.min() >= -6.0 - 1e-3
    lateral = v**2 * np.abs(line.curvature)
    assert np.all(np.hypot(lateral, ax) <= 9.81 * 1.01)
    # The car brakes before the bend and reaches the cornering speed sqrt(a R) in it.
    assert v.min() == pytest.approx(np.sqrt(9.81 * 2.0), rel=0.02)


def test_closed_profile_is_periodic_and_separate_limits_cost_time():
    line = _stadium(spacing=0.1)
    free = SpeedLimits(v_max=7.0, a_max=9.81)
    v, ax = speed_profile(line.s, line.curvature, line.length, free)
    # The lap wraps: the last vertex leads into the first within the friction limit.
    wrap = (v[0] ** 2 - v[-1] ** 2) / (2 * (line.length - line.s[-1]))
    assert wrap == pytest.approx(ax[-1]) and abs(wrap) <= 9.81
    v_slow, _ = speed_profile(line.s, line.curvature, line.length, SpeedLimits(7.0, 9.81, accel=2.0, decel=2.0))
    assert lap_time(line.s, v_slow, line.length) > lap_time(line.s, v, line.length) * 1.05


def test_polygon_has_enough_sides():
    line = _stadium(spacing=0.1)
    limits = SpeedLimits(v_max=7.0, a_max=9.81)
    times = [lap_time(line.s, speed_profile(line.s, line.curvature, line.length, limits, sides=n)[0], line.length)
             for n in (64, 256)]
    assert times[0] == pytest.approx(times[1], rel=2e-3)


@pytest.mark.parametrize("name, reference", [("Spielberg", 42.90), ("Monza", 55.00)])
def test_shipped_racelines_match_the_readme_lap_times(shared_maps, name, reference):
    shipped = Raceline.read_csv(SHARED_MAPS / name / f"{name}_raceline.csv")
    line = shipped.line
    v, _ = speed_profile(line.s, line.curvature, line.length, SpeedLimits(v_max=8.0, a_max=9.81))
    assert lap_time(line.s, v, line.length) == pytest.approx(reference, abs=0.03)


def test_lap_time_of_constant_speed_and_bad_input():
    s = np.linspace(0, 9, 10)
    assert lap_time(s, np.full(10, 2.0), 10.0) == pytest.approx(5.0)
    assert lap_time(s, np.full(10, 2.0)) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="positive"):
        lap_time(s, np.zeros(10), 10.0)
    with pytest.raises(ValueError, match="length"):
        lap_time(s, np.ones(10), 5.0)
    with pytest.raises(ValueError, match="increase"):
        speed_profile(s[::-1], np.zeros(10), 10.0, SpeedLimits(7.0, 9.81))


def test_limits_from_vehicle_params():
    params = VehicleParams(friction=0.8)
    limits = SpeedLimits.from_params(params, v_max=8.0)
    assert limits == SpeedLimits(v_max=8.0, a_max=0.8 * 9.81, accel=params.max_accel, decel=params.max_decel)
    assert SpeedLimits.from_params().v_max == 7.0
    with pytest.raises(ValueError, match="v_max"):
        SpeedLimits(v_max=-1.0, a_max=9.81)
    with pytest.raises(ValueError, match="unknown"):
        SpeedLimits.from_params(params, top_speed=3.0)
