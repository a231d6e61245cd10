"""Lap counting: a lap counts once, on passing the next multiple of the length, never by reversing or dithering."""

import numpy as np
import pytest

from f1tenth_mj.sim.laps import LapCounter
from f1tenth_mj.track import load_track
from conftest import REAL_MAPS


@pytest.fixture(scope="module")
def porto():
    return load_track(REAL_MAPS["porto"])


def _drive(counter, track, s_values, dt=0.05):
    """Feed the projections of center-line points at s_values; returns the updates that completed a lap."""
    xy = track.centerline.point_at(np.asarray(s_values))
    s = track.centerline.project(xy).s
    return [i for i, si in enumerate(s) if counter.update(float(si), (i + 1) * dt)]


def test_one_lap_once_two_laps_twice(porto):
    counter = LapCounter(porto.centerline)
    length = porto.length
    counter.reset(0.0)
    path = np.arange(0.2, 2.5 * length, 0.2)
    completed = _drive(counter, porto, path)
    assert counter.laps == 2 and len(completed) == 2
    # Each lap completes on the first update at or past a whole multiple of the length.
    assert [path[i] for i in completed] == pytest.approx([path[path >= length - 1e-6][0], path[path >= 2 * length - 1e-6][0]], abs=1e-6)
    assert counter.progress == pytest.approx(path[-1], abs=1e-6)
    lap_updates = np.diff([-1, *completed])
    assert counter.lap_times == pytest.approx(list(lap_updates * 0.05))


def test_reversing_across_the_start_line_counts_nothing(porto):
    counter = LapCounter(porto.centerline)
    counter.reset(0.0)
    # Back 2 m across the start line, forwards 4 m across it again: still not a lap.
    completed = _drive(counter, porto, [*np.arange(-0.2, -2.0, -0.2), *np.arange(-1.8, 2.0, 0.2)])
    assert completed == [] and counter.laps == 0
    assert counter.progress == pytest.approx(1.8, abs=1e-6)


def test_dithering_across_the_start_line_after_a_lap_counts_once(porto):
    counter = LapCounter(porto.centerline)
    length = porto.length
    counter.reset(0.0)
    _drive(counter, porto, np.arange(0.2, length - 0.3, 0.2))
    assert counter.laps == 0
    completed = _drive(counter, porto, [length - 0.1, length + 0.1, length - 0.1, length + 0.1, length - 0.1, length + 0.2])
    assert counter.laps == 1 and len(completed) == 1


def test_a_lap_is_measured_from_the_reset_point(porto):
    counter = LapCounter(porto.centerline)
    length = porto.length
    counter.reset(10.0, time=1.0)
    # Crossing the start line after a part of a lap is no lap.
    assert _drive(counter, porto, np.arange(10.2, 10.0 + length - 0.5, 0.2)) == []
    assert _drive(counter, porto, [10.0 + length - 0.1, 10.0 + length + 0.1]) == [1]
    assert counter.laps == 1


def test_non_finite_arc_length_is_refused(porto):
    counter = LapCounter(porto.centerline)
    with pytest.raises(ValueError, match="nan"):
        counter.update(float("nan"), 0.1)
