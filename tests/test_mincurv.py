"""The minimum-curvature racing line: the ring, real maps (margin, curvature, lap time), TUM's lines, the CSV."""

import numpy as np
import pytest

from conftest import REAL_MAPS, SHARED_MAPS
from f1tenth_mj.plan.mincurv import clearance, curvature_integral, lap_time_line, min_curvature_line, within_margin
from f1tenth_mj.plan.raceline import (DATABASE_PULL_REACH, SAFETY_MARGIN, Raceline, centerline_plan,
                                      compare_with_database, database_line, plan_raceline, timed)
from f1tenth_mj.plan.speed import SpeedLimits
from f1tenth_mj.track import Track, load_track, read_centerline_csv
from f1tenth_mj.vehicle import VehicleParams

VEHICLE_WIDTH = 0.51
TUM_LIMITS = SpeedLimits(v_max=8.0, a_max=9.81)


def _ring(radius=5.0, half_width=1.0) -> Track:
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    return Track.from_centerline(radius * np.c_[np.cos(t), np.sin(t)], half_width, half_width, name="ring")


def _database_track(name: str) -> Track:
    return Track.from_centerline(*read_centerline_csv(SHARED_MAPS / name / f"{name}_centerline.csv"), name=name)


@pytest.fixture(scope="module")
def planned(shared_maps):
    """Racing line and center-line plan per map, planned once: race-track CSVs, a hairpin map, porto's grid."""
    tracks = {name: _database_track(name) for name in ("Spielberg", "f1_gbr")}
    tracks["porto"] = load_track(REAL_MAPS["porto"])
    return {name: (track, plan_raceline(track, vehicle_width=VEHICLE_WIDTH), centerline_plan(track))
            for name, track in tracks.items()}


def test_ring_line_is_the_outermost_circle():
    radius, half_width = 5.0, 1.0
    track = _ring(radius, half_width)
    limits = SpeedLimits(v_max=7.0, a_max=9.81)
    raceline = plan_raceline(track, vehicle_width=0.5, limits=limits)
    r = np.linalg.norm(raceline.line.xy, axis=1)
    outer = radius + half_width - 0.25
    assert r.min() > outer - 0.02 and r.max() <= outer + 1e-6
    expected = 2 * np.pi * r.mean() / min(7.0, np.sqrt(9.81 * r.mean()))
    assert raceline.lap_time == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("name", ["Spielberg", "f1_gbr", "porto"])
def test_racing_line_keeps_the_margin_and_beats_the_center_line(planned, name):
    track, raceline, center = planned[name]
    assert clearance(track, raceline.line.xy).min() >= VEHICLE_WIDTH / 2
    assert curvature_integral(raceline.line) < curvature_integral(center.line)
    assert raceline.lap_time < center.lap_time
    # An evenly resampled closed line: its speeds live on it.
    assert np.ptp(np.diff(raceline.line.s)) < 0.01 and raceline.v.shape == (len(raceline.line),)


@pytest.mark.parametrize("name", ["Spielberg", "Monza"])
def test_lap_time_matches_the_shipped_tum_line(shared_maps, name):
    track = _database_track(name)
    ours = timed(min_curvature_line(track, vehicle_width=0.31), TUM_LIMITS)
    tum = timed(Raceline.read_csv(SHARED_MAPS / name / f"{name}_raceline.csv").line, TUM_LIMITS)
    assert ours.lap_time == pytest.approx(tum.lap_time, rel=0.01)


def test_raceline_csv_round_trip(planned, tmp_path):
    _, raceline, _ = planned["porto"]
    path = raceline.write_csv(tmp_path / "raceline.csv")
    header = path.read_text().splitlines()[0]
    assert header == "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"
    rows = np.loadtxt(path, delimiter=";")
    # Closed like TUM's files: the first row again at s = length; psi is the heading from +x.
    assert rows[-1, 0] == pytest.approx(raceline.line.length, abs=1e-6)
    assert np.allclose(rows[-1, 1:3], rows[0, 1:3])
    heading = np.arctan2(np.diff(rows[:, 2]), np.diff(rows[:, 1]))
    assert np.max(np.abs(np.angle(np.exp(1j * (heading - rows[:-1, 3]))))) < 0.05
    again = Raceline.read_csv(path)
    assert np.allclose(again.line.xy, raceline.line.xy, atol=1e-3)
    assert again.lap_time == pytest.approx(raceline.lap_time, rel=1e-3)


def test_bad_input_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="vehicle_width"):
        min_curvature_line(_ring(), vehicle_width=2.5)
    with pytest.raises(ValueError, match="vehicle_width"):
        min_curvature_line(_ring(), vehicle_width=-1.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("1; 2; 3\n")
    with pytest.raises(ValueError, match="7 columns"):
        Raceline.read_csv(bad)
    with pytest.raises(ValueError, match="not found"):
        Raceline.read_csv(tmp_path / "missing.csv")


def test_default_width_is_the_car_with_margins():
    track = _ring()
    raceline = plan_raceline(track, VehicleParams(width=0.3))
    # The body's half width plus a 0.1 m margin each side stays inside.
    assert clearance(track, raceline.line.xy).min() >= 0.25


def test_a_slow_car_takes_the_shorter_line_round_the_ring():
    # At 2 m/s every line round the ring is within the grip: the lap is its length over the speed limit, so the
    # lap-time objective leaves the outermost (least curved) circle for the inner one.
    track, limits = _ring(), SpeedLimits(v_max=2.0, a_max=9.81)
    outer = plan_raceline(track, vehicle_width=0.5, limits=limits)
    inner = plan_raceline(track, vehicle_width=0.5, limits=limits, objective="lap_time")
    assert np.linalg.norm(inner.line.xy, axis=1).mean() < 4.5 < np.linalg.norm(outer.line.xy, axis=1).mean()
    assert inner.lap_time < 0.8 * outer.lap_time
    assert clearance(track, inner.line.xy).min() >= 0.25


@pytest.mark.parametrize("name", ["Spielberg", "Catalunya"])
def test_the_lap_time_line_beats_the_databases_own(shared_maps, name):
    # Timed with the same TOPPRA profile and the car's limits; ours keeps the car's margins, the database's
    # line (planned for another car) need not.
    track, params = _database_track(name), VehicleParams()
    ours = plan_raceline(track, params, objective="lap_time")
    curvature = plan_raceline(track, params)
    database = timed(database_line(SHARED_MAPS / name / f"{name}_map.yaml", name), SpeedLimits.from_params(params))
    assert ours.lap_time < database.lap_time < curvature.lap_time
    assert clearance(track, ours.line.xy).min() >= params.width / 2 + SAFETY_MARGIN


@pytest.mark.parametrize("name", ["hairpins", "long_circuit"])
def test_the_line_keeps_its_clearance_to_the_millimetres(name):
    # Every millimetre kept beyond the clearance costs about 0.01 % of a lap: the line uses the room it is given.
    track, params = load_track(name), VehicleParams()
    half = params.width / 2 + SAFETY_MARGIN
    gap = clearance(track, plan_raceline(track, params, objective="lap_time").line.xy).min()
    assert half <= gap < half + 0.008


def test_a_line_held_in_a_wider_margin_stays_smooth():
    # A line planned for a narrower car, pulled back to our clearance on a generated track with hairpins.
    track, limits = load_track("hairpins"), SpeedLimits.from_params(VehicleParams())
    narrow = min_curvature_line(track, vehicle_width=0.3)
    held = within_margin(track, narrow, 0.255, reach=DATABASE_PULL_REACH, tries=30)
    assert clearance(track, narrow.xy).min() < 0.2 and clearance(track, held.xy).min() >= 0.255
    assert np.abs(held.curvature).max() < 1.1 * np.abs(narrow.curvature).max()
    assert timed(held, limits).lap_time < 1.02 * timed(narrow, limits).lap_time
    with pytest.raises(ValueError, match="reach must be a positive number of metres, got -1"):
        within_margin(track, narrow, 0.255, reach=-1)


@pytest.mark.parametrize("centerline", [False, True], ids=["map", "database_centerline"])
def test_at_equal_clearance_the_lap_time_line_beats_the_databases_on_austin(shared_maps, centerline):
    # Austin is where the database's line, as it is, laps faster than ours: it comes closer to the edges than our
    # car may. Held as far from them as ours (smoothly, its curvature kept), it is slower; given its room, ours wins.
    map_yaml, params = shared_maps / "Austin" / "Austin_map.yaml", VehicleParams()
    csv = shared_maps / "Austin" / "Austin_centerline.csv" if centerline else None
    track = load_track(map_yaml, centerline_csv=csv)
    limits, width = SpeedLimits.from_params(params), params.width + 2 * SAFETY_MARGIN
    database = database_line(map_yaml, "Austin")
    compared = compare_with_database(track, database, limits, width)
    ours = plan_raceline(track, params, objective="lap_time")
    assert compared["database_min_clearance_m"] < width / 2 <= clearance(track, ours.line.xy).min()
    assert ours.lap_time <= compared["database_raceline_laptime_at_clearance_s"]
    held = within_margin(track, database, width / 2, reach=DATABASE_PULL_REACH, tries=30)
    assert np.abs(held.curvature).max() < 1.1 * np.abs(database.curvature).max()
    roomy = plan_raceline(track, params, vehicle_width=2 * compared["database_min_clearance_m"], objective="lap_time")
    assert roomy.lap_time < compared["database_raceline_laptime_s"]


def test_an_unknown_objective_is_refused():
    with pytest.raises(ValueError, match="unknown racing-line objective 'fastest'.*lap_time"):
        plan_raceline(_ring(), objective="fastest")
    with pytest.raises(ValueError, match="length weights"):
        lap_time_line(_ring(), 0.5, TUM_LIMITS, length_weights=(0.0,))
