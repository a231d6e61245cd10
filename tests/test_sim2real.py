"""The sim-to-real comparison measures a real difference, and its tables account for every episode."""

import json
import math
import runpy

import numpy as np
import pytest

from f1tenth_mj.evaluation.benchmark import SIMULATORS, Episode
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.sim2real import closed_loop, open_loop, report, transfer
from f1tenth_mj.vehicle import VehicleParams
from conftest import REPO

PARAMS = VehicleParams()


@pytest.fixture(scope="module")
def bench():
    return open_loop.Bench.build(PARAMS)


def test_gentle_step_steer_paths_agree_within_centimetres(bench):
    # 1.5 m/s with 0.1 rad: about 0.7 m/s^2 of lateral acceleration, far inside the tyres' grip.
    manoeuvre = open_loop.step_steer(1.5, 0.1, PARAMS, bench.reference.config, distance=4.0)
    comparison = bench.compare(manoeuvre)
    row = comparison.row(distance=4.0)
    assert row["lateral_accel_kin_ss"] == pytest.approx(0.68, rel=0.1)
    assert row["deviation_max_m"] < 0.05
    assert row["valid"]
    # The car did turn: the comparison is not of two straight lines.
    heading_change = comparison.other.yaw[-1] - comparison.other.yaw[manoeuvre.onset]
    assert heading_change > 0.5


def test_hard_step_steer_at_top_speed_slides_the_mujoco_car_only(bench):
    # 7 m/s with 0.3 rad asks the kinematic model for about 46 m/s^2: nearly five times the grip.
    manoeuvre = open_loop.step_steer(7.0, 0.3, PARAMS, bench.reference.config, distance=10.0)
    row = bench.compare(manoeuvre).row(distance=10.0)
    grip = PARAMS.max_lateral_accel
    assert row["lateral_accel_kin_ss"] > 3 * grip
    assert abs(row["lateral_accel_mj_ss"]) < 1.5 * grip
    # The front tyres saturate and the car ploughs on: it turns far less than its steering asks.
    assert row["yaw_rate_mj_ss"] < 0.5 * row["yaw_rate_kin_ss"]
    assert row["deviation_max_m"] > 1.0
    assert not row["valid"]


def test_manoeuvre_figures_leave_out_panels_of_rounding_noise(bench):
    config = bench.reference.config
    straight = bench.compare(open_loop.speed_steps((3.0, 0.0), PARAMS, config))
    assert report.shown_panels(straight) == ["speed"]  # yaw, lateral acceleration, slip, deviation: ~1e-12 only
    turn = bench.compare(open_loop.step_steer(3.0, 0.15, PARAMS, config, distance=2.0))
    assert report.shown_panels(turn) == [*open_loop.QUANTITIES, "deviation"]


def test_validity_limit_interpolates_the_crossing_per_speed():
    rows = [dict(speed=3.0, lateral_accel_kin_ss=a, deviation_max_m=d)
            for a, d in ((1.0, 0.01), (3.0, 0.11), (5.0, 0.51))]
    rows += [dict(speed=7.0, lateral_accel_kin_ss=a, deviation_max_m=d) for a, d in ((2.0, 0.2), (4.0, math.nan))]
    rows += [dict(speed=1.0, lateral_accel_kin_ss=2.0, deviation_max_m=0.1)]
    limit = open_loop.validity_limit(rows, width=0.31)
    assert limit["per_speed"]["3"] == pytest.approx(4.0)
    assert limit["per_speed"]["1"] is None
    # A run the other simulator ended early counts as parted: the crossing sits at the last valid case.
    assert limit["per_speed"]["7"] == pytest.approx(2.0, abs=1e-6)
    assert limit["limit"] == pytest.approx(2.0, abs=1e-6)


def test_manoeuvres_reject_bad_commands():
    with pytest.raises(ValueError, match="speed"):
        open_loop.step_steer(9.0, 0.1, PARAMS, SimConfig())
    with pytest.raises(ValueError, match="steering"):
        open_loop.step_steer(2.0, 0.5, PARAMS, SimConfig())
    with pytest.raises(ValueError, match="f0"):
        open_loop.sine_sweep(2.0, 0.1, PARAMS, SimConfig(), f0=2.0, f1=1.0)


def _drive(xy, progress, slip=0.0, outcome="completed"):
    xy = np.asarray(xy, dtype=float)
    episode = Episode("a", 0, outcome, 1.0 if outcome == "completed" else math.nan, 1.0, 1.0, 0, *xy[-1])
    n = len(xy)
    return closed_loop.Drive("kinematic", episode, np.arange(n) * 0.01, xy, np.asarray(progress, float),
                             np.full(n, slip), np.ones(n))


def test_progress_matched_distance_measures_the_offset_between_paths():
    s = np.linspace(0.0, 5.0, 51)
    a = _drive(np.column_stack([s, np.zeros_like(s)]), s)
    # The same line 0.2 m to the left, sampled at other points and stopping early.
    t = np.linspace(0.0, 4.0, 17)
    b = _drive(np.column_stack([t, np.full_like(t, 0.2)]), t)
    distance = closed_loop.progress_matched_distance(a, b)
    assert len(distance) == 41  # only where both reached the progress
    np.testing.assert_allclose(distance, 0.2, atol=1e-12)


def _episodes(count, completed, lap_time=10.0):
    return [Episode("x", i, "completed" if i < completed else "crashed", lap_time if i < completed else math.nan,
                    1.0, 1.0, 3, 0.0, 0.0) for i in range(count)]


def test_transfer_matrix_has_every_cell_and_accounts_for_every_episode():
    results = {
        ("kin_a", "kinematic"): _episodes(10, 10, 9.0), ("kin_a", "mujoco"): _episodes(10, 6, 10.0),
        ("kin_b", "kinematic"): _episodes(10, 8, 9.0), ("kin_b", "mujoco"): _episodes(10, 2, 11.0),
        ("mj_a", "kinematic"): _episodes(10, 9, 8.5), ("mj_a", "mujoco"): _episodes(10, 10, 9.5),
    }
    homes = {"kin_a": "kinematic", "kin_b": "kinematic", "mj_a": "mujoco"}
    cells = transfer.transfer_matrix(results, homes)
    assert {(c["trained_in"], c["evaluated_in"]) for c in cells} == {(a, b) for a in SIMULATORS for b in SIMULATORS}
    assert sum(c["episodes"] for c in cells) == sum(len(v) for v in results.values())
    for c in cells:
        assert c["completed"] + c["crashed"] + c["timeouts"] + c["physics_failures"] == c["episodes"]
    cell = {(c["trained_in"], c["evaluated_in"]): c for c in cells}
    assert cell[("kinematic", "kinematic")]["completion_drop"] == 0.0
    assert cell[("kinematic", "mujoco")]["completion_rate"] == pytest.approx(0.4)
    assert cell[("kinematic", "mujoco")]["completion_drop"] == pytest.approx(0.5)
    assert cell[("mujoco", "kinematic")]["completion_drop"] == pytest.approx(0.1)
    assert cell[("mujoco", "kinematic")]["laptime_increase_s"] == pytest.approx(-1.0)
    per_agent = transfer.agent_transfer_rows(results, homes)
    assert len(per_agent) == len(homes) * len(SIMULATORS)


def test_transfer_matrix_keeps_empty_rows_and_rejects_missing_episodes():
    results = {("kin_a", "kinematic"): _episodes(4, 4), ("kin_a", "mujoco"): _episodes(4, 1)}
    cells = transfer.transfer_matrix(results, {"kin_a": "kinematic"})
    empty = [c for c in cells if c["trained_in"] == "mujoco"]
    assert len(empty) == 2 and all(c["episodes"] == 0 and c["completion_rate"] is None for c in empty)
    with pytest.raises(ValueError, match="no episodes in mujoco"):
        transfer.transfer_matrix({("kin_a", "kinematic"): _episodes(4, 4)}, {"kin_a": "kinematic"})
    with pytest.raises(ValueError, match="not a training run"):
        transfer.trained_in("/nonexistent/run")


def test_script_writes_tables_figures_and_a_json_summary(bench, tmp_path, capsys, monkeypatch):
    # The module's bench and two short manoeuvres keep the whole pipeline within a few seconds.
    monkeypatch.setattr(open_loop.Bench, "build", lambda params: bench)
    monkeypatch.setattr(open_loop, "standard_manoeuvres", lambda params, config: [
        open_loop.step_steer(2.0, 0.1, params, config, distance=2.0),
        open_loop.speed_steps((3.0, 0.0), params, config),
    ])
    main = runpy.run_path(str(REPO / "scripts" / "sim2real.py"))["main"]
    summary = main(["--track", "oval_small", "--laps", "1", "--workers", "1", "--sweep-speeds", "7",
                    "--sweep-accels", "2", "14", "--distance", "4", "--out", str(tmp_path)])
    for name in ("open_loop", "validity", "closed_loop"):
        assert (tmp_path / f"{name}.md").is_file() and (tmp_path / f"{name}.csv").is_file()
    assert len(list(tmp_path.glob("manoeuvre_*.png"))) == len(summary["open_loop"])
    assert (tmp_path / "validity.png").is_file() and (tmp_path / "paths_pure_pursuit.png").is_file()
    # The sweep's 2 m/s^2 step steer holds, its 14 m/s^2 one parts: the limit lies between them.
    assert 2.0 < summary["validity"]["limit"] < 14.0
    # Pure pursuit in both simulators, whatever the MuJoCo car's outcome at the friction limit; it holds both
    # cars near the same racing line, yet not on one identical path.
    (row,) = summary["closed_loop"]
    assert row["agent"] == "pure_pursuit" and row["laps"] == 1 and row["completion_kinematic"] == 1.0
    assert 0.0 < row["rms_path_m"] < 0.3
    output = capsys.readouterr()
    printed = json.loads(output.out.strip().splitlines()[-1])
    assert printed == json.loads((tmp_path / "summary.json").read_text())
    # Progress goes to stderr, each stage counting its work to the total: 2 manoeuvres + 2 sweep cases, 2 drives.
    stages = [line for line in output.err.splitlines() if line.startswith("[")]
    assert stages[0].startswith("[open loop]") and "1/4 cases" in stages[0] and "ETA" in stages[0]
    assert "4/4 cases" in stages[3] and stages[3].endswith("done")
    assert stages[-1].startswith("[closed loop]") and "2/2 episodes" in stages[-1] and stages[-1].endswith("done")
    assert not [line for line in output.out.splitlines() if line.startswith("[")]
