"""Training speed: env steps per second of the real training loop in both simulators (one agent), agent steps
per second of a population trained in one process and of the protocol's kinematic runs (every task x 3 seeds,
one population per worker process, as reproduce.py trains them), and the cost of one TD3 update (TorchRL, as the loop runs
it, and the same update in plain PyTorch: the floor). Figures on the wall clock and on this process's CPU
time (`*_cpu`), which a busy machine inflates less; the load average is printed beside them. The last line
printed is a JSON summary; --readme README.md also saves it (results/speed/training.json) and writes the
README's speed table (f1tenth_mj/speed_table.py) with the simulators' rows.

    python scripts/bench_train.py [--track NAME_OR_YAML] [--steps 3000] [--population 6] [--workers 2] [--readme README.md]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.cli_errors import positive_int
from f1tenth_mj.readme import replace_block
from f1tenth_mj.rl.speed import training_benchmark
from f1tenth_mj.speed_table import load_summaries, save_summary, speed_table


def main() -> None:
    """Run the benchmark, print the JSON summary last."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--track", default="oval_small", help="Built-in track name or map YAML.")
    parser.add_argument("--steps", type=positive_int, default=3000, help="Training steps per measured run (and agent).")
    parser.add_argument("--population", type=positive_int, default=6, help="Agents of the population measurement.")
    parser.add_argument("--protocol-seeds", type=positive_int, default=3,
                        help="Seeds of every task in the protocol measurement (the paper: 3).")
    parser.add_argument("--workers", type=positive_int, default=2,
                        help="Worker processes of the protocol measurement (one population each).")
    parser.add_argument("--readme", type=Path, default=None,
                        help="Also save the summary (results/speed/training.json) and write this README's speed table.")
    args = parser.parse_args()
    if args.readme is not None and not args.readme.is_file():
        parser.error(f"--readme {args.readme} is not a file")
    result = training_benchmark(args.track, args.steps, args.population, args.protocol_seeds, args.workers)
    result.update(command=" ".join(["python scripts/bench_train.py", *sys.argv[1:]]), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    if args.readme is not None:
        save_summary(result)
        replace_block(args.readme, "bench", speed_table(load_summaries()))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
