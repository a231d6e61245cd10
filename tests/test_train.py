"""scripts/train.py end to end with tiny overrides (as TorchRL's CI runs its reference scripts), resume, and
checkpoint identity checks."""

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
from f1tenth_mj.rl.config import TrainConfig
from f1tenth_mj.rl.logs import EPISODE_FIELDS, UPDATE_FIELDS
from f1tenth_mj.rl.train import train

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "--task", "cth_mincurve", "--track", "oval_small", "--simulator", "kinematic", "--seed", "3",
    "--warmup-steps", "50", "--checkpoint-every", "50", "--log-every", "50", "--no-progress-bar",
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


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One run of 200 steps in one go, and the same run cut in two by --resume (both legs run alongside it)."""
    root = tmp_path_factory.mktemp("train")
    whole, cut = root / "whole", root / "cut"
    whole_process = _start(*TINY, "--steps", 200, "--out", whole)
    first_leg = _finish(_start(*TINY, "--steps", 100, "--out", cut))
    second_leg = _finish(_start("--steps", 200, "--resume", cut))
    return {"whole": whole, "cut": cut, "summary": _finish(whole_process), "legs": (first_leg, second_leg)}


def test_script_writes_every_file(runs):
    run, summary = runs["whole"], runs["summary"]
    assert set(summary) == {"steps", "episodes", "wall_seconds", "steps_per_second", "last_100_completion"}
    assert summary["steps"] >= 200  # runs end between episodes, the first episode end past --steps
    config = TrainConfig.load(run / "config.json")
    assert (config.env.task, config.collector.steps, config.optim.batch_size) == ("cth_mincurve", 200, 100)
    assert (run / "training_curve.png").stat().st_size > 0

    episodes = _rows(run / "episodes.csv")
    assert tuple(episodes[0]) == EPISODE_FIELDS
    assert [int(r["episode"]) for r in episodes] == list(range(summary["episodes"]))
    assert sum(int(r["length"]) for r in episodes) == int(episodes[-1]["step"]) == summary["steps"]
    for row in episodes:  # every episode ends one way
        outcomes = [row[k] for k in ("completed", "crashed", "physics_failure", "truncated")]
        assert outcomes.count("1") == 1, row
    updates = _rows(run / "updates.csv")
    assert tuple(updates[0]) == UPDATE_FIELDS
    assert all(np.isfinite(float(r["critic_loss"])) for r in updates)

    steps = checkpoint.checkpoint_steps(run)
    assert len(steps) >= 2 and steps[-1] == summary["steps"]
    state = torch.load(checkpoint.checkpoint_path(run, steps[-1]), weights_only=True)
    assert state["counters"]["steps"] == summary["steps"]
    assert state["meta"]["task"] == "cth_mincurve" and state["meta"]["hidden_sizes"] == [200, 200]


def test_trained_policy_drives_from_a_checkpoint(runs):
    run = runs["whole"]
    policy = checkpoint.load_policy(checkpoint.checkpoint_path(run, checkpoint.checkpoint_steps(run)[-1]))
    observation = {key: np.zeros(1, np.float32) for key in ("speed", "steering", "pp_speed", "pp_steering")}
    observation["ranges"] = np.ones(policy.meta["obs_dim"] - 4, np.float32)
    action = policy(observation)
    assert action.shape == (1,) and action.dtype == np.float32 and abs(action[0]) <= 1.0


def test_resumed_run_is_the_uninterrupted_run(runs):
    first_leg, second_leg = runs["legs"]
    assert 100 <= first_leg["steps"] < second_leg["steps"]
    assert second_leg["steps"] == runs["summary"]["steps"]
    # Same seed, same machine: the cut run logs exactly the episodes of the whole one, none lost or twice.
    assert _rows(runs["cut"] / "episodes.csv") == _rows(runs["whole"] / "episodes.csv")
    assert _rows(runs["cut"] / "updates.csv") == _rows(runs["whole"] / "updates.csv")


def test_checkpoint_of_another_task_or_shape_is_refused(runs):
    run = runs["whole"]
    path = checkpoint.checkpoint_path(run, checkpoint.checkpoint_steps(run)[-1])
    meta = checkpoint.load_checkpoint(path)["meta"]
    with pytest.raises(ValueError, match="task='cth_mincurve' but this run has task='no_racing'"):
        checkpoint.load_checkpoint(path, {**meta, "task": "no_racing"})
    with pytest.raises(ValueError, match=r"hidden_sizes=\[200, 200\] but this run has hidden_sizes=\[64, 64\]"):
        checkpoint.load_checkpoint(path, {**meta, "hidden_sizes": [64, 64]})


def test_a_new_run_never_overwrites_an_old_one(runs):
    with pytest.raises(ValueError, match="already holds a run"):
        train(TrainConfig(), runs["whole"])
