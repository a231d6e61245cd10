"""scripts/train.py end to end with tiny overrides (as TorchRL's CI runs its reference scripts), resume, and
checkpoint identity checks."""

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import TrainConfig, add_config_flags, apply_flags
from f1tenth_mj.rl.logs import EPISODE_FIELDS, UPDATE_FIELDS
from f1tenth_mj.rl.train import train

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "--task", "cth_mincurve", "--track", "oval_small", "--simulator", "kinematic", "--seed", "3",
    "--warmup-steps", "30", "--checkpoint-every", "40", "--log-every", "30", "--no-progress-bar",
]  # fmt: skip


def _start(*args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(REPO)])))
    cmd = [sys.executable, str(REPO / "scripts" / "train.py"), *map(str, args)]
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(process: subprocess.Popen) -> dict:
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_script_end_to_end_and_resume(tmp_path):
    """One run of 120 steps through the script; alongside it the same run cut in two by a resume.

    One test, not several sharing a fixture, so that pytest-xdist never trains the runs twice.
    """
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    whole_process = _start(*TINY, "--steps", 120, "--out", whole)
    # The cut run in this process (no second start-up), as scripts/train.py runs it: flags onto the
    # defaults, then for --resume onto the saved config.
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    first_leg = train(apply_flags(TrainConfig(), parser.parse_args([*TINY, "--steps", "60"])), cut)
    resumed = apply_flags(TrainConfig.load(cut / "config.json"), parser.parse_args(["--steps", "120"]))
    second_leg = train(resumed, cut, resume=True)
    summary = _finish(whole_process)

    # Every file of a run.
    assert set(summary) == {"steps", "episodes", "wall_seconds", "steps_per_second", "last_100_completion"}
    assert summary["steps"] == 120  # runs end at --steps exactly; a running episode is kept in the checkpoint
    config = TrainConfig.load(whole / "config.json")
    assert (config.env.task, config.collector.steps, config.optim.batch_size) == ("cth_mincurve", 120, 100)
    assert (whole / "training_curve.png").stat().st_size > 0
    episodes = _rows(whole / "episodes.csv")
    assert tuple(episodes[0]) == EPISODE_FIELDS
    assert [int(r["episode"]) for r in episodes] == list(range(summary["episodes"]))
    assert sum(int(r["length"]) for r in episodes) == int(episodes[-1]["step"]) <= summary["steps"]
    for row in episodes:  # every episode ends one way
        outcomes = [row[k] for k in ("completed", "crashed", "physics_failure", "truncated")]
        assert outcomes.count("1") == 1, row
    updates = _rows(whole / "updates.csv")
    assert tuple(updates[0]) == UPDATE_FIELDS
    assert all(np.isfinite(float(r["critic_loss"])) for r in updates)
    steps = checkpoint.checkpoint_steps(whole)
    assert len(steps) >= 2 and steps[-1] == summary["steps"]
    last = checkpoint.checkpoint_path(whole, steps[-1])
    state = torch.load(last, weights_only=True)
    assert state["counters"]["steps"] == summary["steps"]
    assert state["meta"]["task"] == "cth_mincurve" and state["meta"]["hidden_sizes"] == [200, 200]

    # The trained actor drives from its checkpoint.
    policy = checkpoint.load_policy(last)
    observation = {key: np.zeros(1, np.float32) for key in ("speed", "steering", "pp_speed", "pp_steering")}
    observation["ranges"] = np.ones(policy.meta["obs_dim"] - 4, np.float32)
    action = policy(observation)
    assert action.shape == (1,) and action.dtype == np.float32 and abs(action[0]) <= 1.0

    # Same seed, same machine: the cut run logs exactly the episodes of the whole one, none lost or twice.
    assert 60 == first_leg["steps"] < second_leg["steps"] == summary["steps"]
    assert _rows(cut / "episodes.csv") == episodes
    assert _rows(cut / "updates.csv") == updates


def test_checkpoint_of_another_task_or_shape_is_refused(tmp_path):
    meta = {"task": "cth_mincurve", "track": "oval_small", "simulator": "kinematic", "obs_dim": 14,
            "action_dim": 1, "hidden_sizes": [200, 200], "activation": "relu"}  # fmt: skip
    path = tmp_path / "step_0000100.pt"
    torch.save({"meta": meta}, path)
    assert checkpoint.load_checkpoint(path, meta)["meta"] == meta
    with pytest.raises(ValueError, match="task='cth_mincurve' but this run has task='no_racing'"):
        checkpoint.load_checkpoint(path, {**meta, "task": "no_racing"})
    with pytest.raises(ValueError, match=r"hidden_sizes=\[200, 200\] but this run has hidden_sizes=\[64, 64\]"):
        checkpoint.load_checkpoint(path, {**meta, "hidden_sizes": [64, 64]})


def test_a_new_run_never_overwrites_an_old_one(tmp_path):
    # A run with a checkpoint (one stopped before its first starts afresh: tests/test_checkpoint.py).
    (tmp_path / "episodes.csv").write_text(",".join(EPISODE_FIELDS) + "\n")
    (tmp_path / checkpoint.CHECKPOINT_DIR).mkdir()
    (tmp_path / checkpoint.CHECKPOINT_DIR / "step_0000100.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="already holds a run"):
        train(TrainConfig(), tmp_path)


def test_every_config_field_is_a_flag_with_help():
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    args = parser.parse_args(["--steps", "7", "--no-obstacles", "--hidden-sizes", "8", "8", "--actor-lr", "0.5"])
    config = apply_flags(TrainConfig(), args)
    assert (config.collector.steps, config.env.obstacles, config.network.hidden_sizes) == (7, False, (8, 8))
    assert config.optim.actor_lr == 0.5 and config.optim.critic_lr == 1e-3
    assert all(action.help for action in parser._actions if action.dest != "help")
    with pytest.raises(ValueError, match="optim.batch_size must be >= 1, got 0"):
        apply_flags(TrainConfig(), parser.parse_args(["--batch-size", "0"]))


def test_a_crash_margin_and_training_changes_are_trained_with_and_raced_without():
    import tasks
    from f1tenth_mj.rl.config import EnvConfig

    config = EnvConfig(simulator="kinematic", crash_margin=0.1, start="random", preset_changes={"sim.num_beams": 12},
                       training_changes={"sim.num_obstacles": [5, 5]})
    trained = tasks.load(config.task, **config.task_options())
    raced = tasks.load(config.task, **config.race_options())
    assert trained.physics.sim.config.crash_margin == 0.1 and trained.task.start == "random"
    assert raced.physics.sim.config.crash_margin == 0.0 and raced.task.start == "line"
    assert trained.physics.sim.config.num_obstacles == (5, 5) and raced.physics.sim.config.num_obstacles == (3, 4)
    assert trained.physics.sim.config.num_beams == raced.physics.sim.config.num_beams == 12
    assert config.preset_settings().sim.num_obstacles == (3, 4)  # what evaluation reads as the agent's preset
    with pytest.raises(ValueError, match="unknown preset setting 'bogus'"):
        TrainConfig.from_dict({"env": {"training_changes": {"bogus": 1}}})
    with pytest.raises(ValueError, match="env.crash_margin"):
        TrainConfig.from_dict({"env": {"crash_margin": -0.1}})
