"""The agents the benchmarks evaluate alike, by name: `pure_pursuit` (the task's path follower), `follow_the_gap`,
`search` (an oracle that knows the obstacles: planners.search; `search_in_sight` knows those within the range
finder's reach; `search_fine` and `search_fine_in_sight` the same, choosing among finer corrections), or a
training run directory, optionally
`RUN_DIR:CHECKPOINT`, whose actor drives the modification planner deterministically, or an ensemble of runs
`RUN_DIR[:CHECKPOINT]+RUN_DIR[:CHECKPOINT]+...`, which drives by the median of its actors' actions (runs of one
task and environment, say several seeds of a variant: the median keeps the side most of them pass a square on,
where a mean could steer between two of them into it). Every agent acts at the planner rate (every
`SimConfig.planner_every` control steps).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from f1tenth_mj.planners.follow_the_gap import FollowTheGap
from f1tenth_mj.planners.modification import POLICY_KEYS, ModificationPlanner
from f1tenth_mj.planners.search import ORACLES
from f1tenth_mj.presets import Preset
from f1tenth_mj.rl.config import ENSEMBLE_SEPARATOR, EnvConfig
from f1tenth_mj.sim.base import SimConfig, SimState

BASELINES = ("pure_pursuit", "follow_the_gap")
"""Agent names that need no training run."""
ACTING = ("actor", "critic", "target")
"""How a trained agent picks its action: by its actor, or (diagnostics) by its twin critics' best of 81 actions or
by its target actor (TD3's Polyak average of the actor)."""


def run_track(run_dir, track: str) -> str:
    """A run's track (its config.json's) as load_course takes it from the working directory: a protocol's runs
    name their map relative to the results folder (the nearest folder above the run with a protocol.json), other
    runs as train.py was given it. A relative path stays relative (results name no absolute paths)."""
    if Path(track).suffix not in (".yaml", ".yml") or Path(track).is_absolute():
        return track
    root = next((folder for folder in Path(run_dir).resolve().parents if (folder / "protocol.json").is_file()), None)
    return track if root is None else os.path.relpath(root / track)


class Baseline:
    """A baseline in the modification planner's seat of a task: it drives with its own references whatever the
    action. `pure_pursuit` is the task's path follower unmodified (the trained agents' own follower, at its
    speed), `follow_the_gap` the Follow-the-Gap method on the range readings."""

    def __init__(self, name: str, planner: ModificationPlanner):
        if name not in BASELINES:
            raise ValueError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
        self.params = planner.params
        self.follow, self.observe = planner.follow, planner.observe
        self._gap = FollowTheGap(planner.config, planner.params) if name == "follow_the_gap" else None

    def references(self, follower_refs, action, state: SimState) -> tuple[float, float]:
        """The baseline's (speed, steering) references for this state; the action is ignored."""
        speed, steering = follower_refs if self._gap is None else self._gap(state)
        return float(speed), float(steering)


def beams_read(meta: dict) -> int:
    """The range-finder beams an actor reads, from its checkpoint's meta (every other input is one value)."""
    return meta["obs_dim"] - (len(POLICY_KEYS) - 1)


ENSEMBLE_SHARED = ("task", "track", "simulator", "preset", "preset_changes", "speed_rule", "num_beams")
"""The settings of config.json's env that an ensemble's members must share: what they race in."""


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """A parsed agent name: a baseline, a run directory with an optional checkpoint, or an ensemble of those."""

    name: str
    """As given on the command line."""
    run_dir: Path | None = None
    """Training run directory, None for a baseline (an ensemble's first run: its task and environment)."""
    checkpoint: str | None = None
    """Checkpoint file of the run (None: its final one)."""
    others: tuple["AgentSpec", ...] = ()
    """An ensemble's other runs; empty for one run or a baseline."""

    @classmethod
    def parse(cls, text: str) -> "AgentSpec":
        """`pure_pursuit`, `follow_the_gap`, `search`, `RUN_DIR`, `RUN_DIR:CHECKPOINT`, or runs joined by `+`."""
        if text in BASELINES + ORACLES:
            return cls(text)
        if ENSEMBLE_SEPARATOR in text:
            first, *others = [cls.parse(part) for part in text.split(ENSEMBLE_SEPARATOR)]
            if first.run_dir is None or any(other.run_dir is None for other in others):
                raise ValueError(f"ensemble {text!r}: every member must be a training run, not a baseline or oracle")
            shared = {key: first.env().get(key) for key in ENSEMBLE_SHARED}
            for other in others:
                env = other.env()
                for key, value in shared.items():
                    if env.get(key) != value:
                        raise ValueError(f"ensemble {text!r}: {other.run_dir} has {key} {env.get(key)!r}, "
                                         f"{first.run_dir} {value!r}")
            return dataclasses.replace(first, name=text, others=tuple(others))
        run_dir, _, checkpoint = text.partition(":")
        if not (Path(run_dir) / "config.json").is_file():
            raise ValueError(
                f"unknown agent {text!r}: not one of {', '.join(BASELINES + ORACLES)}, and {run_dir!r} is not a "
                "training run directory (no config.json)"
            )
        return cls(text, Path(run_dir), checkpoint or None)

    def _config(self) -> dict:
        """The run's config.json, refused (naming it) unless it holds a run's identity."""
        path = self.run_dir / "config.json"
        try:
            config = json.loads(path.read_text())
            env, network = config["env"], config["network"]
            env["task"], env["track"], env["simulator"], network["hidden_sizes"], network["activation"]  # noqa: B018
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{path} is not a training run's config ({type(error).__name__}: {error})") from None
        return config

    def run_meta(self) -> dict:
        """The identity config.json gives the run, which its checkpoints must carry (task, track, simulator, network)."""
        config = self._config()
        env, network = config["env"], config["network"]
        return dict(task=env["task"], track=env["track"], simulator=env["simulator"],
                    hidden_sizes=list(network["hidden_sizes"]), activation=network["activation"])

    @property
    def privileged(self) -> bool:
        """Whether the run's critics read a privileged observation (with a privileged critic or actor)."""
        network = self._config()["network"]
        return bool(network.get("privileged_critic", False) or network.get("privileged_actor", False))

    def track(self) -> str:
        """The run's track as load_course takes it from the working directory (run_track)."""
        return run_track(self.run_dir, self.run_meta()["track"])

    @property
    def task(self) -> str:
        """The task a run trained on, or the baseline's name."""
        return self.name if self.run_dir is None else self.run_meta()["task"]

    def checkpoint_file(self) -> Path:
        """The run's checkpoint: the one named (step number or file name), else the newest."""
        from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only for trained agents)

        if self.checkpoint is None:
            steps = checkpoint.checkpoint_steps(self.run_dir)
            if not steps:
                raise ValueError(f"training run {self.run_dir} has no checkpoints yet")
            return checkpoint.checkpoint_path(self.run_dir, steps[-1])
        if self.checkpoint.isdigit():
            path = checkpoint.checkpoint_path(self.run_dir, int(self.checkpoint))
        else:
            path = self.run_dir / checkpoint.CHECKPOINT_DIR / self.checkpoint
        if not path.is_file():
            raise ValueError(f"no checkpoint {self.checkpoint!r} in {self.run_dir}: {path} does not exist")
        return path

    def env(self) -> dict:
        """The env section of the run's config.json ({} for a baseline)."""
        return {} if self.run_dir is None else self._config()["env"]

    def preset(self) -> Preset:
        """The preset the agent trained under, with its run's changes (the testbed for a baseline or a run from
        before presets)."""
        return EnvConfig(**self.env()).preset_settings()

    def sim_config(self) -> SimConfig:
        """The simulator settings the agent expects: its preset's, reading as many beams as it was trained with."""
        config = self.preset().sim
        if self.run_dir is None:
            return config
        from f1tenth_mj.rl import checkpoint  # noqa: PLC0415

        meta = checkpoint.load_checkpoint(self.checkpoint_file(), self.run_meta())["meta"]
        return dataclasses.replace(config, num_beams=beams_read(meta))

    def policy(self, act_by: str = "actor"):
        """The run's deterministic actor, driving a task from its observations (checkpoint.Policy); with
        act_by="critic" its twin critics' best action instead (checkpoint.CriticPolicy), with act_by="target" its
        target actor (diagnostics). An ensemble's: the median of its members' (checkpoint.MedianPolicy)."""
        from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only for trained agents)

        if act_by not in ACTING:
            raise ValueError(f"unknown act_by {act_by!r}; choose one of {', '.join(ACTING)}")
        load = {"actor": checkpoint.load_policy, "critic": checkpoint.load_critic_policy,
                "target": checkpoint.load_target_policy}[act_by]
        policy = load(self.checkpoint_file(), self.run_meta())
        if not self.others:
            return policy
        return checkpoint.MedianPolicy([policy, *(other.policy(act_by) for other in self.others)])

    def check(self) -> None:
        """Fails unless the agent can be built: a readable checkpoint of this very run (its own meta against
        config.json), so that a foreign checkpoint is never evaluated under the run's name; every member's too."""
        if self.run_dir is not None:
            self.sim_config()
        for other in self.others:
            other.check()
