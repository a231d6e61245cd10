"""Train a TD3 agent on one task, e.g.

    python scripts/train.py --task cth_mincurve --track ../shared/maps/porto/porto.yaml --out runs/porto


Every config field is a flag (see --help); the defaults are the paper's. `--resume RUN_DIR` continues the
run saved in RUN_DIR from its last checkpoint, with its saved config and any flags given now (e.g. more
--steps). The last line printed is a JSON summary of the run.
"""

import argparse
import json
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.rl.config import TrainConfig, add_config_flags, apply_flags
from f1tenth_mj.rl.train import train


def parse_args() -> argparse.Namespace:
    """Command-line flags: the run folder, --resume, and one flag per config field."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--out", type=Path, help="Run folder for config, logs, checkpoints and plot.")
    parser.add_argument("--resume", type=Path, help="Run folder to continue from its last checkpoint.")
    add_config_flags(parser)
    args = parser.parse_args()
    if args.out is None and args.resume is None:
        parser.error("give --out RUN_DIR (a new run) or --resume RUN_DIR")
    if args.out is not None and args.resume is not None and args.out != args.resume:
        parser.error(f"--out {args.out} and --resume {args.resume} name different run folders")
    return args


def main() -> None:
    """Resolve the config, train, print the summary."""
    args = parse_args()
    run_dir = args.resume or args.out
    base = TrainConfig.load(run_dir / "config.json") if args.resume else TrainConfig()
    config = apply_flags(base, args)
    summary = train(config, run_dir, resume=args.resume is not None)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
