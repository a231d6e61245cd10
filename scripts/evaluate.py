"""Evaluates agents on the paper's benchmarks and writes episodes, summaries, a comparison table and figures.

    python scripts/evaluate.py pure_pursuit follow_the_gap runs/cth --track porto --obstacles --out results/b2

Benchmark 1 is the default (no obstacles, lap time); Benchmark 2 is --obstacles. The summary JSON is printed last.
"""

from __future__ import annotations

import os

# Nothing here renders, but mujoco picks a GL back end on import: headless EGL rather than a GLFW
# window that warns without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import csv  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from tqdm import tqdm  # noqa: E402

from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.evaluation import benchmark, plots, tables  # noqa: E402
from f1tenth_mj.evaluation.agents import AgentSpec  # noqa: E402
from f1tenth_mj.rl.logs import plot_training_curve  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("agents", nargs="+", metavar="AGENT",
                        help="pure_pursuit, follow_the_gap, or a training run directory (RUN_DIR[:CHECKPOINT])")
    benchmark.add_setup_flags(parser)
    # A training run brings its own track and simulator (its config.json): --track is needed only without one.
    actions = {action.dest: action for action in parser._actions}
    actions["track"].required = False
    actions["track"].help += " (default: the training runs')"
    actions["simulator"].default = None
    actions["simulator"].help += " (default: the training runs', else mujoco)"
    parser.add_argument("--laps", type=int, default=1000, help="episodes per agent, each one lap from the start")
    parser.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    for name, fallback in (("track", None), ("simulator", "mujoco")):
        if getattr(args, name) is None:
            setattr(args, name, _from_runs(parser, args.agents, name, fallback))
    return args


def _from_runs(parser: argparse.ArgumentParser, agents: list[str], name: str, fallback: str | None) -> str:
    """The track or simulator that the training runs among the agents share (fallback when there is none)."""
    configs = [Path(agent.partition(":")[0]) / "config.json" for agent in agents]
    values = {json.loads(config.read_text())["env"][name] for config in configs if config.is_file()}
    if len(values) > 1:
        parser.error(f"the training runs differ in {name} ({', '.join(sorted(values))}): give --{name}")
    if not values and fallback is None:
        parser.error(f"give --{name} (only a training run brings its own)")
    return values.pop() if values else fallback


def write_episodes(path: Path, episodes: list[benchmark.Episode]) -> None:
    """One CSV row per episode of every agent."""
    fields = [f.name for f in dataclasses.fields(benchmark.Episode)]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(dataclasses.asdict(e) for e in episodes)


def main(argv=None) -> list[dict] | dict:
    """Runs the evaluation; writes DIR/episodes.csv, summary.json, trajectory (and training) figures, and for
    several agents the comparison table and scatter."""
    args = parse_args(argv)
    specs = [AgentSpec.parse(text) for text in args.agents]  # fail on a bad name before any work
    args.out.mkdir(parents=True, exist_ok=True)
    episodes, summaries = [], []
    for spec in specs:
        setup = benchmark.setup_from_flags(spec.name, args)
        start = time.perf_counter()
        with tqdm(total=args.laps, desc=spec.name, disable=args.no_progress, file=sys.stderr) as bar:
            results = benchmark.evaluate(setup, args.laps, args.workers, progress=bar.update)
        wall = time.perf_counter() - start
        episodes += results
        summaries.append(benchmark.summarize(
            results, task=spec.task, track=str(args.track), simulator=args.simulator, obstacles=args.obstacles,
            seed=args.seed, wall_s=round(wall, 2),
        ))
        evaluator = benchmark.Evaluator(setup)
        trajectory = evaluator.trajectory(0)
        ax = plots.plot_trajectory(evaluator.course.track, trajectory, evaluator.course.mincurve.line,
                                   evaluator.config.obstacle_size, title=f"{tables.row_name(spec.task)}: episode 0")
        plots.save(ax, args.out / f"trajectory_{_file_name(spec.name)}.png")
        if spec.run_dir is not None and (spec.run_dir / "episodes.csv").is_file():
            plot_training_curve(spec.run_dir / "episodes.csv", args.out / f"training_{_file_name(spec.name)}.png",
                                title=tables.row_name(spec.task))
    write_episodes(args.out / "episodes.csv", episodes)
    if len(summaries) > 1:
        tables.write_comparison(summaries, args.out, args.obstacles, str(args.track))
        plots.save(plots.plot_comparison(summaries, title=Path(str(args.track)).stem), args.out / "comparison.png")
    result = summaries[0] if len(summaries) == 1 else summaries
    (args.out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))
    return result


def _file_name(agent: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in agent.strip("/"))


if __name__ == "__main__":
    main()
