"""Train TD3 agents on a task, e.g.

    python scripts/train.py --task cth_mincurve --track ../shared/maps/porto/porto.yaml --out runs/porto
    python scripts/train.py --tasks cth_mincurve no_racing --seeds 0 1 2 --out runs/porto

Every config field is a flag (see --help); the defaults are the paper's. With several --tasks or --seeds,
the agents train together as one population (one process, one update call for all of them), each into its
own run folder OUT/<task>/seed_<seed>. `--resume OUT` continues from the last checkpoint, with the saved
config and any flags given now (e.g. more --steps). The last line printed is a JSON summary.
"""

import argparse
import dataclasses
import json
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.rl.config import TrainConfig, add_config_flags, apply_flags
from f1tenth_mj.rl.train import train_population


def parse_args() -> argparse.Namespace:
    """Command-line flags: the run folder, --resume, the population, and one flag per config field."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--out", type=Path, help="Run folder (a population: the folder of its members' run folders).")
    parser.add_argument("--resume", type=Path, help="Run folder to continue from its last checkpoint.")
    parser.add_argument("--tasks", nargs="+", metavar="TASK", help="Train several tasks together (instead of --task).")
    parser.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="Train several seeds together (instead of --seed).")
    add_config_flags(parser)
    args = parser.parse_args()
    if args.out is None and args.resume is None:
        parser.error("give --out RUN_DIR (a new run) or --resume RUN_DIR")
    if args.out is not None and args.resume is not None and args.out != args.resume:
        parser.error(f"--out {args.out} and --resume {args.resume} name different run folders")
    return args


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
    """The members of a saved run or population, with the flags given now applied to their saved configs."""
    folders = [out] if (out / "config.json").is_file() else sorted(p.parent for p in out.glob("*/seed_*/config.json"))
    if not folders:
        raise SystemExit(f"error: --resume {out}: no config.json of a run or population in it")
    return [(apply_flags(TrainConfig.load(f / "config.json"), args), f) for f in folders]


def main() -> None:
    """Resolve the members' configs, train them, print the summary."""
    args = parse_args()
    if args.resume:
        pairs = resumed_members(args.resume, args)
    else:
        pairs = members(args.out, apply_flags(TrainConfig(), args), args.tasks, args.seeds)
    summaries = train_population([c for c, _ in pairs], [d for _, d in pairs], resume=args.resume is not None)
    if len(summaries) == 1:
        print(json.dumps(summaries[0]))
    else:
        print(json.dumps({str(d): s for (_, d), s in zip(pairs, summaries)}))


if __name__ == "__main__":
    main()
