"""The TD3 training loop: drive one episode, store it, train on it, log, checkpoint.

As in the original TD3 code (Fujimoto et al. 2018), the policy is trained after each episode for as many
updates as the episode had steps. Batches are whole episodes, so every checkpoint falls between episodes
and a resumed run continues exactly as the uninterrupted one would have.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path
from typing import Any

import torch
import tqdm
from tensordict import TensorDictBase

from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import TrainConfig
from f1tenth_mj.rl.factories import (
    make_collector,
    make_environment,
    make_loss_module,
    make_optimizers,
    make_replay_buffer,
    make_td3_agent,
    transitions_to_store,
    whole_episodes,
)
from f1tenth_mj.rl.logs import EPISODE_FIELDS, UPDATE_FIELDS, CsvLog, plot_training_curve

RECENT = 100
"""Episodes behind the recent completion rate (progress bar, final summary)."""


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
    }


def episode_row(episode: TensorDictBase, index: int, step: int) -> dict[str, Any]:
    """The episodes.csv row of one collected trajectory, read from its last transition."""
    last = episode["next"][-1]
    return {
        "episode": index,
        "step": step,
        "return": last["episode_reward"].item(),
        "length": last["step_count"].item(),
        "lap_time": last["lap_time"].item(),
        "completed": bool(last["lap_complete"].item() > 0.5),
        "crashed": bool(last["crashed"].item() > 0.5),
        "physics_failure": bool(last["physics_failure"].item() > 0.5),
        "truncated": bool(last["truncated"].item()),
    }


def td3_update(batch, loss, critic_optim, actor_optim, target_updater, update_actor: bool):
    """One TD3 step: critic always; actor and target networks only on delayed steps. Returns the losses."""
    critic_loss, _ = loss.value_loss(batch)
    critic_optim.zero_grad()
    critic_loss.backward()
    critic_optim.step()
    if not update_actor:
        return critic_loss.detach(), None
    actor_loss, _ = loss.actor_loss(batch)
    actor_optim.zero_grad()
    actor_loss.backward()
    actor_optim.step()
    target_updater.step()
    return critic_loss.detach(), actor_loss.detach()


def train(config: TrainConfig, run_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Train (or resume training) into `run_dir`; returns the run summary."""
    started = time.perf_counter()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    episodes_csv, updates_csv = run_dir / "episodes.csv", run_dir / "updates.csv"
    if not resume and (episodes_csv.exists() or checkpoint.checkpoint_steps(run_dir)):
        raise ValueError(f"{run_dir} already holds a run; pass --resume {run_dir} to continue it")
    torch.set_num_threads(1)  # small networks: one thread is fastest and keeps runs reproducible
    torch.manual_seed(config.env.seed)

    state = None
    counters = {"steps": 0, "episodes": 0, "updates": 0}
    if resume:
        resume_step = checkpoint.latest_resumable(run_dir)
        state = checkpoint.load_checkpoint(checkpoint.checkpoint_path(run_dir, resume_step))
        counters = dict(state["counters"])

    env = make_environment(config.env, first_episode=counters["episodes"])
    actor, qvalue, exploration = make_td3_agent(env, config.network, config.optim)
    loss, target_updater = make_loss_module(config.optim, actor, qvalue)
    actor_optim, critic_optim = make_optimizers(config.optim, loss)
    buffer = make_replay_buffer(config.replay_buffer, config.optim.batch_size)
    meta = run_meta(config, env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1])
    if state is not None:
        checkpoint.check_meta(state["meta"], meta, checkpoint.checkpoint_path(run_dir, resume_step))
        loss.load_state_dict(state["loss"])
        actor_optim.load_state_dict(state["actor_optim"])
        critic_optim.load_state_dict(state["critic_optim"])
        checkpoint.restore_replay(buffer, run_dir, resume_step)
    collector = make_collector(config.collector, env, exploration, steps_done=counters["steps"])
    if state is not None:
        # Restored last: building the pieces above draws from torch's generator.
        torch.set_rng_state(state["torch_rng"])
    config.save(run_dir / "config.json")

    episodes_log, updates_log = CsvLog(episodes_csv, EPISODE_FIELDS), CsvLog(updates_csv, UPDATE_FIELDS)
    episodes_log.keep_only(lambda row: int(row["episode"]) < counters["episodes"])
    updates_log.keep_only(lambda row: int(row["step"]) <= counters["steps"])
    recent = collections.deque((r["completed"] == "1" for r in episodes_log.rows()), maxlen=RECENT)

    def save():
        checkpoint.save_checkpoint(
            run_dir,
            counters["steps"],
            {
                "meta": meta,
                "config": config.to_dict(),
                "counters": counters,
                "loss": loss.state_dict(),
                "actor": actor.state_dict(),
                "actor_optim": actor_optim.state_dict(),
                "critic_optim": critic_optim.state_dict(),
                "torch_rng": torch.get_rng_state(),
            },
            checkpoint.replay_state(buffer),
        )
        plot_training_curve(episodes_csv, run_dir / "training_curve.png", config.logging.curve_window, config.env.task)

    every_log, every_checkpoint = config.logging.log_every, config.logging.checkpoint_every
    next_log = (counters["steps"] // every_log + 1) * every_log
    next_checkpoint = (counters["steps"] // every_checkpoint + 1) * every_checkpoint
    critic_losses, actor_losses = [], []
    steps_at_start = counters["steps"]
    bar = tqdm.tqdm(
        total=config.collector.steps,
        initial=counters["steps"],
        unit="step",
        disable=not config.logging.progress_bar,
        dynamic_ncols=True,
    )
    # A resumed run that already has its steps trains no further.
    episodes = whole_episodes(collector) if counters["steps"] < config.collector.steps else ()
    for episode in episodes:
        counters["steps"] += episode.numel()
        episodes_log.append(episode_row(episode, counters["episodes"], counters["steps"]))
        counters["episodes"] += 1
        recent.append(bool(episode["next", "lap_complete"][-1].item() > 0.5))

        buffer.extend(transitions_to_store(episode))
        if counters["steps"] >= config.collector.warmup_steps and len(buffer) >= config.optim.batch_size:
            for _ in range(episode.numel()):
                counters["updates"] += 1
                critic_loss, actor_loss = td3_update(
                    buffer.sample(),
                    loss,
                    critic_optim,
                    actor_optim,
                    target_updater,
                    update_actor=counters["updates"] % config.optim.policy_delay == 0,
                )
                critic_losses.append(critic_loss)
                if actor_loss is not None:
                    actor_losses.append(actor_loss)
            collector.update_policy_weights_()

        done = counters["steps"] >= config.collector.steps
        if counters["steps"] >= next_log or done:
            if critic_losses:
                updates_log.append(
                    {
                        "step": counters["steps"],
                        "updates": counters["updates"],
                        "critic_loss": torch.stack(critic_losses).mean().item(),
                        "actor_loss": torch.stack(actor_losses).mean().item() if actor_losses else float("nan"),
                    }
                )
            critic_losses, actor_losses = [], []
            next_log = (counters["steps"] // every_log + 1) * every_log
        bar.update(episode.numel())
        bar.set_postfix(episodes=counters["episodes"], completion=f"{sum(recent) / len(recent):.2f}", refresh=False)
        if counters["steps"] >= next_checkpoint or done:
            save()
            next_checkpoint = (counters["steps"] // every_checkpoint + 1) * every_checkpoint
        if done:
            break
    bar.close()
    collector.shutdown()

    wall = time.perf_counter() - started
    return {
        "steps": counters["steps"],
        "episodes": counters["episodes"],
        "wall_seconds": round(wall, 2),
        "steps_per_second": round((counters["steps"] - steps_at_start) / wall, 1),
        "last_100_completion": round(sum(recent) / max(len(recent), 1), 3),
    }
