"""Where finished evaluations' laps end: every agent's crashes in equal stretches of the lap, and the laps no agent
completes, each with the square it ended at (f1tenth_mj/evaluation/crash_sites.py). The evaluations must race
the same laps (one track, simulator, seed and lap count, with obstacles). One JSON line per lap no agent completes
(where round the lap its crashes end; the square nearest them: where it lies, its offset from the center line and
the free width beside it on the side taken and the other); the last line summarises, with the stretches.

    python scripts/crash_sites.py results/budget/RUN_A_1000laps [RUN_B_1000laps ...] [--bins 20]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from f1tenth_mj import cli_errors
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.evaluation.crash_sites import crash_sites


def main(argv: list[str] | None = None) -> None:
    """Read the evaluations (a bad folder or --bins is a usage error, before any output) and print their crash sites."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("folders", type=Path, nargs="+", metavar="FOLDER",
                        help="finished evaluations' folders (evaluate.py --out)")
    parser.add_argument("--bins", type=int, default=20, help="equal stretches of the lap the crashes are counted in")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        result = crash_sites(args.folders, args.bins)
    for lap in result["failed_by_all"]:
        print(json.dumps(lap))
    print(json.dumps(result))


if __name__ == "__main__":
    cli_errors.run(main)
