"""TorchRL's loggers for a training run: losses, returns, completion rate and lap time, by environment step.

    logger = make_logger(config.logging, run_dir)   # RUN_DIR/logs: CSV per scalar, or TensorBoard events
    log_episode(logger, episode_row, completion_rate)
    log_losses(logger, update_row)

The rows are those of episodes.csv and updates.csv (rl/logs.py), which stay the run's record; these loggers are
for watching a run (`tensorboard --logdir RUN_DIR/logs`). A resumed run logs again the steps after its checkpoint.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Mapping
from pathlib import Path

from torchrl.record.loggers import Logger, get_logger

from f1tenth_mj.rl.config import LOGGERS, LoggingConfig

LOG_DIR = "logs"
"""Folder of the logger's files inside the run folder."""


def make_logger(config: LoggingConfig, run_dir: Path) -> Logger:
    """The TorchRL logger that config.logger names, writing into RUN_DIR/logs."""
    if config.logger not in LOGGERS:
        raise ValueError(f"unknown logger {config.logger!r}; choose one of {', '.join(LOGGERS)}")
    if config.logger == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("logger 'tensorboard' needs the tensorboard package: pip install 'f1tenth_mj[tensorboard]'")
    return get_logger(config.logger, logger_name=str(run_dir), experiment_name=LOG_DIR)


def log_episode(logger: Logger, row: Mapping, completion_rate: float) -> None:
    """One finished episode (an episodes.csv row) at its last step, with the recent completion rate; the lap
    time only for a completed lap."""
    step = int(row["step"])
    logger.log_scalar("episode/return", float(row["return"]), step)
    logger.log_scalar("episode/length", float(row["length"]), step)
    logger.log_scalar("episode/completed", float(row["completed"]), step)
    logger.log_scalar("episode/crashed", float(row["crashed"]), step)
    logger.log_scalar("episode/completion_rate", float(completion_rate), step)
    if row["completed"]:
        logger.log_scalar("episode/lap_time", float(row["lap_time"]), step)


def log_losses(logger: Logger, row: Mapping) -> None:
    """The mean TD3 losses of an updates.csv row at its step (the actor's only once it has been updated)."""
    step = int(row["step"])
    logger.log_scalar("loss/critic", float(row["critic_loss"]), step)
    if math.isfinite(float(row["actor_loss"])):
        logger.log_scalar("loss/actor", float(row["actor_loss"]), step)
    logger.log_scalar("loss/updates", float(row["updates"]), step)
