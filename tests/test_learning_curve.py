"""scripts/learning_curve.py's library: every checkpoint raced in its run's task, rows kept, reruns resume."""

import csv

import pytest

from f1tenth_mj.evaluation.learning_curve import (
    evaluate_curves,
    final_rows,
    final_table,
    find_runs,
    fingerprint,
    plot_curves,
)
from f1tenth_mj.evaluation.paper_agents import versus_authors
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, NetworkConfig, TrainConfig
from f1tenth_mj.rl.train import train_population


def test_checkpoints_are_raced_once_and_tabled_per_variant(tmp_path):
    runs = [tmp_path / "variant" / "cth_mincurve" / f"seed_{s}" for s in (0, 1)]
    configs = [
        TrainConfig(
            env=EnvConfig(task="cth_mincurve", simulator="kinematic", seed=s),
            collector=CollectorConfig(steps=60, warmup_steps=20),
            network=NetworkConfig(hidden_sizes=(16, 16)),
            logging=LoggingConfig(checkpoint_every=30, progress_bar=False),
        )
        for s in (0, 1)
    ]
    train_population(configs, runs)
    assert find_runs(tmp_path) == runs
    out = tmp_path / "curves"
    rows = evaluate_curves(runs, out, laps=2, every=30, workers=1)
    assert sorted((r["run"], int(r["step"])) for r in rows) == sorted((str(r), s) for r in runs for s in (30, 60))
    assert all(r["laps"] == "2" and 0 <= float(r["completion_rate"]) <= 1 for r in rows)
    again = evaluate_curves(runs, out, laps=2, every=30, workers=1)  # nothing left to race
    with (out / "learning_curves.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(again) == 4
    table = final_table(again)
    assert "| variant | cth_mincurve | 60 | 2 | 2 |" in table
    early = evaluate_curves(runs, tmp_path / "early", laps=2, every=30, workers=1, up_to=45)
    assert sorted((r["run"], int(r["step"])) for r in early) == sorted((str(r), 30) for r in runs)
    assert len(evaluate_curves(runs, out, laps=2, every=30, workers=1, up_to=45)) == 2  # the 60-step rows kept out
    plot_curves(again, out / "curves.png")
    assert (out / "curves.png").stat().st_size > 0
    # seed 0 trained again in place: its 60-step row is of a checkpoint that is gone, and is raced again
    raced = fingerprint(runs[0], 60)
    retrained = (runs[1] / "checkpoints" / "step_0000060.pt").read_bytes()
    (runs[0] / "checkpoints" / "step_0000060.pt").write_bytes(retrained)
    rows = evaluate_curves(runs, out, laps=2, every=30, workers=1)
    assert len(rows) == 4
    (row,) = [r for r in rows if r["run"] == str(runs[0]) and r["step"] == "60"]
    assert row["checkpoint"] == fingerprint(runs[1], 60) != raced
    with (out / "learning_curves.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 4


def test_rows_written_before_checkpoint_fingerprints_are_kept(tmp_path):
    out = tmp_path / "curves"
    out.mkdir()
    header = "run,task,seed,simulator,step,laps,completion_rate,mean_laptime_s\n"
    legacy = header + "old/cth_mincurve/seed_0,cth_mincurve,0,kinematic,100,2,0.5,9.0\r\n"
    (out / "learning_curves.csv").write_text(legacy)
    (row,) = evaluate_curves([], out, laps=2, every=30, workers=1)
    assert row["completion_rate"] == "0.5" and row["checkpoint"] == ""
    assert (out / "learning_curves.csv").read_text().splitlines()[0].endswith(",checkpoint")


def test_a_variant_is_tabled_beside_the_published_agent_of_its_reward_signal(tmp_path):
    run = tmp_path / "ours" / "cth_mincurve"
    rows = []
    for seed, rate in ((0, 0.9), (1, 0.7)):
        folder = run / f"seed_{seed}"
        folder.mkdir(parents=True)
        TrainConfig(env=EnvConfig(task="cth_mincurve", simulator="kinematic", seed=seed, preset="paper_code")).save(
            folder / "config.json")
        for step, scale in ((50, 0.5), (100, 1.0)):  # the last common step is the one tabled
            rows.append({"run": str(folder), "task": "cth_mincurve", "seed": str(seed), "simulator": "kinematic",
                         "step": str(step), "laps": "10", "completion_rate": str(rate * scale), "mean_laptime_s": "9.0"})
    (final,) = final_rows(rows)
    assert (final["variant"], final["step"], final["seeds"], final["preset"]) == ("ours", 100, 2, "paper_code")
    assert (final["completion"], final["completion_min"], final["completion_max"]) == (80.0, 70.0, 90.0)
    fidelity = [{"agent": "ModRefCth", "preset": "paper_code", "simulator": "kinematic",
                 "obstacles": {"completion": 95.0, "lap_time": 8.7}},
                {"agent": "ModRefCth", "preset": "testbed", "simulator": "kinematic",
                 "obstacles": {"completion": 3.0, "lap_time": 7.0}}]
    authors = {"ModRefCth": {"completion": 96.2, "lap_time": 8.70, "paper_completion": 94.3, "paper_lap_time": 8.8}}
    table = versus_authors([final], fidelity, authors)
    assert ("| ModRefCth (cth_mincurve) | ours, 100, 2 x 10 | 80.0% (70.0-90.0) / 9.00 s | 95.0% / 8.70 s | "
            "96.2% / 8.70 s | 94.3% / 8.8 s |") in table


def test_a_run_without_checkpoints_is_found_and_a_folder_without_runs_is_refused(tmp_path):
    run = tmp_path / "variant" / "cth_mincurve" / "seed_0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    assert find_runs(tmp_path) == [run]  # tabled from the rows already kept
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no training run"):
        find_runs(tmp_path / "empty")
