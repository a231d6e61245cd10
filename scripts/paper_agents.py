"""Runs the paper's six published agents in a preset and simulator: the fidelity benchmark of the presets.

    python scripts/paper_agents.py --preset paper_code --simulator kinematic --laps 1000 --free-laps 100
    python scripts/paper_agents.py --from-rows runs/a/rows.json runs/b/rows.json --readme README.md

Prints a table beside the authors' simulator's results (../shared/paper_agents/README.md), then the rows as JSON.
--from-rows runs nothing: it tables the rows.json files of earlier runs (--out) together.
"""

from __future__ import annotations

import os

# Nothing here renders, but mujoco picks a GL back end on import: headless EGL rather than a GLFW window.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from f1tenth_mj import readme  # noqa: E402
from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.evaluation import paper_agents, plots  # noqa: E402
from f1tenth_mj.presets import PRESETS  # noqa: E402
from f1tenth_mj.sim import SIMULATORS  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--agents", nargs="+", default=list(paper_agents.AGENTS), choices=list(paper_agents.AGENTS),
                        help="published agents to run (default all six)")
    parser.add_argument("--preset", nargs="+", default=["paper_code"], choices=list(PRESETS), help="presets to run in")
    parser.add_argument("--simulator", nargs="+", default=["kinematic"], choices=SIMULATORS, help="simulators to run in")
    parser.add_argument("--laps", type=int, default=1000, help="laps with obstacles per agent")
    parser.add_argument("--free-laps", type=int, default=100, help="laps without obstacles per agent")
    parser.add_argument("--seed", type=int, default=0, help="seed of the tasks (obstacles, range noise)")
    parser.add_argument("--track", default="../shared/maps/porto/porto.yaml", help="map YAML the agents race on")
    parser.add_argument("--agents-dir", type=Path, default=Path("../shared/paper_agents"),
                        help="folder of the published agents and the authors' Porto files")
    parser.add_argument("--reference", default="authors", choices=paper_agents.REFERENCES,
                        help="the authors' reference path and start (moved into our frame), or the preset's own")
    parser.add_argument("--out", type=Path, default=None, help="directory for episodes.csv (appended lap by lap) and rows.json")
    parser.add_argument("--from-rows", nargs="+", type=Path, default=None, metavar="ROWS_JSON",
                        help="table the rows.json files of earlier runs instead of running")
    parser.add_argument("--figure", type=Path, default=None,
                        help="PNG of every agent's completion with obstacles beside the authors' simulator")
    parser.add_argument("--readme", type=Path, default=None,
                        help="Markdown file whose <!-- paper_agents:begin/end --> block receives the table")
    args = parser.parse_args(argv)
    for flag in ("laps", "free_laps"):
        if getattr(args, flag) < 0:
            parser.error(f"--{flag.replace('_', '-')} must be non-negative, got {getattr(args, flag)}")
    if not (args.agents_dir / "README.md").is_file():
        parser.error(f"--agents-dir {args.agents_dir}: no published agents there (no README.md)")
    for path in args.from_rows or ():
        if not path.is_file():
            parser.error(f"--from-rows {path}: no such file")
    if not Path(args.track).is_file():
        parser.error(f"--track {args.track}: no such map YAML")
    return args


def main(argv=None) -> list[dict]:
    """Runs every agent in every preset and simulator; prints the table, then the rows as JSON."""
    args = parse_args(argv)
    if args.from_rows:
        rows = [row for path in args.from_rows for row in json.loads(path.read_text())]
    else:
        rows = run(args)
    authors = paper_agents.authors_results(args.agents_dir)
    for row in rows:
        row["within_targets"] = paper_agents.within_targets(row, authors)
    text = paper_agents.table(rows, authors)
    print(text)
    if args.readme is not None:
        readme.replace_block(args.readme, "paper_agents", text)
    if args.figure is not None:
        plots.save(plots.plot_fidelity(rows, authors), args.figure)
    print(json.dumps(rows, allow_nan=False))
    return rows


def run(args) -> list[dict]:
    """Runs the agents of the command line; appends every finished set of laps to OUT/episodes.csv."""
    episodes = None
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        episodes = open(args.out / "episodes.csv", "a", newline="")
        writer = csv.writer(episodes)
        if episodes.tell() == 0:
            writer.writerow(["preset", "simulator", "agent", "obstacles", "outcome", "lap_time", "num_obstacles"])
    rows = []
    try:
        for preset in args.preset:
            for simulator in args.simulator:
                setup = paper_agents.Setup(preset, simulator, str(args.track), str(args.agents_dir), args.reference,
                                           args.seed)

                def on_laps(agent, obstacles, laps, preset=preset, simulator=simulator):
                    print(f"{preset} {simulator} {agent} obstacles={obstacles}: "
                          f"{paper_agents.summary(laps)['completion']:.1f}%", file=sys.stderr, flush=True)
                    if episodes is not None:
                        writer.writerows([preset, simulator, agent, obstacles, lap.outcome, lap.lap_time, lap.obstacles]
                                         for lap in laps)
                        episodes.flush()

                for agent in args.agents:
                    start = time.perf_counter()
                    row, = paper_agents.evaluate(setup, [agent], args.laps, args.free_laps, on_laps)
                    rows.append(row | {"wall_s": round(time.perf_counter() - start, 1)})
                    if args.out is not None:
                        (args.out / "rows.json").write_text(json.dumps(rows, indent=1))
    finally:
        if episodes is not None:
            episodes.close()
    return rows


if __name__ == "__main__":
    main()
