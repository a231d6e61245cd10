"""Checkpoints of a training run, and the trained policy read back from one.

A run folder holds `checkpoints/step_<N>.pt` (networks, target networks, optimisers, counters, torch's
random state; small, one kept per checkpoint) and `checkpoints/replay_<N>.pt` (the replay buffer, only the
newest kept). Both hold tensors and plain types only, so they load with `torch.load(weights_only=True)`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from f1tenth_mj.planners.modification import POLICY_KEYS
from f1tenth_mj.rl.config import NetworkConfig
from f1tenth_mj.rl.factories import make_actor

CHECKPOINT_DIR = "checkpoints"
_STEP_FILE = re.compile(r"step_(\d+)\.pt")

# The run identity a checkpoint must match to be resumed or evaluated as this run.
META_KEYS = ("task", "track", "simulator", "obs_dim", "action_dim", "hidden_sizes", "activation")


def checkpoint_path(run_dir: Path, step: int) -> Path:
    """Where the checkpoint taken at `step` lives."""
    return Path(run_dir) / CHECKPOINT_DIR / f"step_{step:07d}.pt"


def replay_path(run_dir: Path, step: int) -> Path:
    """Where the replay buffer saved with the checkpoint at `step` lives."""
    return Path(run_dir) / CHECKPOINT_DIR / f"replay_{step:07d}.pt"


def _atomic_save(obj: Any, path: Path) -> None:
    """torch.save through a temporary file, so an interruption never leaves half a file."""
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_checkpoint(run_dir: Path, step: int, state: dict[str, Any], replay_state: dict[str, Any]) -> Path:
    """Write the checkpoint and replay buffer of `step`; older replay buffers are removed afterwards."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    _atomic_save(replay_state, replay_path(run_dir, step))
    path = checkpoint_path(run_dir, step)
    _atomic_save(state, path)
    for old in folder.glob("replay_*.pt"):
        if old != replay_path(run_dir, step):
            old.unlink()
    return path


def checkpoint_steps(run_dir: Path) -> list[int]:
    """Steps of the checkpoints in a run folder, ascending."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    matches = (_STEP_FILE.fullmatch(p.name) for p in folder.glob("step_*.pt"))
    return sorted(int(m.group(1)) for m in matches if m)


def latest_resumable(run_dir: Path) -> int:
    """Step of the newest checkpoint that has its replay buffer beside it."""
    steps = [s for s in checkpoint_steps(run_dir) if replay_path(run_dir, s).is_file()]
    if not steps:
        raise ValueError(f"no resumable checkpoint (step_N.pt with replay_N.pt) in {Path(run_dir) / CHECKPOINT_DIR}")
    return steps[-1]


def check_meta(saved: Mapping[str, Any], expected: Mapping[str, Any], path: Path) -> None:
    """Refuse a checkpoint of another task, track, simulator or network shape, naming both values."""
    for key in META_KEYS:
        if saved.get(key) != expected.get(key):
            raise ValueError(
                f"checkpoint {path} has {key}={saved.get(key)!r} but this run has {key}={expected.get(key)!r}"
            )


def load_checkpoint(path: Path, expected_meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read a checkpoint (weights only), refusing one whose identity differs from `expected_meta`."""
    state = torch.load(path, weights_only=True)
    if expected_meta is not None:
        check_meta(state["meta"], expected_meta, path)
    return state


def restore_member_replay(buffer, member: int, run_dir: Path, step: int) -> None:
    """Refill member's part of a PopulationReplay from the buffer saved with the checkpoint at `step` (weights only)."""
    buffer.load_member_state(member, torch.load(replay_path(run_dir, step), weights_only=True))


class Policy:
    """A trained actor as a plain function of a task observation: observation dict -> action (1,) float32."""

    def __init__(self, actor: torch.nn.Module, meta: Mapping[str, Any]):
        self.actor = actor.eval()
        self.meta = dict(meta)

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        vector = np.concatenate([np.asarray(observation[k], np.float32).ravel() for k in POLICY_KEYS])
        if vector.shape != (self.meta["obs_dim"],):
            raise ValueError(f"observation has {vector.size} values, the policy expects {self.meta['obs_dim']}")
        with torch.no_grad():
            out = self.actor(TensorDict(observation=torch.from_numpy(vector)))
        return out["action"].numpy().astype(np.float32)


def load_policy(path: Path) -> Policy:
    """The deterministic actor of a checkpoint file, ready to drive a task."""
    state = load_checkpoint(path)
    meta = state["meta"]
    network = NetworkConfig(hidden_sizes=tuple(meta["hidden_sizes"]), activation=meta["activation"])
    actor = make_actor(meta["obs_dim"], meta["action_dim"], network)
    actor.load_state_dict(state["actor"])
    return Policy(actor, meta)
