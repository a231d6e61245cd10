"""Measures the sim-to-real gap: the kinematic model against the MuJoCo car, open loop, closed loop, in transfer.

    python scripts/sim2real.py --track oval_small --agents runs/kin_cth runs/mj_cth --laps 20 --out results/s2r

Writes to DIR: open_loop.{md,csv} and one manoeuvre_*.png per manoeuvre (both simulators overlaid),
validity.{md,csv,png} (step steers against lateral acceleration), closed_loop.{md,csv} and paths_*.png
(pure pursuit and each agent on the track, same seeds, in both simulators), transfer.{md,csv} and
transfer_agents.{md,csv} (agents given), and summary.json, which is printed last. Episodes differ only by
their seeded obstacles: without --obstacles every episode of an agent drives the same lap.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

from f1tenth_mj import cli_errors
from f1tenth_mj.assets import track_argument
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.envs import load_course
from f1tenth_mj.evaluation.agents import AgentSpec
from f1tenth_mj.progress import Progress
from f1tenth_mj.sim2real import closed_loop, open_loop, report, transfer
from f1tenth_mj.vehicle import VehicleParams


def parse_args(argv=None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--track", required=True,
                        help="built-in track name, map name (see --maps-dir) or map YAML path for the closed loop")
    cli_errors.add_maps_dir_flag(parser)
    parser.add_argument("--agents", nargs="*", default=[], metavar="RUN_DIR", help="training run directories")
    parser.add_argument("--laps", type=cli_errors.positive_int, default=10,
                        help="episodes per agent and simulator, the same seeds in both")
    parser.add_argument("--seed", type=cli_errors.nonnegative_int, default=0, help="seed of the episodes' obstacles")
    parser.add_argument("--obstacles", action="store_true", help="random obstacles per episode (Benchmark 2)")
    parser.add_argument("--distance", type=cli_errors.positive_float, default=open_loop.VALIDITY_DISTANCE,
                        help="driving after a step steer over which the paths must stay within a car width (m)")
    parser.add_argument("--sweep-speeds", type=cli_errors.positive_float, nargs="+",
                        default=list(open_loop.SWEEP_SPEEDS), help="speeds of the validity sweep's step steers (m/s)")
    parser.add_argument("--sweep-accels", type=cli_errors.positive_float, nargs="+",
                        default=list(open_loop.SWEEP_ACCELS),
                        help="nominal kinematic lateral accelerations of the validity sweep (m/s^2)")
    parser.add_argument("--workers", type=cli_errors.positive_int, default=2,
                        help="parallel worker processes for the closed loop")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):  # everything checked before minutes of work and before any file is written
        args.track = track_argument(args.track, args.maps_dir)
        load_course(args.track)
        for agent in args.agents:
            AgentSpec.parse(agent).check()
            transfer.trained_in(agent)
        cli_errors.check_writable(args.out)
    return args


def _run_name(agent: str) -> str:
    """A baseline's name, or a run's folder name (not its path)."""
    return Path(agent).resolve().name if Path(agent).is_dir() else agent


def _file_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", _run_name(text))


def run_open_loop(out: Path, args, params: VehicleParams) -> dict:
    """The standard manoeuvres and the validity sweep on the open field; their tables and figures."""
    distance = args.distance
    bench = open_loop.Bench.build(params)
    manoeuvres = open_loop.standard_manoeuvres(params, bench.reference.config)
    progress = Progress("open loop", len(manoeuvres) + len(args.sweep_speeds) * len(args.sweep_accels), "cases")
    rows = []
    for manoeuvre in manoeuvres:
        comparison = bench.compare(manoeuvre)
        rows.append(comparison.row(distance, params.width))
        report.plot_manoeuvre(comparison, out / f"manoeuvre_{manoeuvre.name}.png")
        progress.update(1, manoeuvre.name)
    report.write_table(rows, out / "open_loop", "Open loop: kinematic (kin) against MuJoCo (mj)")
    sweep = open_loop.validity_sweep(bench, args.sweep_speeds, args.sweep_accels, distance, progress.update)
    report.write_table(sweep, out / "validity", f"Step steers: path deviation over {distance:g} m after the step")
    report.plot_validity(sweep, params.width, out / "validity.png")
    limit = open_loop.validity_limit(sweep, params.width)
    keys = ("deviation_max_m", "valid", "yaw_rate_rms_diff", "lateral_accel_kin_peak", "lateral_accel_mj_peak")
    return dict(validity=dict(limit, distance_m=distance),
                open_loop={row["manoeuvre"]: {key: row[key] for key in keys} for row in rows})


def run_closed_loop(out: Path, args, agents: list[str], params: VehicleParams) -> dict:
    """Pure pursuit and every agent in both simulators; the closed-loop and transfer tables and the paths."""
    names = ["pure_pursuit", *agents]
    progress = Progress("closed loop", len(names) * len(closed_loop.SIMULATORS) * args.laps, "episodes")
    drives = closed_loop.drive_in_both(names, args.track, args.laps, args.seed, args.obstacles,
                                       workers=args.workers, progress=progress.update)
    rows = closed_loop.closed_loop_rows(drives)
    report.write_table(rows, out / "closed_loop", f"Closed loop on {Path(str(args.track)).stem}, {args.laps} episodes")
    track = load_course(str(args.track), params).track
    for agent in ["pure_pursuit", *agents]:
        pair = {sim: drives[(agent, sim)][0] for (name, sim) in drives if name == agent}
        report.plot_paths(track, pair, out / f"paths_{_file_name(agent)}.png", title=f"{_run_name(agent)}: episode 0")
    summary = dict(closed_loop=rows)
    if agents:
        homes = {agent: transfer.trained_in(agent) for agent in agents}
        episodes = {key: [d.episode for d in value] for key, value in drives.items() if key[0] in homes}
        cells = transfer.transfer_matrix(episodes, homes)
        report.write_table(cells, out / "transfer", "Transfer matrix: trained in (row) against evaluated in")
        report.write_table(transfer.agent_transfer_rows(episodes, homes), out / "transfer_agents",
                           "Transfer per agent")
        summary["transfer"] = cells
    return summary


def main(argv=None) -> dict:
    """Runs the three comparisons, writes every table and figure to --out, prints the JSON summary."""
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    params = VehicleParams()
    summary = dict(track=str(args.track), laps=args.laps, seed=args.seed, obstacles=args.obstacles,
                   **run_open_loop(args.out, args, params),
                   **run_closed_loop(args.out, args, args.agents, params))
    summary = _finite(summary)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))
    return summary


def _finite(value):
    """The summary with NaN replaced by None: JSON has no NaN."""
    if isinstance(value, dict):
        return {key: _finite(v) for key, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


if __name__ == "__main__":
    cli_errors.run(main)
