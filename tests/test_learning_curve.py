"""scripts/learning_curve.py's library: every checkpoint raced in its run's task, rows kept, reruns resume."""

import csv

from f1tenth_mj.evaluation.learning_curve import evaluate_curves, final_table, find_runs, plot_curves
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
    plot_curves(again, out / "curves.png")
    assert (out / "curves.png").stat().st_size > 0
