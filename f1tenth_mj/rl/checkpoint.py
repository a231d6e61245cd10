"""Checkpoints of a training run, and the trained policy read back from one.

A run folder holds `checkpoints/step_<N>.pt` (networks, target networks, optimisers, counters, torch's
random state; an agent of several heads keeps each head's networks under "heads"; small, one kept per
checkpoint) and `checkpoints/replay_<N>.pt` (the replay buffer and the search oracle's demonstrations, kept for
the two newest checkpoints). Both hold tensors and plain types only,
so they load with `torch.load(weights_only=True)`. Each file is written to a temporary file and renamed, the
step file after its replay buffer, and the previous pair stays until the new one is complete: a resume starts
from the newest pair that reads back whole, and says so when that is not the newest.
"""

from __future__ import annotations

import logging
import pickle
import re
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from f1tenth_mj import files
from f1tenth_mj.planners.modification import policy_vector
from f1tenth_mj.rl.config import ENSEMBLE_SEPARATOR, NetworkConfig
from f1tenth_mj.rl.ensemble import make_population_critic
from f1tenth_mj.rl.factories import make_actor

log = logging.getLogger(__name__)

CHECKPOINT_DIR = "checkpoints"
KEEP_REPLAYS = 2
"""Replay buffers kept: the newest checkpoint's and the previous one's, to fall back on."""
DAMAGED = ".damaged"
"""Suffix a checkpoint file gets when a resume finds it cut short or corrupt (kept, never deleted)."""
_STEP_FILE = re.compile(r"step_(\d+)\.pt")

# The run identity a checkpoint must match to be resumed or evaluated as this run.
META_KEYS = ("task", "track", "simulator", "obs_dim", "action_dim", "hidden_sizes", "activation", "privileged_critic",
             "privileged_actor", "privileged_head", "heads")
META_DEFAULTS = {"privileged_critic": False, "privileged_actor": False, "privileged_head": False, "heads": 1}
"""What a checkpoint written before a META_KEY existed had for it."""


def checkpoint_path(run_dir: Path, step: int) -> Path:
    """Where the checkpoint taken at `step` lives."""
    return Path(run_dir) / CHECKPOINT_DIR / f"step_{step:07d}.pt"


def replay_path(run_dir: Path, step: int) -> Path:
    """Where the replay buffer saved with the checkpoint at `step` lives."""
    return Path(run_dir) / CHECKPOINT_DIR / f"replay_{step:07d}.pt"


def _atomic_save(obj: Any, path: Path) -> None:
    """torch.save through a temporary file, so an interruption never leaves half a file."""
    with files.replacing(path) as tmp:
        torch.save(obj, tmp)


def save_checkpoint(run_dir: Path, step: int, state: dict[str, Any], replay_state: dict[str, Any]) -> Path:
    """Write the checkpoint and replay buffer of `step`; then only the KEEP_REPLAYS newest replay buffers stay."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    _atomic_save(replay_state, replay_path(run_dir, step))
    path = checkpoint_path(run_dir, step)
    _atomic_save(state, path)
    keep = {replay_path(run_dir, s) for s in _paired_steps(run_dir)[-KEEP_REPLAYS:]}
    for old in folder.glob("replay_*.pt"):
        if old not in keep:
            old.unlink()
    return path


def checkpoint_steps(run_dir: Path) -> list[int]:
    """Steps of the checkpoints in a run folder, ascending."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    matches = (_STEP_FILE.fullmatch(p.name) for p in folder.glob("step_*.pt"))
    return sorted(int(m.group(1)) for m in matches if m)


def _paired_steps(run_dir: Path) -> list[int]:
    return [s for s in checkpoint_steps(run_dir) if replay_path(run_dir, s).is_file()]


def damage(path: Path) -> str | None:
    """Why a checkpoint file cannot be read back whole (cut short, a corrupt byte), or None when it is intact."""
    try:
        with zipfile.ZipFile(path) as archive:  # torch.save writes a zip archive with a CRC per entry
            bad = archive.testzip()
    except (OSError, zipfile.BadZipFile, EOFError) as error:
        return str(error) or type(error).__name__
    return None if bad is None else f"entry {bad} fails its checksum"


def latest_resumable(run_dir: Path) -> int:
    """Step of the newest checkpoint that reads back whole with its replay buffer. A damaged newer pair is renamed
    `*.damaged` (kept, out of the way of the run's next checkpoints) and the fallback is logged."""
    run_dir = Path(run_dir)
    steps = _paired_steps(run_dir)
    for step in reversed(steps):
        paths = (checkpoint_path(run_dir, step), replay_path(run_dir, step))
        problems = [f"{p.name} ({reason})" for p in paths if (reason := damage(p)) is not None]
        if not problems:
            if step != steps[-1]:
                log.warning(f"{run_dir}: resuming from the intact checkpoint of step {step}")
            return step
        for path in paths:
            path.rename(path.with_name(path.name + DAMAGED))
        log.warning(f"{run_dir}: checkpoint of step {step} is damaged, kept as *{DAMAGED}: {'; '.join(problems)}")
    folder = run_dir / CHECKPOINT_DIR
    if steps:
        raise ValueError(f"no intact checkpoint (step_N.pt with replay_N.pt) left in {folder}")
    raise ValueError(f"no resumable checkpoint (step_N.pt with replay_N.pt) in {folder}")


def prepare_run_dir(run_dir: Path, resume: bool) -> int | None:
    """Checks (and makes) a training run's folder: the step to resume from, or None to start at step 0.

    A run stopped before its first checkpoint was complete holds nothing to continue: `--out` and `--resume`
    both start it afresh (its logs are emptied), saying so. A folder that ever held a checkpoint file (a step,
    a replay buffer, a damaged one) is only ever resumed.
    """
    run_dir = Path(run_dir)
    folder = run_dir / CHECKPOINT_DIR
    saved = sorted(p.name for p in folder.glob("*") if not p.name.startswith(".")) if folder.is_dir() else []
    if resume:
        if not run_dir.is_dir():
            raise ValueError(f"cannot resume {run_dir}: no such folder")
        if saved:
            return latest_resumable(run_dir)
        log.warning(f"{run_dir} has no checkpoint yet (stopped before its first): starting its run at step 0")
        return None
    if saved:
        raise ValueError(f"{run_dir} already holds a run ({folder} holds {saved[-1]}); "
                         f"pass --resume {run_dir} to continue it")
    if (run_dir / "episodes.csv").exists():
        log.warning(f"{run_dir} holds a run stopped before its first checkpoint: starting afresh in its place")
    run_dir.mkdir(parents=True, exist_ok=True)
    return None


def check_meta(saved: Mapping[str, Any], expected: Mapping[str, Any], path: Path) -> None:
    """Refuse a checkpoint of another task, track, simulator or network shape, naming both values. Only the
    META_KEYS that `expected` holds are compared (a run folder's config.json does not know obs_dim)."""
    for key in META_KEYS:
        value = saved.get(key, META_DEFAULTS.get(key))
        if key in expected and value != expected[key]:
            raise ValueError(f"checkpoint {path} has {key}={value!r} but this run has {key}={expected[key]!r}")


def member_checkpoint(source: str, task: str, seed: int, setting: str = "network.init_from") -> Path:
    """The checkpoint named by a RUN_DIR:STEP (the value of `setting`) for a member of this task and seed: the
    run's, or in a population's folder, the run of the member's own task and seed."""
    folder, _, step = source.rpartition(":")
    run = Path(folder)
    if (run / task / f"seed_{seed}" / "config.json").is_file():
        run = run / task / f"seed_{seed}"
    path = checkpoint_path(run, int(step))
    if not path.is_file():
        raise ValueError(f"{setting} {source!r}: no checkpoint {path}")
    return path


def load_checkpoint(path: Path, expected_meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read a checkpoint (weights only), refusing a damaged one or one whose identity differs from `expected_meta`."""
    try:
        state = torch.load(path, weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
        raise ValueError(f"checkpoint {path} cannot be read: {error}") from None
    if not isinstance(state, dict) or not isinstance(state.get("meta"), dict):
        raise ValueError(f"{path} is not a checkpoint of this project (no meta)")
    if expected_meta is not None:
        check_meta(state["meta"], expected_meta, path)
    return state


def head_states(state: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The networks' part of a checkpoint (loss, actor, optimisers, pending losses), head by head: an agent of
    several heads (network.heads) keeps each head's under "heads", one of one head at the top level."""
    return list(state["heads"]) if "heads" in state else [state]


def restore_member_replay(buffer, members: range, run_dir: Path, step: int) -> dict[str, Any] | None:
    """Refill the parts `members` of a PopulationReplay (an agent's heads: one each) from the buffer saved with the
    checkpoint at `step` (weights only, read once); returns the demonstrations saved beside it
    (`replay.Demonstrations.member_state`)."""
    state = torch.load(replay_path(run_dir, step), weights_only=True)
    for member in members:
        buffer.load_member_state(member, state)
    return state.get("demonstrations")


class Policy:
    """A trained actor as a plain function of a task observation: observation dict -> action (1,) float32. An
    actor that reads the privileged observation (network.privileged_actor) is first bound to the task it drives."""

    def __init__(self, actor: torch.nn.Module, meta: Mapping[str, Any]):
        self.actor = actor.eval()
        self.meta = dict(meta)
        self._privileged: Callable[[], np.ndarray] | None = None

    @property
    def privileged(self) -> bool:
        """Whether the actor reads the task's privileged observation beside the policy vector."""
        return bool(self.meta.get("privileged_actor", False))

    def bind(self, env) -> None:
        """Read the privileged observation of `env` (a dm_control Environment of a RacingTask) at every call."""
        self._privileged = lambda: env.task.privileged_observation(env.physics)

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.act(policy_vector(observation))

    def act(self, vector: np.ndarray) -> np.ndarray:
        """The action for a policy vector (planners.modification.policy_vector of an observation)."""
        if vector.shape != (self.meta["obs_dim"],):
            raise ValueError(f"observation has {vector.size} values, the policy expects {self.meta['obs_dim']}")
        if self.privileged:
            if self._privileged is None:
                raise ValueError("this actor reads the task's privileged observation: bind it to the task it drives "
                                 "(Policy.bind) before it acts")
            vector = np.concatenate([vector, self._privileged()])
        with torch.no_grad():
            out = self.actor(TensorDict(observation=torch.from_numpy(vector)))
        return out["action"].numpy().astype(np.float32)


def _load_for_acting(path: Path, expected_meta: Mapping[str, Any] | None) -> tuple[dict, dict, NetworkConfig]:
    """A checkpoint read to drive a task (load_checkpoint), its meta and its networks' shape. Sets torch to one
    thread: a 2 x 200 network on one observation only pays for more (and evaluation workers share the cores)."""
    torch.set_num_threads(1)
    state = load_checkpoint(path, expected_meta)
    meta = state["meta"]
    # Checkpoints written before the option existed have critics without layer norm.
    return state, meta, NetworkConfig(hidden_sizes=tuple(meta["hidden_sizes"]), activation=meta["activation"],
                                      critic_layer_norm=meta.get("critic_layer_norm", False),
                                      privileged_critic=meta.get("privileged_critic", False),
                                      privileged_actor=meta.get("privileged_actor", False))


class CriticPolicy:
    """A diagnostic policy: the action among `candidates` evenly spaced in [-1, 1] that the run's twin critics
    value most (the larger of min(Q1, Q2)), the actor unused. Whether the critic knows better than the actor it
    trained: if this policy completes more laps than the actor, the actor is what falls short."""

    privileged = False
    """Its critics read the policy vector alone (load_critic_policy refuses privileged ones)."""

    def __init__(self, critic: torch.nn.Module, meta: Mapping[str, Any], candidates: int = 81):
        if candidates < 2:
            raise ValueError(f"a critic policy needs at least 2 candidate actions, got {candidates}")
        self.critic = critic.eval()
        self.meta = dict(meta)
        self.actions = torch.linspace(-1.0, 1.0, candidates).reshape(1, -1, 1).expand(2, -1, meta["action_dim"])

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.act(policy_vector(observation))

    def act(self, vector: np.ndarray) -> np.ndarray:
        """The critics' best candidate action for a policy vector."""
        vector = torch.from_numpy(vector)
        observations = vector.expand(*self.actions.shape[:2], vector.numel())
        with torch.no_grad():
            values = self.critic(TensorDict(action=self.actions, observation=observations))["state_action_value"]
        best = values.min(dim=0).values.reshape(-1).argmax()
        return self.actions[0, best].numpy().astype(np.float32)


def load_critic_policy(path: Path, expected_meta: Mapping[str, Any] | None = None, candidates: int = 81) -> CriticPolicy:
    """The CriticPolicy of a checkpoint file (identity checked as load_checkpoint): its twin critics, stacked as
    the population networks stack members."""
    state, meta, network = _load_for_acting(path, expected_meta)
    if meta.get("heads", 1) > 1:
        raise ValueError(f"checkpoint {path} has {meta['heads']} heads, each with its own critics: a critic policy "
                         "reads one pair; evaluate its actors")
    if network.privileged:
        raise ValueError(f"checkpoint {path} has privileged critics, which read what no evaluation gives them: "
                         "its critics cannot act; evaluate its actor")
    critic = make_population_critic(2, meta["obs_dim"], meta["action_dim"], network)
    prefix = "qvalue_network_params."
    critic.load_state_dict({key[len(prefix):]: value for key, value in state["loss"].items() if key.startswith(prefix)})
    return CriticPolicy(critic, meta, candidates)


def _heads_policy(meta: Mapping[str, Any], actors: list[torch.nn.Module]):
    """One head's actor as a Policy, several heads' as the MedianPolicy they drive their car by in training."""
    policies = [Policy(actor, meta) for actor in actors]
    return policies[0] if len(policies) == 1 else MedianPolicy(policies)


def load_policy(path: Path, expected_meta: Mapping[str, Any] | None = None) -> Policy | MedianPolicy:
    """The deterministic actor of a checkpoint file, ready to drive a task (identity checked as load_checkpoint);
    an agent of several heads, the median of theirs."""
    state, meta, network = _load_for_acting(path, expected_meta)
    actors = []
    for head in head_states(state):
        actor = make_actor(meta["obs_dim"], meta["action_dim"], network)
        actor.load_state_dict(head["actor"])
        actors.append(actor)
    return _heads_policy(meta, actors)


def load_target_policy(path: Path, expected_meta: Mapping[str, Any] | None = None) -> Policy | MedianPolicy:
    """A diagnostic policy: the checkpoint's target actor (TD3's Polyak average of its actor, `tau` per update)
    where its actor would drive (the median of its heads' target actors); whether an averaged actor races better
    than the latest one."""
    state, meta, network = _load_for_acting(path, expected_meta)
    prefix = "target_actor_network_params."
    actors = []
    for head in head_states(state):
        actor = make_actor(meta["obs_dim"], meta["action_dim"], network)
        target = [value for key, value in head["loss"].items() if key.startswith(prefix) and key.endswith((".weight", ".bias"))]
        # A population member's layers are stored as the stacked networks hold them, weight (in, out) and bias
        # (1, out), in the actor's layer order (their names depend on what reads the observation first).
        linears = [module for module in actor.modules() if isinstance(module, torch.nn.Linear)]
        with torch.no_grad():
            for linear, weight, bias in zip(linears, target[0::2], target[1::2], strict=True):
                linear.weight.copy_(weight.T)
                linear.bias.copy_(bias.reshape(-1))
        actors.append(actor)
    return _heads_policy(meta, actors)


class MedianPolicy:
    """Several trained actors as one agent: the median of their actions (the median keeps the side most of them
    pass a square on, where a mean could steer between two of them into it). Policy's interface, the first
    member's meta; members that read the privileged observation are bound with it."""

    def __init__(self, policies):
        self.policies = list(policies)
        self.meta = self.policies[0].meta

    @property
    def privileged(self) -> bool:
        """Whether a member reads the task's privileged observation (bind before acting)."""
        return any(policy.privileged for policy in self.policies)

    def bind(self, env) -> None:
        """Bind every member that reads the privileged observation to the task `env` it drives."""
        for policy in self.policies:
            if policy.privileged:
                policy.bind(env)

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.act(policy_vector(observation))

    def act(self, vector: np.ndarray) -> np.ndarray:
        """The median of the members' actions for a policy vector."""
        return np.median([policy.act(vector) for policy in self.policies], axis=0).astype(np.float32)


def teacher_checkpoints(source: str, task: str, seed: int) -> list[Path]:
    """The checkpoint of each actor collector.teacher names for a member of this task and seed: one RUN_DIR:STEP,
    or several joined by `+` (member_checkpoint each)."""
    return [member_checkpoint(part, task, seed, "collector.teacher") for part in source.split(ENSEMBLE_SEPARATOR)]


def load_teacher(source: str, task: str, seed: int, env, obs_dim: int, action_dim: int) -> Policy | MedianPolicy:
    """The actor of collector.teacher's RUN_DIR:STEP for a member of this task and seed (member_checkpoint), or
    the median of several joined by `+` (an ensemble teacher, say every seed of a variant), bound to the member's
    task `env` if it reads the privileged observation; refused unless each reads and acts as this run's actor."""
    teachers = []
    for path in teacher_checkpoints(source, task, seed):
        teacher = load_policy(path)
        shape = (teacher.meta["obs_dim"], teacher.meta["action_dim"])
        if shape != (obs_dim, action_dim):
            raise ValueError(f"collector.teacher {source!r}: {path} reads {shape[0]} policy entries and acts with "
                             f"{shape[1]}; this run's actor reads {obs_dim} and acts with {action_dim}")
        teachers.append(teacher)
    teacher = teachers[0] if len(teachers) == 1 else MedianPolicy(teachers)
    if teacher.privileged:
        teacher.bind(env)
    return teacher
