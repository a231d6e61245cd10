"""Evaluates agents on the paper's benchmarks and writes episodes, summaries, a comparison table and figures.

    python scripts/evaluate.py pure_pursuit follow_the_gap --track ../shared/maps/porto/porto.yaml --out results/b1
    python scripts/evaluate.py pure_pursuit --maps-dir ../shared/maps --track Spielberg --obstacles --out results/b2
    python scripts/evaluate.py runs/cth --obstacles --out results/b2_cth   # a training run brings its own track
    python scripts/evaluate.py runs/cth/seed_0+runs/cth/seed_1+runs/cth/seed_2 --obstacles --out results/b2_ens

Benchmark 1 is the default (no obstacles, lap time); Benchmark 2 is --obstacles. The summary JSON is printed last.
"""

from __future__ import annotations

import os

# Nothing here renders, but mujoco picks a GL back end on import: headless EGL rather than a GLFW
# window that warns without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from tqdm import tqdm  # noqa: E402

from f1tenth_mj import cli_errors, files  # noqa: E402
from f1tenth_mj.assets import track_argument  # noqa: E402
from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.envs import load_course  # noqa: E402
from f1tenth_mj.evaluation import benchmark, plots, tables  # noqa: E402
from f1tenth_mj.evaluation.agents import AgentSpec  # noqa: E402
from f1tenth_mj.evaluation.results import ResultsFolder  # noqa: E402
from f1tenth_mj.presets import DEFAULT_PRESET, get_preset  # noqa: E402
from f1tenth_mj.rl.logs import plot_training_curve  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    """The command line, its values checked before any work: agents, track, and the --out folder."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("agents", nargs="+", metavar="AGENT",
                        help="pure_pursuit, follow_the_gap, search (an oracle that knows the squares; kinematic "
                             "only), search_in_sight (one that knows those within the range finder's reach), "
                             "search_fine and search_fine_in_sight (the same, choosing among finer corrections), or "
                             "a training run directory (RUN_DIR[:CHECKPOINT]), or runs of one task joined by + "
                             "(an ensemble driving by the median of their actions)")
    benchmark.add_setup_flags(parser)
    # A training run brings its own track and simulator (its config.json): --track is needed only without one.
    actions = {action.dest: action for action in parser._actions}
    actions["track"].required = False
    actions["track"].help += " (default: the training runs')"
    actions["simulator"].default = None
    actions["simulator"].help += " (default: the training runs', else mujoco)"
    parser.add_argument("--laps", type=cli_errors.positive_int, default=1000,
                        help="episodes per agent, each one lap from the start")
    parser.add_argument("--workers", type=cli_errors.positive_int, default=2, help="parallel worker processes")
    parser.add_argument("--out", required=True, type=Path,
                        help="output directory; an interrupted evaluation into it resumes")
    parser.add_argument("--force", action="store_true", help="replace the evaluation the output directory holds")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        args.specs = [AgentSpec.parse(text) for text in args.agents]
        for name, fallback in (("track", None), ("simulator", "mujoco")):
            if getattr(args, name) is None:
                setattr(args, name, _from_runs(args.specs, name, fallback))
        args.track = track_argument(args.track, args.maps_dir)
        load_course(str(args.track))
        for spec in args.specs:
            spec.check()
        get_preset(args.preset or DEFAULT_PRESET, args.preset_changes)
        if args.act_by != "actor" and any(spec.run_dir is None for spec in args.specs):
            raise ValueError(f"--act-by {args.act_by} needs trained runs; a baseline has no trained networks")
        privileged = [member.run_dir for spec in args.specs if spec.run_dir is not None
                      for member in (spec, *spec.others) if member.privileged]
        if args.act_by == "critic" and privileged:
            raise ValueError(f"--act-by critic: {privileged[0]} has privileged critics, which read what no evaluation "
                             "gives them; evaluate its actor")
        args.folder = ResultsFolder(args.out, dict(
            agents=args.agents, track=str(args.track), simulator=args.simulator, obstacles=args.obstacles,
            seed=args.seed, time_limit=args.time_limit, preset=args.preset, laps=args.laps,
            **benchmark.newer_settings(benchmark.setup_from_flags(args.agents[0], args))))
        args.folder.check(args.force)
        cli_errors.check_writable(args.out)
    return args


def _from_runs(specs: list[AgentSpec], name: str, fallback: str | None) -> str:
    """The track or simulator that the training runs among the agents share (fallback when there is none)."""
    values = {spec.track() if name == "track" else spec.run_meta()[name] for spec in specs if spec.run_dir is not None}
    if len(values) > 1:
        raise ValueError(f"the training runs differ in {name} ({', '.join(sorted(values))}): give --{name}")
    if not values and fallback is None:
        raise ValueError(f"give --{name} (only a training run brings its own)")
    return values.pop() if values else fallback


def main(argv=None) -> list[dict] | dict:
    """Runs the evaluation; writes DIR/episodes.csv (each episode as it ends), summary.json, trajectory (and
    training) figures, and for several agents the comparison table and scatter. Ctrl-C keeps the finished
    episodes; the same command continues from them."""
    args = parse_args(argv)
    folder = args.folder
    with files.removed_on_failure(args.out, keep=lambda _: folder.finished_count() > 0):
        finished = folder.open(args.force)
        try:
            episodes, summaries = run(args, finished, folder.append)
        except KeyboardInterrupt:
            raise KeyboardInterrupt(f"{folder.finished_count()} finished episodes kept in {args.out / 'episodes.csv'}; "
                                    "the same command (without --force) continues from them") from None
        write_outputs(args, episodes, summaries)
    result = summaries[0] if len(summaries) == 1 else summaries
    folder.finish(episodes, result)
    print(json.dumps(result))
    return result


def run(args, finished: dict[str, list[benchmark.Episode]], keep) -> tuple[list[benchmark.Episode], list[dict]]:
    """Every agent's episodes (the finished ones kept, the others run and passed to `keep` as they end), and
    its summary."""
    episodes, summaries = [], []
    for spec in args.specs:
        setup = benchmark.setup_from_flags(spec.name, args)
        start = time.perf_counter()
        ended = list(finished.get(spec.name, ()))
        # Redrawn at every episode (not tqdm's 0.1 s at the least), so that a fast one's completion is shown too.
        with tqdm(total=args.laps, desc=spec.name, disable=args.no_progress, file=sys.stderr, mininterval=0,
                  miniters=1) as bar:

            def kept(episode: benchmark.Episode) -> None:
                keep(episode)
                ended.append(episode)
                bar.set_postfix_str(_completion(ended), refresh=False)  # shown by the bar's update that follows

            bar.set_postfix_str(_completion(ended), refresh=False)
            results = benchmark.evaluate(setup, args.laps, args.workers, progress=bar.update,
                                         finished=finished.get(spec.name, ()), on_episode=kept)
        wall = time.perf_counter() - start
        episodes += results
        summaries.append(benchmark.summarize(
            results, task=spec.task, track=str(args.track), simulator=args.simulator, obstacles=args.obstacles,
            seed=args.seed, wall_s=round(wall, 2),
        ))
    return episodes, summaries


def _completion(episodes: list[benchmark.Episode]) -> str:
    """The completion so far, as the progress bar shows it."""
    completed = sum(e.outcome == "completed" for e in episodes)
    return f"completed {completed}/{len(episodes)}" + (f" ({100 * completed / len(episodes):.0f}%)" if episodes else "")


def write_outputs(args, episodes: list[benchmark.Episode], summaries: list[dict]) -> None:
    """The trajectory and training figures of each agent (one speed colour range for all), the comparison table
    and scatter of several; figures named after the runs' folders, not their paths."""
    drawn = []
    for spec in args.specs:
        evaluator = benchmark.Evaluator(benchmark.setup_from_flags(spec.name, args))
        # Follow-the-Gap follows no line: it gets no reference drawn.
        reference = None if spec.name == "follow_the_gap" else evaluator.course.mincurve.line
        drawn.append((spec, evaluator, evaluator.trajectory(0), reference))
    speeds = plots.shared_speed_range([trajectory for _, _, trajectory, _ in drawn])
    for name, (spec, evaluator, trajectory, reference) in zip(run_names(args.specs), drawn):
        title = tables.row_name(spec.task) + ("" if spec.run_dir is None else f" ({name})")
        ax = plots.plot_trajectory(evaluator.course.track, trajectory, reference, evaluator.config.obstacle_size,
                                   title=f"{title}: episode 0", speed_range=speeds)
        plots.save(ax, args.out / f"trajectory_{_file_name(name)}.png")
        if spec.run_dir is not None and (spec.run_dir / "episodes.csv").is_file():
            plot_training_curve(spec.run_dir / "episodes.csv", args.out / f"training_{_file_name(name)}.png",
                                title=title)
    if len(summaries) > 1:
        tables.write_comparison(summaries, args.out, args.obstacles, str(args.track))
        plots.save(plots.plot_comparison(summaries, title=Path(str(args.track)).stem, names=run_names(args.specs)),
                   args.out / "comparison.png")


def run_names(specs: list[AgentSpec]) -> list[str]:
    """Each baseline's name, or run's folder name (not its path) with its checkpoint if one is named, an
    ensemble's its first member's and +N, its N others (file names have a length limit); runs whose folders share
    a name are told apart by their parent folder, so no figure replaces another's."""
    runs = [run for spec in specs if spec.run_dir is not None for run in (spec, *spec.others)]
    folders = [run.run_dir.resolve().name for run in runs]

    def run_name(run: AgentSpec) -> str:
        folder = run.run_dir.resolve()
        parent = f"{folder.parent.name}_" if folders.count(folder.name) > 1 else ""
        return parent + folder.name + (f":{run.checkpoint}" if run.checkpoint else "")

    return [spec.name if spec.run_dir is None else run_name(spec) + (f"+{len(spec.others)}" if spec.others else "")
            for spec in specs]


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


if __name__ == "__main__":
    cli_errors.run(main)
