"""Train TD3 agents on a task, e.g.

    python scripts/train.py --task cth_mincurve --track ../shared/maps/porto/porto.yaml --out runs/porto
    python scripts/train.py --tasks cth_mincurve no_racing --seeds 0 1 2 --out runs/porto

Every config field is a flag (see --help); the defaults are the paper's. With several --tasks or --seeds,
the agents train together as one population (one process, one update call for all of them), each into its
own run folder OUT/<task>/seed_<seed>. `--resume OUT` continues from the last intact checkpoint, with the saved
config and any flags given now (e.g. more --steps), with --tasks and --seeds choosing which of a population's
members continue; a run stopped before its first checkpoint starts afresh under --out or --resume. The last
line printed is a JSON summary.
"""

import argparse
import dataclasses
import json
from pathlib import Path

import tasks as suite
from f1tenth_mj import cli_errors, files
from f1tenth_mj.assets import track_argument
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.envs import load_course
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import ORACLE_TEACHERS, TrainConfig, add_config_flags, apply_flags
from f1tenth_mj.rl.train import train_population
from f1tenth_mj.sim import SIMULATORS


def parse_args(argv=None) -> tuple[argparse.Namespace, list[tuple[TrainConfig, Path]]]:
    """Command-line flags (the run folder, --resume, the population, one flag per config field) and the members
    they give, every member's task, simulator and track checked before any work."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=HelpFormatter,
        usage="%(prog)s (--out OUT | --resume OUT) [--tasks TASK ...] [--seeds SEED ...] [config flags: see --help]")
    parser.add_argument("--out", type=Path, help="Run folder (a population: the folder of its members' run folders).")
    parser.add_argument("--resume", type=Path, help="Run folder to continue from its last checkpoint.")
    parser.add_argument("--tasks", nargs="+", metavar="TASK", choices=suite.ALL_TASKS,
                        help="Train several tasks together (instead of --task); with --resume, the members to continue.")
    parser.add_argument("--seeds", nargs="+", type=cli_errors.nonnegative_int, metavar="SEED",
                        help="Train several seeds together (instead of --seed); with --resume, the members to continue.")
    add_config_flags(parser)
    cli_errors.add_maps_dir_flag(parser)
    args = parser.parse_args(argv)
    if args.out is None and args.resume is None:
        parser.error("give --out RUN_DIR (a new run) or --resume RUN_DIR")
    if args.out is not None and args.resume is not None and args.out != args.resume:
        parser.error(f"--out {args.out} and --resume {args.resume} name different run folders")
    with cli_errors.usage(parser):
        base = apply_flags(TrainConfig(), args)  # the flags alone first, so that a bad one is named as the flag
        base = dataclasses.replace(base, env=dataclasses.replace(
            base.env, track=track_argument(base.env.track, args.maps_dir)))  # a map name is recorded as its YAML
        pairs = resumed_members(args.resume, args) if args.resume else members(args.out, base, args.tasks, args.seeds)
        for config, _ in pairs:
            check_env(config)
        cli_errors.check_writable(args.resume or args.out)
    return args, pairs


def check_env(config: TrainConfig) -> None:
    """Fails before any work on a task, simulator, track, init_from or teacher checkpoint that does not exist."""
    if config.env.task not in suite.ALL_TASKS:
        raise ValueError(f"unknown task {config.env.task!r}; registered tasks: {', '.join(suite.ALL_TASKS)}")
    if config.env.simulator not in SIMULATORS:
        raise ValueError(f"unknown simulator {config.env.simulator!r}; choose one of {', '.join(SIMULATORS)}")
    load_course(config.env.track)
    if config.network.init_from:
        checkpoint.member_checkpoint(config.network.init_from, config.env.task, config.env.seed)
    if config.collector.teacher not in ORACLE_TEACHERS:
        checkpoint.teacher_checkpoints(config.collector.teacher, config.env.task, config.env.seed)


def members(out: Path, base: TrainConfig, tasks: list[str] | None, seeds: list[int] | None):
    """(config, run folder) of every member: OUT itself for one agent, OUT/<task>/seed_<seed> for a population."""
    if tasks is None and seeds is None:
        return [(base, out)]
    tasks, seeds = tasks or [base.env.task], seeds if seeds is not None else [base.env.seed]
    return [
        (dataclasses.replace(base, env=dataclasses.replace(base.env, task=task, seed=seed)), out / task / f"seed_{seed}")
        for task in tasks
        for seed in seeds
    ]


def resumed_members(out: Path, args: argparse.Namespace):
    """The members of a saved run or population (only those of --tasks and --seeds, when given: a population's
    members that stopped at different steps resume apart), with the flags given now applied to their saved configs."""
    if not out.is_dir():
        raise ValueError(f"cannot resume {out}: no such folder")
    folders = [out] if (out / "config.json").is_file() else sorted(p.parent for p in out.glob("*/seed_*/config.json"))
    if not folders:
        raise ValueError(f"cannot resume {out}: no config.json of a run or population in it")
    pairs = [(apply_flags(TrainConfig.load(f / "config.json"), args), f) for f in folders]
    chosen = [(c, f) for c, f in pairs
              if (args.tasks is None or c.env.task in args.tasks) and (args.seeds is None or c.env.seed in args.seeds)]
    if not chosen:
        asked = " and ".join(f"{flag} {' '.join(map(str, values))}" for flag, values in
                             (("--tasks", args.tasks), ("--seeds", args.seeds)) if values is not None)
        raise ValueError(f"cannot resume {out}: none of its members is of {asked}")
    return chosen


def _has_episodes(run_dir: Path) -> bool:
    """Whether a run wrote anything worth keeping: a failed start leaves no folder, a stopped run keeps its logs."""
    log = run_dir / "episodes.csv"
    return log.is_file() and len(log.read_text().splitlines()) > 1


def main(argv=None) -> list[dict]:
    """Resolve the members' configs, train them, print the summary."""
    args, pairs = parse_args(argv)
    out = args.resume or args.out
    with files.removed_on_failure(out, keep=lambda _: any(_has_episodes(d) for _, d in pairs)):
        summaries = train_population([c for c, _ in pairs], [d for _, d in pairs], resume=args.resume is not None)
    if len(summaries) == 1:
        print(json.dumps(summaries[0]))
    else:
        print(json.dumps({str(d): s for (_, d), s in zip(pairs, summaries)}))
    return summaries


if __name__ == "__main__":
    cli_errors.run(main)
