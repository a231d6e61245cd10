"""The TD3 training loop of a population: every member steps its task, stores the step, and trains on it.

A population is several agents (seeds, reward signals) that share the algorithm's settings and train in
lock-step in one process: their networks are stacked (`ensemble`), so one call of TorchRL's TD3Loss updates
all of them, and its per-call cost, which dominates at this network size, is paid once per step instead of
once per agent. One agent is a population of one (`train`).

A run starts from freshly drawn networks, or from another run's (`network.init_from`: fine-tuning, e.g. under
a harder crash test or in the other simulator), with fresh optimisers and an empty buffer.

Each step, every member takes one action (uniform, actor-plus-noise or the search oracle during the warm-up,
actor plus noise after it), its transition is stored in its own replay buffer, and once the warm-up is over
every member gets `optim.updates_per_step` critic updates on mini-batches of `optim.batch_size` of its own
transitions (actor and target networks every `optim.policy_delay` of them), whose targets are
`optim.n_step`-step returns, drawn uniformly or (`optim.priority_alpha` > 0) by the critics' last TD errors on them.
With `optim.bc_weight`, each actor update also pulls the actors towards demonstrated actions on a mini-batch
of them (TD3+BC's loss on them): the search oracle's warm-up steps, and with `collector.label_every` the
teacher's labels of the states each member's own actor drives into (DAgger): the oracle's, or a trained actor's
(`collector.teacher`), such as one that reads the privileged observation. With `network.privileged_critic`,
each observation is the policy vector followed by the task's privileged observation (the next squares and the
room beside them), which the critics read whole and the actors cut off: an asymmetric actor-critic, whose
actors race as any other run's; with `network.privileged_actor` the actors read it too, and with
`network.privileged_head` the critics do not, but each actor update also trains a head on the actor's last
hidden layer to predict it (an auxiliary task; the head is saved beside the actor, not in it). With
`network.heads`, a member is several actor-critic heads on one car: the car steps by the median of their actions
(plus the member's noise), and every head stores the car's transition and the teacher's label, then trains on
mini-batches of its own (an ensemble trained within one run's steps, which evaluates as the same median). Each member keeps its
own run folder: config, episodes.csv, updates.csv and checkpoints that evaluate and resume like a single run's.
A checkpoint holds, for its member, everything needed to continue exactly, its running episode included
(replayed from its seeded start on resume).
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import tqdm
from tensordict import TensorDictBase

from f1tenth_mj.planners.modification import mirror_layout
from f1tenth_mj.planners.search import make_oracle
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import ORACLE_TEACHERS, TrainConfig
from f1tenth_mj.rl.ensemble import (
    PrivilegedHead,
    member_actor_state,
    member_loss_state,
    member_optimizer_state,
    stack_loss_states,
    stack_optimizer_states,
)
from f1tenth_mj.rl.exploration import ExplorationNoise
from f1tenth_mj.rl.factories import (
    BUFFER_KEYS,
    make_actor,
    make_optimizers,
    make_population_env,
    make_population_loss,
)
from f1tenth_mj.rl.loggers import log_episode, log_losses, make_logger
from f1tenth_mj.rl.logs import EPISODE_FIELDS, UPDATE_FIELDS, CsvLog, plot_training_curve
from f1tenth_mj.rl.replay import Demonstrations, PopulationReplay, mirror_transitions

log = logging.getLogger(__name__)

RECENT = 100
"""Episodes behind the recent completion rate (progress bar, final summary)."""

# The config sections a population shares: only the environment (task, track, simulator, seed) may differ.
SHARED_SECTIONS = ("collector", "replay_buffer", "network", "optim", "logging")

HEAD_SEED_STRIDE = 1000
"""Head j of a member of seed s draws its networks as a member of seed s + HEAD_SEED_STRIDE * j (head 0 as s)."""


def run_meta(config: TrainConfig, obs_dim: int, action_dim: int) -> dict[str, Any]:
    """The identity a checkpoint of this run carries (task, track, simulator, network shape)."""
    return {
        "task": config.env.task,
        "track": config.env.track,
        "simulator": config.env.simulator,
        "obs_dim": obs_dim,
        "action_dim": action_dim,
        "hidden_sizes": list(config.network.hidden_sizes),
        "activation": config.network.activation,
        "critic_layer_norm": config.network.critic_layer_norm,
        "privileged_critic": config.network.privileged_critic,
        "privileged_actor": config.network.privileged_actor,
        "privileged_head": config.network.privileged_head > 0,
        "heads": config.network.heads,
    }


def check_population(configs: Sequence[TrainConfig]) -> None:
    """Refuse members whose algorithm settings differ (they train as one), naming the first difference."""
    if not configs:
        raise ValueError("a population needs at least one member")
    first = configs[0].to_dict()
    for i, config in enumerate(configs[1:], start=1):
        other = config.to_dict()
        for section in SHARED_SECTIONS:
            for key, value in first[section].items():
                if other[section][key] != value:
                    raise ValueError(
                        f"population members train with one setting: member 0 has {section}.{key}={value!r}, "
                        f"member {i} has {other[section][key]!r}"
                    )


class NonFiniteLoss(ValueError):
    """A member's TD3 loss is NaN or infinite: its update is refused before any parameter moves."""


def _refuse_non_finite(losses: torch.Tensor, which: str) -> None:
    if not bool(torch.isfinite(losses).all()):
        bad = torch.nonzero(~torch.isfinite(losses)).reshape(-1).tolist()
        raise NonFiniteLoss(f"non-finite {which} loss of member(s) {bad}: {losses.tolist()}")


def td3_update(batch: TensorDictBase, loss, critic_optim, actor_optim, target_updater, update_actor: bool,
               demonstrations: TensorDictBase | None = None, bc_weight: float = 0.0,
               head: PrivilegedHead | None = None, head_weight: float = 0.0):
    """One TD3 step of every member: critics always; actors and targets on delayed steps.

    The loss is TD3Loss's per-sample loss (times the batch's "priority_weight", where it has them) averaged over
    each member's batch and summed over members, so each member's gradient is exactly its own mean loss's.
    With bc_weight, the actor's is TD3+BC's on `demonstrations` (members, batch): -Q / mean|Q| plus bc_weight
    times the squared distance of its actions to theirs (-Q / mean|Q| alone while there are none, None). With a
    privileged `head` (in actor_optim), the actor's loss adds head_weight times the head's error in predicting the
    batch's privileged entries.
    Returns the members' critic and actor losses (members,) and each sample's |TD error| (members, batch), the
    larger of the twin critics'.
    """
    critic_loss, metadata = loss.value_loss(batch)
    critic_loss = critic_loss.mean(-1)
    td_error = metadata["td_error"].detach().max(0).values.sqrt()
    _refuse_non_finite(critic_loss, "critic")
    critic_optim.zero_grad()
    critic_loss.sum().backward()
    critic_optim.step()
    if not update_actor:
        return critic_loss.detach(), None, td_error
    actor_loss = loss.actor_loss(batch)[0]
    if bc_weight:
        # -Q over the batch's mean |Q|: the reward signal's scale cancels, so bc_weight weighs the same against it.
        actor_loss = actor_loss / actor_loss.abs().mean(-1, keepdim=True).detach()
    actor_loss = actor_loss.mean(-1)
    clone = bool(bc_weight) and demonstrations is not None
    if clone or head is not None:
        with loss.actor_network_params.to_module(loss.actor_network):
            if clone:
                cloned = loss.actor_network(demonstrations.select("observation"))["action"]
                actor_loss = actor_loss + bc_weight * (cloned - demonstrations["action"]).pow(2).sum(-1).mean(-1)
            if head is not None:
                actor_loss = actor_loss + head_weight * head.loss(loss.actor_network, batch["observation"])
    _refuse_non_finite(actor_loss, "actor")
    actor_optim.zero_grad()
    actor_loss.sum().backward()
    actor_optim.step()
    target_updater.step()
    return critic_loss.detach(), actor_loss.detach(), td_error


def _resume_step(run_dirs: Sequence[Path], resume: bool) -> int | None:
    """Checks (and makes) every member's folder: the one step they all resume from, or None to start at step 0."""
    steps = {d: checkpoint.prepare_run_dir(d, resume) for d in run_dirs}
    if len(set(steps.values())) == 1:
        return next(iter(steps.values()))
    # A member lost its newest pair (damaged, or the population was cut while saving): all go back to the
    # newest step every member still holds whole.
    common = None if None in steps.values() else min(steps.values())
    holding = common is not None and all(
        checkpoint.checkpoint_path(d, common).is_file() and checkpoint.replay_path(d, common).is_file() for d in run_dirs
    )
    if not holding:
        listed = ", ".join(f"{d}: {s}" for d, s in steps.items())
        raise ValueError(f"a population resumes from one step, but its members hold no common checkpoint ({listed})")
    log.warning(f"members' newest checkpoints differ ({sorted(set(steps.values()))}): every member resumes from step {common}")
    return common


def episode_row(index: int, step: int, episode_return: float, length: int, status: dict[str, float], truncated: bool):
    """The episodes.csv row of a finished episode, from its last step's status entries."""
    return {
        "episode": index,
        "step": step,
        "return": episode_return,
        "length": length,
        "lap_time": status["lap_time"],
        "completed": status["lap_complete"] > 0.5,
        "crashed": status["crashed"] > 0.5,
        "physics_failure": status["physics_failure"] > 0.5,
        "truncated": truncated,
    }


def train(config: TrainConfig, run_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Train (or resume training) one agent into `run_dir`; returns the run summary."""
    return train_population([config], [run_dir], resume=resume)[0]


def train_population(configs: Sequence[TrainConfig], run_dirs: Sequence[Path], resume: bool = False) -> list[dict[str, Any]]:
    """Train (or resume) the members `configs` together, member k into run_dirs[k]; returns each member's summary."""
    started = time.perf_counter()
    check_population(configs)
    run_dirs = [Path(d) for d in run_dirs]
    if len(run_dirs) != len(configs) or len(set(d.resolve() for d in run_dirs)) != len(run_dirs):
        raise ValueError(f"a population needs one distinct run folder per member, got {[str(d) for d in run_dirs]}")
    resume_step = _resume_step(run_dirs, resume)
    torch.set_num_threads(1)  # small networks: one thread is fastest and keeps runs reproducible
    shared, members = configs[0], len(configs)
    seeds = [c.env.seed for c in configs]
    heads = shared.network.heads
    # Network i is head i % heads of member i // heads: a member's observation, label and transition go to each.
    of_member = torch.arange(members).repeat_interleave(heads)
    network_seeds = [seed + HEAD_SEED_STRIDE * j for seed in seeds for j in range(heads)]

    states = None
    counters = {"steps": 0, "updates": 0, "episodes": [0] * members}
    if resume_step is not None:
        states = [checkpoint.load_checkpoint(checkpoint.checkpoint_path(d, resume_step)) for d in run_dirs]
        counters = {
            "steps": resume_step,
            "updates": states[0]["counters"]["updates"],
            "episodes": [s["counters"]["episodes"] for s in states],
        }

    env = make_population_env([c.env for c in configs], first_episodes=counters["episodes"],
                              privileged=shared.network.privileged)
    obs_dim, action_dim = env.policy_dim, env.action_spec.shape[-1]
    mirror = mirror_layout(obs_dim)
    label_every = shared.collector.label_every
    teachers = []  # each member's labeller: its policy vector -> action
    if shared.collector.teacher not in ORACLE_TEACHERS and label_every:
        teachers = [
            checkpoint.load_teacher(shared.collector.teacher, c.env.task, c.env.seed, member, obs_dim, action_dim).act
            for c, member in zip(configs, env.envs)
        ]
    elif shared.collector.warmup_policy == "search" or label_every:
        # The oracle reads its task's state, not the vector it is handed.
        oracle = shared.collector.teacher + ("_in_sight" if shared.collector.oracle_in_sight else "")
        teachers = [make_oracle(oracle, member, margin=shared.collector.oracle_margin) for member in env.envs]
    loss, target_updater = make_population_loss(shared.optim, shared.network, network_seeds, obs_dim, action_dim)
    actor = loss.actor_network  # shares its parameters with the loss: every update shows in it
    single_actor = make_actor(obs_dim, action_dim, shared.network)  # the layout a member's actor is saved in
    head = PrivilegedHead(network_seeds, shared.network) if shared.network.privileged_head else None
    actor_optim, critic_optim = make_optimizers(shared.optim, loss, head)
    capacity = min(shared.replay_buffer.buffer_size, shared.collector.steps)
    buffer = PopulationReplay(len(network_seeds), capacity, seed=seeds[0], priority_alpha=shared.optim.priority_alpha)
    demonstrations = Demonstrations(len(network_seeds))
    noise = ExplorationNoise(
        shared.optim.exploration_kind, shared.optim.exploration_noise, seeds, action_dim,
        hold=shared.optim.exploration_hold, theta=shared.optim.exploration_theta,
        spread=shared.optim.exploration_spread, final=shared.optim.exploration_final, steps=shared.collector.steps,
    )  # fmt: skip
    metas = [run_meta(c, obs_dim, action_dim) for c in configs]
    if states is None and shared.network.init_from:
        # Another run's networks, of this shape, on any task, track or simulator: a fine-tuning's start.
        shape = ("obs_dim", "action_dim", "hidden_sizes", "activation", "privileged_critic", "privileged_actor",
                 "privileged_head", "heads")
        starts = [
            checkpoint.load_checkpoint(checkpoint.member_checkpoint(shared.network.init_from, c.env.task, c.env.seed),
                                       {key: metas[k][key] for key in shape})
            for k, c in enumerate(configs)
        ]  # fmt: skip
        parts = [part for start in starts for part in checkpoint.head_states(start)]
        loss.load_state_dict(stack_loss_states([part["loss"] for part in parts]))
        if head is not None:
            head.load_state_dict(stack_loss_states([part["privileged_head"] for part in parts]))
    torch.manual_seed(seeds[0])  # TD3Loss's target smoothing noise
    if states is None:
        td = env.reset()
        noise.reset(range(members))
    else:
        saved = []
        for k, (state, run_dir) in enumerate(zip(states, run_dirs)):
            checkpoint.check_meta(state["meta"], metas[k], checkpoint.checkpoint_path(run_dir, resume_step))
            saved += [checkpoint.restore_member_replay(buffer, range(k * heads, (k + 1) * heads), run_dir, resume_step)] * heads
            if state["counters"].get("demonstrations", 0) and saved[-1] is None:
                raise ValueError(f"{checkpoint.replay_path(run_dir, resume_step)} was saved before demonstrations were "
                                 "kept beside the replay: its behaviour cloning cannot resume; train the run anew")
            noise.load_member_state(k, state["noise"])
            env.restore(k, state["episode"])
        demonstrations.load_members(saved)
        parts = [part for state in states for part in checkpoint.head_states(state)]
        loss.load_state_dict(stack_loss_states([part["loss"] for part in parts]))
        if head is not None:
            head.load_state_dict(stack_loss_states([part["privileged_head"] for part in parts]))
        actor_optim.load_state_dict(stack_optimizer_states([part["actor_optim"] for part in parts], axis=0))
        critic_optim.load_state_dict(stack_optimizer_states([part["critic_optim"] for part in parts], axis=1))
        buffer.set_generator_state(states[0]["replay_rng"])
        torch.set_rng_state(states[0]["torch_rng"])
        td = env.current()
    for config, run_dir in zip(configs, run_dirs):
        config.save(run_dir / "config.json")

    loggers = [make_logger(shared.logging, d) for d in run_dirs]
    episodes_logs = [CsvLog(d / "episodes.csv", EPISODE_FIELDS) for d in run_dirs]
    updates_logs = [CsvLog(d / "updates.csv", UPDATE_FIELDS) for d in run_dirs]
    for k in range(members):
        episodes_logs[k].keep_only(lambda row, k=k: int(row["episode"]) < counters["episodes"][k])
        # A row of a run's last step that is not on the log grid is redone: its losses carry on in the checkpoint.
        updates_logs[k].keep_only(lambda row: int(row["step"]) <= counters["steps"] and int(row["step"]) % shared.logging.log_every == 0)
    recent = [collections.deque((r["completed"] == "1" for r in log.rows()), maxlen=RECENT) for log in episodes_logs]
    running_return = np.zeros(members) if states is None else np.array([s["episode"]["return"] for s in states])
    running_length = np.array([len(env.episode_actions[k]) for k in range(members)])

    def save():
        loss_state, actor_optim_state, critic_optim_state = loss.state_dict(), actor_optim.state_dict(), critic_optim.state_dict()
        pending_critic = torch.stack(critic_losses) if critic_losses else torch.zeros(0, len(network_seeds))
        pending_actor = torch.stack(actor_losses) if actor_losses else torch.zeros(0, len(network_seeds))

        def head_state(network: int) -> dict[str, Any]:
            return {
                "loss": member_loss_state(loss_state, network),
                "actor": member_actor_state(loss, network, single_actor),
                **({"privileged_head": member_loss_state(head.state_dict(), network)} if head is not None else {}),
                "actor_optim": member_optimizer_state(actor_optim_state, network, axis=0),
                "critic_optim": member_optimizer_state(critic_optim_state, network, axis=1),
                "pending_losses": {"critic": pending_critic[:, network], "actor": pending_actor[:, network]},
            }

        for k, run_dir in enumerate(run_dirs):
            episode = env.member_state(k)
            episode["return"] = float(running_return[k])
            networks = [head_state(network) for network in range(k * heads, (k + 1) * heads)]
            state = {
                "meta": metas[k],
                "config": configs[k].to_dict(),
                "counters": {"steps": counters["steps"], "updates": counters["updates"], "episodes": counters["episodes"][k],
                             "demonstrations": len(demonstrations)},
                "population": {"runs": [str(d) for d in run_dirs], "member": k},
                **(networks[0] if heads == 1 else {"heads": networks}),
                "torch_rng": torch.get_rng_state(),
                "replay_rng": buffer.generator_state(),
                "noise": noise.member_state(k),
                "episode": episode,
            }
            # Every head of a member holds the same transitions and labels: one copy is saved.
            replay = {**buffer.member_state(k * heads), "demonstrations": demonstrations.member_state(k * heads)}
            checkpoint.save_checkpoint(run_dir, counters["steps"], state, replay)
            plot_training_curve(run_dir / "episodes.csv", run_dir / "training_curve.png", shared.logging.curve_window, configs[k].env.task)

    total, warmup = shared.collector.steps, shared.collector.warmup_steps
    every_log, every_checkpoint = shared.logging.log_every, shared.logging.checkpoint_every
    critic_losses, actor_losses = [], []
    if states is not None:
        critic_losses = list(torch.stack([part["pending_losses"]["critic"] for part in parts], dim=1))
        actor_losses = list(torch.stack([part["pending_losses"]["actor"] for part in parts], dim=1))
    steps_at_start = counters["steps"]
    bar = tqdm.tqdm(total=total, initial=counters["steps"], unit="step", disable=not shared.logging.progress_bar, dynamic_ncols=True)
    while counters["steps"] < total:
        searching = counters["steps"] < warmup and shared.collector.warmup_policy == "search"
        labelling = label_every and counters["steps"] >= warmup and (counters["steps"] - warmup) % label_every == 0
        if searching or labelling:
            vectors = td["observation"][:, :obs_dim].numpy()
            labels = np.stack([teacher(vector) for teacher, vector in zip(teachers, vectors)])
            demonstrations.add(td["observation"][of_member], torch.as_tensor(labels, dtype=torch.float32)[of_member])
        with torch.no_grad():
            if searching:
                action = labels
            elif counters["steps"] < warmup and shared.collector.warmup_policy == "uniform":
                action = noise.uniform()
            else:
                greedy = actor(td.select("observation")[of_member].unsqueeze(1))["action"].squeeze(1).numpy()
                greedy = np.median(greedy.reshape(members, heads, -1), axis=1)  # checkpoint.MedianPolicy's
                action = np.clip(greedy + noise.sample(), -1.0, 1.0)
        td["action"] = torch.as_tensor(action, dtype=torch.float32)
        td, td_next = env.step_and_maybe_reset(td)
        counters["steps"] += 1
        after = td["next"]
        buffer.extend(td.select(*BUFFER_KEYS)[of_member], keep=(after["physics_failure"].reshape(-1) < 0.5)[of_member])

        running_return += after["reward"].reshape(-1).numpy()
        running_length += 1
        for k in torch.nonzero(after["done"].reshape(-1)).reshape(-1).tolist():
            status = {key: float(after[key][k, 0]) for key in ("lap_time", "lap_complete", "crashed", "physics_failure")}
            truncated = bool(after["truncated"][k, 0])
            row = episode_row(counters["episodes"][k], counters["steps"], float(running_return[k]), int(running_length[k]), status, truncated)
            episodes_logs[k].append(row)
            recent[k].append(row["completed"])
            log_episode(loggers[k], row, sum(recent[k]) / len(recent[k]))
            counters["episodes"][k] += 1
            running_return[k], running_length[k] = 0.0, 0
            noise.reset([k], counters["steps"])
        td = td_next
        bar.update(1)
        if after["done"].any():
            bar.set_postfix(completion=f"{np.mean([sum(r) / max(len(r), 1) for r in recent]):.2f}", refresh=False)
        if counters["steps"] >= warmup and int(buffer.sizes.min()) >= shared.optim.batch_size:
            beta = shared.optim.priority_beta + (1 - shared.optim.priority_beta) * counters["steps"] / total
            for _ in range(shared.optim.updates_per_step):
                counters["updates"] += 1
                update_actor = counters["updates"] % shared.optim.policy_delay == 0
                batch = buffer.sample(shared.optim.batch_size, shared.optim.n_step, shared.optim.gamma, beta)
                if shared.optim.mirror_share:
                    batch = mirror_transitions(batch, shared.optim.mirror_share, *mirror, buffer.generator)
                cloned = None
                # Updates begin on the step the first label is taken, after it: with several updates a step the
                # first actor update can come before any label, and goes without the clone's loss.
                if shared.optim.bc_weight and update_actor and len(demonstrations):
                    cloned = demonstrations.sample(shared.optim.batch_size, buffer.generator)
                try:
                    critic_loss, actor_loss, td_error = td3_update(
                        batch, loss, critic_optim, actor_optim, target_updater, update_actor,
                        demonstrations=cloned, bc_weight=shared.optim.bc_weight,
                        head=head, head_weight=shared.network.privileged_head,
                    )  # fmt: skip
                except NonFiniteLoss as error:
                    raise NonFiniteLoss(f"{error} ({', '.join(str(d) for d in run_dirs)}) at step {counters['steps']}; "
                                        "training stops, its last checkpoint is intact") from None
                if buffer.prioritized:
                    buffer.update_priorities(batch["index"], td_error)
                critic_losses.append(critic_loss)
                if actor_loss is not None:
                    actor_losses.append(actor_loss)
        done = counters["steps"] >= total
        if counters["steps"] % every_log == 0 or done:
            if critic_losses:
                # A member's losses: its heads' mean.
                critic_mean = torch.stack(critic_losses).reshape(-1, members, heads).mean((0, 2))
                actor_mean = (torch.stack(actor_losses).reshape(-1, members, heads).mean((0, 2)) if actor_losses
                              else torch.full((members,), float("nan")))
                for k, log in enumerate(updates_logs):
                    row = {
                        "step": counters["steps"],
                        "updates": counters["updates"],
                        "critic_loss": critic_mean[k].item(),
                        "actor_loss": actor_mean[k].item(),
                    }
                    log.append(row)
                    log_losses(loggers[k], row)
            if counters["steps"] % every_log == 0:
                critic_losses, actor_losses = [], []
        if counters["steps"] % every_checkpoint == 0 or done:
            save()
            for logger in loggers:
                logger.flush()
    bar.close()
    for logger in loggers:
        logger.close()

    wall = time.perf_counter() - started
    summaries = []
    for k in range(members):
        summaries.append(
            {
                "steps": counters["steps"],
                "episodes": counters["episodes"][k],
                "wall_seconds": round(wall, 2),
                "steps_per_second": round((counters["steps"] - steps_at_start) / wall, 1),
                "last_100_completion": round(sum(recent[k]) / max(len(recent[k]), 1), 3),
            }
        )
    return summaries
