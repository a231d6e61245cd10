"""Learning curves of training runs: every checkpoint (on a grid of --every steps) raced over --laps laps with
obstacles in its run's own task, completion and lap time vs training steps, the reward signals overlaid with the
spread over seeds, and final.md: each variant (the folder above a run's task folder) at its last step, the
mean and range over seeds. Rows are kept in OUT/learning_curves.csv as they finish; a rerun evaluates only what is
missing. The last line printed is a JSON summary.

    python scripts/learning_curve.py RUNS_FOLDER... --out DIR [--laps 200] [--every 10000]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.cli_errors import positive_int
from f1tenth_mj.readme import check_block, replace_block
from f1tenth_mj.evaluation.learning_curve import evaluate_curves, final_table, find_runs, plot_curves


def main() -> None:
    """Find the runs, evaluate their missing checkpoints, write the CSV and figure, print the JSON summary."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="Run folders, or folders holding run folders.")
    parser.add_argument("--out", type=Path, required=True, help="Folder of learning_curves.csv and learning_curves.png.")
    parser.add_argument("--laps", type=positive_int, default=200, help="Laps with obstacles per checkpoint.")
    parser.add_argument("--every", type=positive_int, default=10_000, help="Evaluate checkpoints on this grid of steps.")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the laps' obstacles.")
    parser.add_argument("--workers", type=positive_int, default=2, help="Worker processes.")
    parser.add_argument("--readme", type=Path, default=None, help="Also write final.md into this Markdown file's block.")
    parser.add_argument("--block", default="ablation", help="Name of the --readme block (<!-- NAME:begin -->).")
    args = parser.parse_args()
    if args.readme is not None:
        try:
            check_block(args.readme, args.block)
        except ValueError as error:
            parser.error(str(error))
    try:
        runs = sorted({run for folder in args.runs for run in find_runs(folder)})
    except ValueError as error:
        sys.exit(f"error: {error}")
    rows = evaluate_curves(runs, args.out, args.laps, args.every, args.seed, args.workers)
    plot_curves(rows, args.out / "learning_curves.png")
    table = final_table(rows)
    (args.out / "final.md").write_text(table)
    if args.readme is not None:
        command = " ".join(["python scripts/learning_curve.py", *sys.argv[1:]])
        replace_block(args.readme, args.block, f"Made by `{command}`.\n\n{table}")
    last = {}
    for r in rows:
        if int(r["step"]) >= last.get(r["run"], {"step": -1})["step"]:
            last[r["run"]] = {"step": int(r["step"]), "completion_rate": float(r["completion_rate"])}
    print(json.dumps({"runs": len(runs), "rows": len(rows), "last": last}))


if __name__ == "__main__":
    main()
