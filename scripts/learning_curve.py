"""Learning curves of training runs: every checkpoint (on a grid of --every steps) raced over --laps laps with
obstacles in its run's own task, completion and lap time vs training steps, the reward signals overlaid with the
spread over seeds, and final.md: each variant (the folder above a run's task folder) at its last step, the
mean and range over seeds. Rows are kept in OUT/learning_curves.csv as they finish; a rerun evaluates only what is
missing. The last line printed is a JSON summary.

    python scripts/learning_curve.py RUNS_FOLDER... --out DIR [--laps 200] [--every 10000]
    python scripts/learning_curve.py results/learning/runs/paper_code --out results/learning \
        --versus-authors results/paper_agents/paper_code_kinematic.json   # beside the published agents

--versus-authors also writes versus_authors.md (and, with --readme, the README's --versus-block block): each
reward signal's runs beside the paper's published agent of that reward signal in the same preset and simulator
(the rows of scripts/paper_agents.py), in the authors' simulator and in the paper's table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.cli_errors import positive_int
from f1tenth_mj.readme import check_block, replace_block
from f1tenth_mj.evaluation.learning_curve import evaluate_curves, final_rows, final_table, find_runs, plot_curves
from f1tenth_mj.evaluation.paper_agents import authors_results, versus_authors


def main() -> None:
    """Find the runs, evaluate their missing checkpoints, write the CSV and figure, print the JSON summary."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="Run folders, or folders holding run folders.")
    parser.add_argument("--out", type=Path, required=True, help="Folder of learning_curves.csv and learning_curves.png.")
    parser.add_argument("--laps", type=positive_int, default=200, help="Laps with obstacles per checkpoint.")
    parser.add_argument("--every", type=positive_int, default=10_000, help="Evaluate checkpoints on this grid of steps.")
    parser.add_argument("--up-to", type=positive_int, default=None, metavar="STEP",
                        help="Only checkpoints at or below this step (default: all).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the laps' obstacles.")
    parser.add_argument("--workers", type=positive_int, default=2, help="Worker processes.")
    parser.add_argument("--readme", type=Path, default=None, help="Also write final.md into this Markdown file's block.")
    parser.add_argument("--block", default="ablation", help="Name of the --readme block (<!-- NAME:begin -->).")
    parser.add_argument("--versus-authors", type=Path, default=None, metavar="ROWS_JSON",
                        help="scripts/paper_agents.py rows of the published agents to table ours beside.")
    parser.add_argument("--versus-block", default="versus_authors",
                        help="Name of the --readme block that --versus-authors writes.")
    parser.add_argument("--agents-dir", type=Path, default=Path("../shared/paper_agents"),
                        help="Folder of the published agents' README (the authors' and the paper's results).")
    args = parser.parse_args()
    if args.readme is not None:
        try:
            check_block(args.readme, args.block)
            if args.versus_authors is not None:
                check_block(args.readme, args.versus_block)
        except ValueError as error:
            parser.error(str(error))
    if args.versus_authors is not None:
        if not args.versus_authors.is_file():
            parser.error(f"--versus-authors {args.versus_authors}: no such file")
        if not (args.agents_dir / "README.md").is_file():
            parser.error(f"--agents-dir {args.agents_dir}: no published agents' README.md there")
    try:
        runs = sorted({run for folder in args.runs for run in find_runs(folder)})
    except ValueError as error:
        sys.exit(f"error: {error}")
    rows = evaluate_curves(runs, args.out, args.laps, args.every, args.seed, args.workers, args.up_to)
    plot_curves(rows, args.out / "learning_curves.png")
    table = final_table(rows)
    (args.out / "final.md").write_text(table)
    command = " ".join(["python scripts/learning_curve.py", *sys.argv[1:]])
    if args.readme is not None:
        replace_block(args.readme, args.block, f"Made by `{command}`.\n\n{table}")
    if args.versus_authors is not None:
        fidelity = json.loads(args.versus_authors.read_text())
        versus = versus_authors(final_rows(rows), fidelity, authors_results(args.agents_dir))
        (args.out / "versus_authors.md").write_text(versus)
        if args.readme is not None:
            replace_block(args.readme, args.versus_block, f"Made by `{command}`.\n\n{versus}")
    last = {}
    for r in rows:
        if int(r["step"]) >= last.get(r["run"], {"step": -1})["step"]:
            last[r["run"]] = {"step": int(r["step"]), "completion_rate": float(r["completion_rate"])}
    print(json.dumps({"runs": len(runs), "rows": len(rows), "last": last}))


if __name__ == "__main__":
    main()
