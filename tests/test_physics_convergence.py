"""The MuJoCo car's physics step is converged: a lap at the default step matches one at a step 4x finer.

A larger step is cheaper, and a step too large for the car's stiff parts (tyre contacts, wheel and steering
servos) does not fail loudly: the car chatters, slides out of corners it holds at finer steps, or laps
differently. Pure pursuit drives a lap on the racing line at its planned speed (the grip the project's
benchmarks drive at) at both steps; lap time, path and peak side slip must agree within stated tolerances.
"""

import numpy as np
import pytest

from f1tenth_mj.envs import load_course
from f1tenth_mj.planners.pure_pursuit import PurePursuit
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.sim.mujoco_sim import MujocoSim
from f1tenth_mj.vehicle import VehicleParams

PARAMS = VehicleParams()
FINER = 4

LAP_TIME_TOLERANCE = 0.005
"""Relative lap-time difference allowed (measured: 0.3 % on hairpins, 0.1 % on oval_small)."""
PATH_TOLERANCE = 0.05
"""Largest distance (m) allowed between the two paths at equal progress (measured: 1-2 cm)."""
PEAK_SLIP_TOLERANCE = np.radians(1.0)
"""Peak side-slip difference allowed (rad; measured: 0.1-0.5 degrees out of 6-7)."""


def _lap(course, physics_dt: float) -> tuple[float, np.ndarray]:
    """Lap time and the (T, 4) record x, y, progress, slip angle of one lap at physics_dt."""
    sim = MujocoSim(course.track, PARAMS, SimConfig(physics_dt=physics_dt))
    driver = PurePursuit(course.mincurve, PARAMS.wheelbase, max_steering=PARAMS.max_steering)
    state, rows = sim.reset(), []
    while state.laps < 1 and state.time < 60.0:
        references = driver(state)
        for _ in range(SimConfig().planner_every):
            state = sim.step(*references)
            rows.append((*state.pose[:2], state.progress, state.slip_angle))
        assert not (state.crashed or state.physics_failure), f"the car left the track at {state.time:.2f} s"
    assert state.laps == 1
    return state.lap_times[0], np.array(rows)


@pytest.mark.parametrize("track", ["hairpins", "oval_small"])
def test_a_lap_at_the_default_step_matches_one_at_a_4x_finer_step(track):
    course = load_course(track)
    step = SimConfig().physics_dt
    coarse_time, coarse = _lap(course, step)
    fine_time, fine = _lap(course, step / FINER)

    assert abs(coarse_time - fine_time) <= LAP_TIME_TOLERANCE * fine_time
    # The coarse path's points against the fine path's position at the same progress along the center line.
    matched = coarse[:, 2] <= fine[-1, 2]
    x = np.interp(coarse[matched, 2], fine[:, 2], fine[:, 0])
    y = np.interp(coarse[matched, 2], fine[:, 2], fine[:, 1])
    assert np.hypot(coarse[matched, 0] - x, coarse[matched, 1] - y).max() <= PATH_TOLERANCE
    peak_coarse, peak_fine = np.abs(coarse[:, 3]).max(), np.abs(fine[:, 3]).max()
    assert abs(peak_coarse - peak_fine) <= PEAK_SLIP_TOLERANCE
    # The car did corner: a lap on which nothing slips would compare nothing.
    assert peak_fine > np.radians(3.0)
