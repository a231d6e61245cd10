"""The TorchRL loggers of a training run (f1tenth_mj/rl/loggers.py), on their own: what a run's rows become."""

import csv

import pytest

from f1tenth_mj.rl.config import LoggingConfig, TrainConfig
from f1tenth_mj.rl.loggers import log_episode, log_losses, make_logger

CRASH = {"episode": 0, "step": 12, "return": -0.8, "length": 12, "lap_time": 0.0, "completed": False,
         "crashed": True, "physics_failure": False, "truncated": False}
LAP = {"episode": 1, "step": 95, "return": 1.7, "length": 83, "lap_time": 8.3, "completed": True,
       "crashed": False, "physics_failure": False, "truncated": False}
UPDATE = {"step": 95, "updates": 83, "critic_loss": 0.25, "actor_loss": float("nan")}


def _log_run(logger):
    log_episode(logger, CRASH, completion_rate=0.0)
    log_episode(logger, LAP, completion_rate=0.5)
    log_losses(logger, UPDATE)
    logger.close()


def _csv(path):
    with path.open() as f:
        return [(int(step), float(value)) for step, value in csv.reader(f)]


def test_csv_logger_writes_each_scalar_at_its_step(tmp_path):
    _log_run(make_logger(LoggingConfig(logger="csv"), tmp_path))
    scalars = tmp_path / "logs" / "scalars"
    assert _csv(scalars / "episode" / "return.csv") == [(12, -0.8), (95, 1.7)]
    assert _csv(scalars / "episode" / "completion_rate.csv") == [(12, 0.0), (95, 0.5)]
    assert _csv(scalars / "episode" / "completed.csv") == [(12, 0.0), (95, 1.0)]
    # A lap time only where a lap was completed; an actor loss only once the actor was updated.
    assert _csv(scalars / "episode" / "lap_time.csv") == [(95, 8.3)]
    assert _csv(scalars / "loss" / "critic.csv") == [(95, 0.25)]
    assert not (scalars / "loss" / "actor.csv").exists()


def test_tensorboard_logger_writes_events(tmp_path):
    event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    _log_run(make_logger(LoggingConfig(logger="tensorboard"), tmp_path))
    events = event_accumulator.EventAccumulator(str(tmp_path / "logs"))
    events.Reload()
    returns = [(e.step, round(e.value, 6)) for e in events.Scalars("episode/return")]
    assert returns == [(12, -0.8), (95, 1.7)]
    assert [e.step for e in events.Scalars("episode/lap_time")] == [95]
    assert "loss/critic" in events.Tags()["scalars"] and "loss/actor" not in events.Tags()["scalars"]


def test_an_unknown_logger_is_refused_by_name():
    with pytest.raises(ValueError, match="'wandb'"):
        TrainConfig(logging=LoggingConfig(logger="wandb"))
    with pytest.raises(ValueError, match="'wandb'"):
        make_logger(LoggingConfig(logger="wandb"), ".")
