"""Whether finished evaluations differ from a baseline's, lap by lap: episode n of evaluations with one track,
simulator, obstacle setting and seed races the same squares, so each OTHER is paired with BASE (the k-th agent
of each, lap n against lap n) and judged by the laps only one of them completes (McNemar's exact test). One JSON
line per OTHER: both completions on the shared laps, those laps only BASE (only_a) or only OTHER (only_b)
completes, the two-sided p-value; the last line lists them all.

    python scripts/compare.py results/budget/RUN_A_1000laps results/budget/RUN_B_1000laps [MORE_1000laps ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from f1tenth_mj import cli_errors
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.evaluation.paired import paired_completion


def main(argv: list[str] | None = None) -> None:
    """Pair every OTHER with BASE (any bad folder is a usage error, before any output), print each and a summary."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("base", type=Path, metavar="BASE", help="a finished evaluation's folder (evaluate.py --out)")
    parser.add_argument("others", type=Path, nargs="+", metavar="OTHER", help="finished evaluations compared with BASE")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        rows = [paired_completion(args.base, other) for other in args.others]
    for row in rows:
        print(json.dumps(row))
    print(json.dumps({"base": str(args.base), "comparisons": rows}))


if __name__ == "__main__":
    cli_errors.run(main)
