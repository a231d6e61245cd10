"""How fast training runs: env steps per second of the real training loop, and the cost of one TD3 update.

`plain_update_ms` is the floor: the same TD3 update (twin critics, target smoothing, delayed actor, soft
targets, fused Adam) of one agent or a population, written in plain PyTorch on the loop's stacked networks,
without TorchRL's TensorDict machinery.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import time
import queue
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

import tasks
from f1tenth_mj.processes import exit_with_parent

from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, NetworkConfig, OptimConfig, TrainConfig
from f1tenth_mj.rl.ensemble import EnsembleMLP
from f1tenth_mj.rl.factories import make_optimizers, make_population_loss
from f1tenth_mj.rl.train import td3_update, train_population

OBS_DIM, ACTION_DIM = 14, 1


def _timed(fn) -> tuple[float, float]:
    """(wall, CPU) seconds of fn()."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _configs(simulator: str, track: str, members: Sequence[tuple[str, int]], steps: int, warmup: int) -> list[TrainConfig]:
    """Training configs of members given as (task, seed), with no checkpoint inside the measurement."""
    return [
        TrainConfig(
            env=EnvConfig(task=task, track=track, simulator=simulator, seed=seed),
            collector=CollectorConfig(steps=steps, warmup_steps=warmup),
            logging=LoggingConfig(checkpoint_every=10 * steps, progress_bar=False),
        )
        for task, seed in members
    ]


def _warm_up(config: TrainConfig, folder: Path) -> None:
    """A two-step run that pays the one-off costs (track planning, imports) outside a measurement."""
    train_population([TrainConfig(env=config.env, collector=CollectorConfig(steps=2, warmup_steps=1),
                                  logging=config.logging)], [folder])  # fmt: skip


def training_speed(simulator: str, track: str, members: int, steps: int, warmup: int = 100) -> dict[str, float]:
    """Agent steps per second (wall and CPU) of `members` agents trained together for `steps` steps each."""
    configs = _configs(simulator, track, [("cth_mincurve", seed) for seed in range(members)], steps, warmup)
    with tempfile.TemporaryDirectory() as tmp:
        dirs = [Path(tmp) / f"member_{k}" for k in range(members)]
        _warm_up(configs[0], Path(tmp) / "warm")
        wall, cpu = _timed(lambda: train_population(configs, dirs))
    return {"wall": members * steps / wall, "cpu": members * steps / cpu}


def _protocol_worker(configs: list[TrainConfig], barrier, results) -> None:
    """One worker of protocol_speed: warm up, wait for the others, train its population, report (start, end)."""
    exit_with_parent()  # a benchmark stopped outright must not leave its populations training
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        _warm_up(configs[0], Path(tmp) / "warm")
        barrier.wait()
        start = time.time()
        train_population(configs, [Path(tmp) / f"member_{k}" for k in range(len(configs))])
        results.put((start, time.time()))


def protocol_speed(track: str, seeds: int, workers: int, steps: int, warmup: int = 100) -> dict[str, float]:
    """Agent steps per second of the protocol's kinematic runs (every task x `seeds` seeds) trained as
    `reproduce.py` trains them: one population per worker process, the workers at once."""
    members = [(task, seed) for task in tasks.ALL_TASKS for seed in range(seeds)]
    configs = _configs("kinematic", track, members, steps, warmup)
    parts = [configs[i::workers] for i in range(min(workers, len(configs)))]
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(len(parts)), context.Queue()
    processes = [context.Process(target=_protocol_worker, args=(part, barrier, results)) for part in parts]
    for process in processes:
        process.start()
    spans = []
    try:
        while len(spans) < len(processes):
            try:
                spans.append(results.get(timeout=1.0))
            except queue.Empty:
                failed = [p.exitcode for p in processes if p.exitcode not in (None, 0)]
                if failed:  # the others would wait at the barrier for ever
                    raise RuntimeError(f"a protocol speed worker failed (exit code {failed[0]})") from None
    finally:
        for process in processes:
            if len(spans) < len(processes):
                process.terminate()
            process.join()
    wall = max(end for _, end in spans) - min(start for start, _ in spans)
    return {"wall": len(configs) * steps / wall, "members": len(configs), "workers": len(parts)}


def _batch(members: int, batch_size: int) -> TensorDict:
    done = torch.rand(members, batch_size, 1) < 0.02
    return TensorDict(
        {
            "observation": torch.rand(members, batch_size, OBS_DIM),
            "action": torch.rand(members, batch_size, ACTION_DIM) * 2 - 1,
            "next": {
                "observation": torch.rand(members, batch_size, OBS_DIM),
                "reward": torch.randn(members, batch_size, 1),
                "done": done,
                "terminated": done,
                "truncated": torch.zeros_like(done),
            },
        },
        batch_size=[members, batch_size],
    )


def update_ms(members: int, repeats: int = 200) -> float:
    """CPU milliseconds of one TD3 update of a population (the training loop's td3_update), actor every second."""
    optim, network = OptimConfig(), NetworkConfig()
    loss, updater = make_population_loss(optim, network, list(range(members)), OBS_DIM, ACTION_DIM)
    actor_optim, critic_optim = make_optimizers(optim, loss)
    batches = [_batch(members, optim.batch_size) for _ in range(8)]
    return _update_cpu_ms(
        lambda i: td3_update(batches[i % 8], loss, critic_optim, actor_optim, updater, update_actor=i % 2 == 1), repeats
    )


def _update_cpu_ms(update, repeats: int) -> float:
    """CPU milliseconds per call of update(i), i counting the calls, after 10 warm-up calls."""

    def run(n):
        for i in range(n):
            update(i)

    run(10)
    _, cpu = _timed(lambda: run(repeats))
    return 1e3 * cpu / repeats


def _first_copy(net: EnsembleMLP, x: torch.Tensor, members: int) -> torch.Tensor:
    """The first `members` of a stacked network's members on x: the twin critics' first copy alone."""
    return torch.func.functional_call(net, {name: p[:members] for name, p in net.named_parameters()}, (x,))


def plain_update_ms(members: int = 1, repeats: int = 200) -> float:
    """CPU milliseconds of the same TD3 update of `members` agents in plain PyTorch: the floor of the update's cost.

    The networks are stacked as the training loop's (`ensemble.EnsembleMLP`, the twin critics as 2 x members of
    them), with fused Adam and without TorchRL's TensorDict machinery; the actor's loss reads the first critic
    alone, as TD3 defines it.
    """
    optim, network = OptimConfig(), NetworkConfig()
    actor, target_actor = (EnsembleMLP(members, OBS_DIM, ACTION_DIM, network) for _ in range(2))
    critics, target_critics = (EnsembleMLP(2 * members, OBS_DIM + ACTION_DIM, 1, network) for _ in range(2))
    target_actor.load_state_dict(actor.state_dict())
    target_critics.load_state_dict(critics.state_dict())
    actor_optim = torch.optim.Adam(actor.parameters(), lr=optim.actor_lr, fused=True)
    critic_optim = torch.optim.Adam(critics.parameters(), lr=optim.critic_lr, fused=True)
    batches = [_batch(members, optim.batch_size) for _ in range(8)]

    def twin_q(net, action, observation):  # (2, members, batch, 1)
        return net(torch.cat([action, observation], -1).repeat(2, 1, 1)).unflatten(0, (2, members))

    def update(batch, update_actor):
        obs, action, nxt = batch["observation"], batch["action"], batch["next"]
        with torch.no_grad():
            noise = (torch.randn_like(action) * optim.policy_noise).clamp(-optim.noise_clip, optim.noise_clip)
            next_action = (torch.tanh(target_actor(nxt["observation"])) + noise).clamp(-1, 1)
            next_q = twin_q(target_critics, next_action, nxt["observation"]).min(0).values
            target = nxt["reward"] + optim.gamma * (~nxt["terminated"]) * next_q
        critic_loss = ((twin_q(critics, action, obs) - target) ** 2).mean((2, 3)).sum()
        critic_optim.zero_grad()
        critic_loss.backward()
        critic_optim.step()
        if update_actor:
            actor_loss = -_first_copy(critics, torch.cat([torch.tanh(actor(obs)), obs], -1), members).mean((1, 2)).sum()
            actor_optim.zero_grad()
            actor_loss.backward()
            actor_optim.step()
            with torch.no_grad():
                for net, target_net in ((actor, target_actor), (critics, target_critics)):
                    torch._foreach_lerp_(list(target_net.parameters()), list(net.parameters()), optim.tau)

    return _update_cpu_ms(lambda i: update(batches[i % 8], i % 2 == 1), repeats)


PROTOCOL_STEPS = 100_000
"""Steps per run of the paper's protocol: what protocol_kinematic_minutes is estimated for."""


def training_benchmark(track: str, steps: int, population: int, protocol_seeds: int = 3, workers: int = 2) -> dict[str, Any]:
    """Every figure of scripts/bench_train.py (speed_table's "training" rows), each with the load it ran under."""
    torch.set_num_threads(1)
    out: dict[str, Any] = {"benchmark": "training", "track": track, "steps_per_run": steps, "population": population}
    loads: dict[str, float] = {}

    def measure(key: str, figures: dict[str, float]) -> None:
        out[key], out[f"{key}_cpu"] = round(figures["wall"], 1), round(figures["cpu"], 1)
        loads[key] = round(os.getloadavg()[0], 2)

    measure("train_kinematic_steps_per_s", training_speed("kinematic", track, 1, steps))
    measure("train_mujoco_steps_per_s", training_speed("mujoco", track, 1, steps))
    measure("population_agent_steps_per_s", training_speed("kinematic", track, population, steps))
    protocol = protocol_speed(track, protocol_seeds, workers, steps)
    out["protocol_agent_steps_per_s"] = round(protocol["wall"], 1)
    out["protocol_runs"], out["protocol_workers"] = protocol["members"], protocol["workers"]
    out["protocol_kinematic_minutes"] = round(protocol["members"] * PROTOCOL_STEPS / protocol["wall"] / 60, 1)
    loads["protocol_agent_steps_per_s"] = round(os.getloadavg()[0], 2)
    out["update_ms"] = round(update_ms(1), 3)
    out["population_update_ms"] = round(update_ms(population), 3)
    out["plain_update_ms"] = round(plain_update_ms(), 3)
    out["plain_population_update_ms"] = round(plain_update_ms(population), 3)
    # Updates are timed on the CPU clock only: the table's wall column shows the same figure.
    for key, ms, members in (("updates_per_s", out["update_ms"], 1),
                             ("population_updates_per_s", out["population_update_ms"], population),
                             ("plain_updates_per_s", out["plain_update_ms"], 1),
                             ("plain_population_updates_per_s", out["plain_population_update_ms"], population)):  # fmt: skip
        out[key] = out[f"{key}_cpu"] = round(1e3 * members / ms, 1)
        loads[key] = round(os.getloadavg()[0], 2)
    out.update(loads=loads, cpus=os.cpu_count())
    return out
