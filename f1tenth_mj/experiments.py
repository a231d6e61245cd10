"""The paper's protocol end to end: train every reward signal with several seeds, benchmark the agents beside
pure pursuit and Follow-the-Gap in both simulators, and write the results folder.

Every stage is resumable: a finished training run or evaluation is read back from disk, an unfinished run
continues from its last checkpoint. Independent runs go to parallel processes.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import shutil
from pathlib import Path

import numpy as np

import tasks as suite
from f1tenth_mj.evaluation import benchmark, plots, tables
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import TrainConfig
from f1tenth_mj.rl.logs import plot_training_curve
from f1tenth_mj.rl.train import train
from f1tenth_mj.sim2real.transfer import transfer_matrix

BASELINES = {False: "pure_pursuit", True: "follow_the_gap"}
"""The paper's baseline of each benchmark (by obstacles on/off)."""


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What to train and how to benchmark it."""

    track: str
    """Built-in track name or map YAML path."""
    tasks: tuple[str, ...] = suite.ALL_TASKS
    """Reward signals to train."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds of every task."""
    simulators: tuple[str, ...] = suite.SIMULATORS
    """Simulators to train and evaluate in."""
    steps: int = 100_000
    """Training steps per run (the paper's)."""
    warmup_steps: int = 1_000
    """Random-action steps at the start of each run."""
    laps_no_obstacles: int = 10
    """Episodes of Benchmark 1 per agent (deterministic agents repeat themselves without obstacles)."""
    laps_obstacles: int = 1000
    """Episodes of Benchmark 2 per agent (the paper's 1000)."""
    workers: int = 2
    """Parallel processes."""
    seed: int = 0
    """Seed of the evaluation episodes' obstacles."""

    @classmethod
    def quick(cls, track: str = "oval_small") -> "Protocol":
        """A small version that runs in minutes: one seed, few steps, few laps."""
        return cls(track=track, seeds=(0,), steps=1_000, warmup_steps=300, laps_no_obstacles=2, laps_obstacles=10)

    def __post_init__(self):
        unknown = [t for t in self.tasks if t not in suite.ALL_TASKS]
        if unknown:
            raise ValueError(f"unknown tasks {unknown}; registered: {', '.join(suite.ALL_TASKS)}")
        bad = [s for s in self.simulators if s not in suite.SIMULATORS]
        if bad:
            raise ValueError(f"unknown simulators {bad}; choose from {', '.join(suite.SIMULATORS)}")
        if self.steps < 1 or self.laps_no_obstacles < 1 or self.laps_obstacles < 1 or not self.seeds:
            raise ValueError(f"steps, laps and seeds must be positive: {self}")


@dataclasses.dataclass(frozen=True)
class Run:
    """One training run of the protocol."""

    task: str
    seed: int
    simulator: str
    directory: Path


def runs(protocol: Protocol, out: Path) -> list[Run]:
    """Every training run of the protocol, in a fixed order."""
    return [
        Run(task, seed, sim, out / "runs" / sim / task / f"seed{seed}")
        for sim in protocol.simulators for task in protocol.tasks for seed in protocol.seeds
    ]


def train_run(protocol: Protocol, run: Run) -> dict:
    """Trains one run to its steps, continuing from its last checkpoint when it has one."""
    config = TrainConfig()
    config.env.task, config.env.track, config.env.simulator, config.env.seed = (
        run.task, protocol.track, run.simulator, run.seed)
    config.collector.steps, config.collector.warmup_steps = protocol.steps, protocol.warmup_steps
    config.logging.progress_bar = False
    # Short runs still checkpoint a few times, so an interrupted protocol loses little.
    config.logging.checkpoint_every = min(config.logging.checkpoint_every, max(1_000, protocol.steps // 5))
    resumable = any(checkpoint.replay_path(run.directory, s).is_file() for s in checkpoint.checkpoint_steps(run.directory))
    if run.directory.exists() and not resumable:
        shutil.rmtree(run.directory)  # interrupted before its first checkpoint: nothing to keep
    return train(config, run.directory, resume=resumable)


def train_all(protocol: Protocol, out: Path, log=print) -> None:
    """Trains every run, `protocol.workers` at a time."""
    todo = runs(protocol, out)
    if protocol.workers == 1:
        for run in todo:
            log(f"trained {run.simulator}/{run.task}/seed{run.seed}: {json.dumps(train_run(protocol, run))}")
        return
    context = multiprocessing.get_context("spawn")  # a fresh interpreter per worker: no inherited threads
    with concurrent.futures.ProcessPoolExecutor(protocol.workers, context) as pool:
        futures = {pool.submit(train_run, protocol, run): run for run in todo}
        for future in concurrent.futures.as_completed(futures):
            run, summary = futures[future], future.result()
            log(f"trained {run.simulator}/{run.task}/seed{run.seed}: {json.dumps(summary)}")


def evaluate_agent(protocol: Protocol, agent: str, simulator: str, obstacles: bool, out: Path) -> list[benchmark.Episode]:
    """The episodes of one agent on one benchmark, read back from `out` when already evaluated."""
    path = out / "episodes.json"
    if path.is_file():
        return [benchmark.Episode(**row) for row in json.loads(path.read_text())]
    laps = protocol.laps_obstacles if obstacles else protocol.laps_no_obstacles
    setup = benchmark.Setup(agent, protocol.track, simulator, obstacles, protocol.seed)
    episodes = benchmark.evaluate(setup, laps, protocol.workers)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([dataclasses.asdict(e) for e in episodes]))
    return episodes


def _mean_std(values) -> tuple[float | None, float | None]:
    values = [v for v in values if v is not None]
    return (round(float(np.mean(values)), 3), round(float(np.std(values)), 3)) if values else (None, None)


def seed_table(protocol: Protocol, results: dict, simulator: str, obstacles: bool) -> list[dict]:
    """One row per agent of a benchmark: lap time and completion as mean and spread over seeds."""
    paper = tables.is_paper_track(protocol.track)
    rows = []
    for agent in [BASELINES[obstacles], *protocol.tasks]:
        summaries = [benchmark.summarize(eps) for eps in results[(agent, simulator, obstacles)]]
        time_mean, time_std = _mean_std([s["mean_laptime_s"] for s in summaries])
        done_mean, done_std = _mean_std([100.0 * s["completion_rate"] for s in summaries])
        row = {
            "Vehicle/Reward Name": tables.row_name(agent),
            "Avg. time (s)": time_mean, "Time spread over seeds (s)": time_std,
            "% Complete": done_mean, "Completion spread over seeds (%)": done_std,
            "Seeds": len(summaries), "Laps per seed": summaries[0]["laps"],
        }
        if paper:
            row["Paper avg. time (s)"], row["Paper % Complete"] = tables.PAPER_RESULTS[obstacles].get(
                tables.row_name(agent), (None, None))
        rows.append(row)
    return rows


def reproduce(protocol: Protocol, out: Path, log=print) -> dict:
    """Runs the whole protocol into `out` and returns its summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "protocol.json").write_text(json.dumps(dataclasses.asdict(protocol), indent=2) + "\n")
    train_all(protocol, out, log)
    trained = runs(protocol, out)

    # results[(agent, simulator, obstacles)] = one list of episodes per seed (one list for a baseline).
    results: dict[tuple[str, str, bool], list[list[benchmark.Episode]]] = {}
    for simulator in protocol.simulators:
        for obstacles in (False, True):
            bench = "benchmark2" if obstacles else "benchmark1"
            baseline = BASELINES[obstacles]
            results[(baseline, simulator, obstacles)] = [
                evaluate_agent(protocol, baseline, simulator, obstacles, out / "eval" / simulator / bench / baseline)]
            for task in protocol.tasks:
                results[(task, simulator, obstacles)] = [
                    evaluate_agent(protocol, str(r.directory), simulator, obstacles,
                                   out / "eval" / simulator / bench / task / f"seed{r.seed}")
                    for r in trained if r.task == task and r.simulator == simulator]
            log(f"evaluated {simulator} {bench}")

    summary = {"track": protocol.track, "tables": {}}
    for simulator in protocol.simulators:
        for obstacles in (False, True):
            name = f"{simulator}_{'benchmark2' if obstacles else 'benchmark1'}"
            rows = seed_table(protocol, results, simulator, obstacles)
            title = (f"{'Benchmark 2 (random obstacles)' if obstacles else 'Benchmark 1 (no obstacles)'} on "
                     f"{Path(protocol.track).stem}, {simulator} simulator")
            (out / f"{name}.md").write_text(tables.to_markdown(rows, title))
            tables.write_csv(rows, out / f"{name}.csv")
            summary["tables"][name] = rows

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    for run in trained:
        if run.seed == protocol.seeds[0]:
            plot_training_curve(run.directory / "episodes.csv", figures / f"training_{run.simulator}_{run.task}.png",
                                title=f"{tables.row_name(run.task)} ({run.simulator})")
            for obstacles in (False, True):
                evaluator = benchmark.Evaluator(benchmark.Setup(str(run.directory), protocol.track, run.simulator,
                                                                obstacles, protocol.seed))
                reference = getattr(evaluator.course, "mincurve" if "mincurve" in run.task else "centerline").line
                ax = plots.plot_trajectory(evaluator.course.track, evaluator.trajectory(0), reference,
                                           evaluator.config.obstacle_size,
                                           title=f"{tables.row_name(run.task)} ({run.simulator}"
                                                 f"{', obstacles' if obstacles else ''})")
                plots.save(ax, figures / f"trajectory_{run.simulator}_{run.task}_{'obstacles' if obstacles else 'clear'}.png")

    # Every agent also races in the simulators it did not train in: the sim-to-sim transfer.
    episodes, homes = {}, {}
    for run in trained:
        agent = str(run.directory)
        homes[agent] = run.simulator
        for simulator in suite.SIMULATORS:
            episodes[(agent, simulator)] = evaluate_agent(
                protocol, agent, simulator, True,
                out / "eval" / simulator / "benchmark2" / run.task / f"seed{run.seed}"
                if simulator == run.simulator else
                out / "eval" / "transfer" / f"{run.simulator}_to_{simulator}" / run.task / f"seed{run.seed}")
    cells = transfer_matrix(episodes, homes)
    (out / "transfer.md").write_text(tables.to_markdown(cells, "Sim-to-sim transfer (Benchmark 2)"))
    tables.write_csv(cells, out / "transfer.csv")
    summary["transfer"] = cells

    task = best_task(summary["tables"][f"{protocol.simulators[0]}_benchmark2"], protocol.tasks)
    if task is not None:
        from f1tenth_mj.render import render_episode  # needs a GL context: imported only to make the video

        run = next(r for r in trained if r.task == task and r.seed == protocol.seeds[0])
        setup = benchmark.Setup(str(run.directory), protocol.track, run.simulator, True, protocol.seed)
        render_episode(benchmark.Evaluator(setup), out / "best_agent.mp4", camera="both", rays=True, raceline=True)
        summary["video"] = {"file": "best_agent.mp4", "task": task, "simulator": run.simulator, "seed": run.seed}
    (out / "README.md").write_text(results_readme(protocol, summary))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def fastest_task(rows: list[dict], task_names) -> str | None:
    """The task with the lowest mean lap time among those completing at least half their laps."""
    by_name = {tables.row_name(t): t for t in task_names}
    candidates = [r for r in rows if r["Vehicle/Reward Name"] in by_name and r["Avg. time (s)"] is not None
                  and (r["% Complete"] or 0) >= 50]
    if not candidates:
        return None
    return by_name[min(candidates, key=lambda r: r["Avg. time (s)"])["Vehicle/Reward Name"]]


def best_task(rows: list[dict], task_names) -> str | None:
    """The task that completes the most laps, the faster one of equals: the one worth a video."""
    by_name = {tables.row_name(t): t for t in task_names}
    candidates = [r for r in rows if r["Vehicle/Reward Name"] in by_name and r["Avg. time (s)"] is not None]
    if not candidates:
        return None
    best = min(candidates, key=lambda r: (-(r["% Complete"] or 0), r["Avg. time (s)"]))
    return by_name[best["Vehicle/Reward Name"]]


def _verdict(ours: bool, paper: bool | None) -> str:
    if paper is None:
        return "yes" if ours else "no"
    return f"{'yes' if ours else 'no'} (paper: {'yes' if paper else 'no'}; {'agrees' if ours == paper else 'differs'})"


def _findings(rows: list[dict], task_names, obstacles: bool, paper: bool) -> list[str]:
    by_task = {t: next(r for r in rows if r["Vehicle/Reward Name"] == tables.row_name(t)) for t in task_names}
    time = {t: r["Avg. time (s)"] for t, r in by_task.items()}
    paper_time = {t: r.get("Paper avg. time (s)") for t, r in by_task.items()}
    lines = []
    fastest = fastest_task(rows, task_names)
    paper_fastest = min(paper_time, key=lambda t: paper_time[t] or np.inf) if paper else None
    lines.append(f"- Fastest reward signal: {tables.row_name(fastest) if fastest else 'none completes half its laps'}"
                 + (f" (paper: {tables.row_name(paper_fastest)})" if paper else ""))
    if "no_racing" in time and time["no_racing"] is not None:
        racing = [t for t in time if t != "no_racing" and time[t] is not None]
        ours = all(time[t] < time["no_racing"] for t in racing) if racing else False
        lines.append("- Every racing reward laps faster than no racing reward: "
                     + _verdict(ours, True if paper else None))
    for signal in ("distance", "cth"):
        a, b = f"{signal}_mincurve", f"{signal}_centerline"
        if time.get(a) is not None and time.get(b) is not None:
            ours = time[a] < time[b]
            theirs = paper_time[a] < paper_time[b] if paper and paper_time.get(a) and paper_time.get(b) else None
            lines.append(f"- {tables.row_name(a)} faster than {tables.row_name(b)}: {_verdict(ours, theirs)}")
    if obstacles:
        done = {t: r["% Complete"] or 0 for t, r in by_task.items()}
        safest = max(done, key=done.get)
        best = f"{tables.row_name(safest)} ({done[safest]}%)" if done[safest] > 0 else "none, no agent completes a lap"
        lines.append(f"- Highest completion: {best}" + (" (paper: CTH (center line), 99.9%)" if paper else ""))
    return lines


def results_readme(protocol: Protocol, summary: dict) -> str:
    """The results folder's README: the tables, and what agrees with the paper and what does not, from the numbers."""
    paper = tables.is_paper_track(protocol.track)
    text = [
        f"# Results on {Path(protocol.track).stem}",
        "",
        "Made by `scripts/reproduce.py` from the runs in `runs/` and the episodes in `eval/`; every number below "
        "comes from those files.",
        "",
        f"Protocol: tasks {', '.join(protocol.tasks)}; seeds {list(protocol.seeds)}; {protocol.steps} training steps "
        f"per run; Benchmark 1 {protocol.laps_no_obstacles} laps and Benchmark 2 {protocol.laps_obstacles} laps per "
        f"agent and seed; simulators {', '.join(protocol.simulators)}.",
        "",
    ]
    for name, rows in summary["tables"].items():
        simulator, bench = name.split("_", 1)
        obstacles = bench == "benchmark2"
        text += [tables.to_markdown(rows, f"Benchmark {bench[-1]} ({simulator} simulator)"), ""]
        text += ["What the numbers say:", "", *_findings(rows, protocol.tasks, obstacles, paper), ""]
    if "transfer" in summary:
        text += [tables.to_markdown(summary["transfer"], "Sim-to-sim transfer (Benchmark 2)"), ""]
    figures = "Figures: `figures/` (training curves, trajectories with and without obstacles)"
    if "video" in summary:
        figures += "; video: `best_agent.mp4` (the agent of Benchmark 2 that completes the most laps)"
    text += [figures + ".", ""]
    return "\n".join(text)


def readme_tables(summary: dict, out: Path) -> str:
    """The protocol's benchmark tables with the paper's numbers beside them, for the project README."""
    protocol = json.loads((Path(out) / "protocol.json").read_text())
    text = [f"Made by `scripts/reproduce.py` ({Path(out) / 'README.md'} says how, and what agrees with the paper), "
            f"with seeds {protocol['seeds']}, {protocol['steps']} training steps per run (the paper: 100000), "
            f"{protocol['laps_no_obstacles']} laps of Benchmark 1 and {protocol['laps_obstacles']} of Benchmark 2 "
            "(the paper: 1000) per agent."]
    for name, rows in summary["tables"].items():
        simulator, bench = name.split("_", 1)
        obstacles = bench == "benchmark2"
        title = f"{'Benchmark 2: random obstacles' if obstacles else 'Benchmark 1: no obstacles'}, {simulator} simulator"
        text += ["", tables.to_markdown(rows, title)]
    return "\n".join(text)
