"""Our racing line against the race-track database's, per circuit: lap times at equal clearance, and plan time.

For every circuit folder of the maps folder with a `<name>_map.yaml` and the database's `<name>_raceline.csv`,
the track is built twice: from the map's walls (as `build_track.py NAME` builds it) and from the database's own
center line and widths (`<name>_centerline.csv`). On each, the database's line is timed with our car's TOPPRA
profile as it is, and held as far from the edges as ours (it was planned for another car and may come closer),
and our line is planned twice: at our clearance (the car's half width plus the safety margin) and at the
database's own smallest clearance, so that each comparison is at equal clearance. Plan times are this process's
CPU seconds (time.process_time), which other jobs sharing the machine inflate less than the wall clock; beside
each, the machine's 1-minute load average. The last line printed is a JSON summary.

    python scripts/bench_raceline.py [--maps-dir ../shared/maps] [--objective lap_time]
"""

from __future__ import annotations

import os

# One core: numpy's thread pools would otherwise spread the work.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from f1tenth_mj import cli_errors  # noqa: E402
from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.plan.mincurv import clearance  # noqa: E402
from f1tenth_mj.plan.raceline import (OBJECTIVES, SAFETY_MARGIN, compare_with_database, database_line,  # noqa: E402
                                      plan_raceline)
from f1tenth_mj.plan.speed import SpeedLimits  # noqa: E402
from f1tenth_mj.track import load_track  # noqa: E402
from f1tenth_mj.vehicle import VehicleParams  # noqa: E402

MAPS = Path(__file__).resolve().parents[2] / "shared" / "maps"


def planned(track, params: VehicleParams, vehicle_width: float, objective: str) -> dict:
    """Our line's lap time, smallest clearance and the CPU and wall seconds its planning took."""
    cpu, wall = time.process_time(), time.perf_counter()
    raceline = plan_raceline(track, params, vehicle_width=vehicle_width, objective=objective)
    return {"laptime_s": round(raceline.lap_time, 3),
            "min_clearance_m": round(float(clearance(track, raceline.line.xy).min()), 3),
            "plan_cpu_s": round(time.process_time() - cpu, 3), "plan_wall_s": round(time.perf_counter() - wall, 3)}


def circuit_rows(folder: Path, params: VehicleParams, objective: str) -> list[dict]:
    """The comparison on the track from the map's walls and on the one from the database's center line."""
    name = folder.name
    map_yaml = folder / f"{name}_map.yaml"
    database = database_line(map_yaml, name)
    limits, width = SpeedLimits.from_params(params), params.width + 2 * SAFETY_MARGIN
    centerline = folder / f"{name}_centerline.csv"
    sources = [("map", None)] + ([("database_centerline", centerline)] if centerline.is_file() else [])
    rows = []
    for source, csv in sources:
        track = load_track(map_yaml, centerline_csv=csv)
        load = round(os.getloadavg()[0], 2)
        ours = planned(track, params, width, objective)
        compared = compare_with_database(track, database, limits, width)
        # Ours with the database's own room: twice its smallest clearance wide, less a millimetre for the rounding
        # (none where the database's line touches an edge, or where our planner cannot keep that clearance).
        try:
            at_theirs = planned(track, params, 2 * (compared["database_min_clearance_m"] - 0.001), objective)
        except ValueError as error:
            print(f"{name} ({source}) at the database's clearance: {error}", file=sys.stderr)
            at_theirs = None
        rows.append({"circuit": name, "track_from": source, "length_m": round(track.length, 1), "load_average": load,
                     "ours": ours, **compared, "ours_at_database_clearance": at_theirs})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    parser.add_argument("--maps-dir", type=cli_errors.existing_folder, default=MAPS,
                        help="folder of circuit folders <name>/ holding <name>_map.yaml and <name>_raceline.csv")
    parser.add_argument("--objective", choices=OBJECTIVES, default="lap_time", help="our racing line's objective")
    args = parser.parse_args()
    folders = [folder for folder in sorted(args.maps_dir.iterdir())
               if (folder / f"{folder.name}_map.yaml").is_file()
               and database_line(folder / f"{folder.name}_map.yaml", folder.name) is not None]
    if not folders:
        parser.error(f"--maps-dir {args.maps_dir} holds no <name>/<name>_map.yaml with the database's "
                     f"<name>_raceline.csv")

    params = VehicleParams()
    rows = []
    print(f"{'circuit':12s} {'track from':20s} {'ours s':>8s} {'db s':>8s} {'db held s':>9s} {'db clr m':>8s} "
          f"{'at db clr s':>11s} {'plan CPU s':>10s} {'load':>5s}")
    for folder in folders:
        for row in circuit_rows(folder, params, args.objective):
            rows.append(row)
            held, roomy = row["database_raceline_laptime_at_clearance_s"], row["ours_at_database_clearance"]
            held = "-" if held is None else f"{held:.3f}"
            roomy = "-" if roomy is None else f"{roomy['laptime_s']:.3f}"
            print(f"{row['circuit']:12s} {row['track_from']:20s} {row['ours']['laptime_s']:8.3f} "
                  f"{row['database_raceline_laptime_s']:8.3f} {held:>9s} {row['database_min_clearance_m']:8.3f} "
                  f"{roomy:>11s} "
                  f"{row['ours']['plan_cpu_s']:10.2f} {row['load_average']:5.2f}", flush=True)
    ours = [row["ours"]["laptime_s"] for row in rows]
    summary = {
        "benchmark": "raceline", "objective": args.objective, "vehicle_width_m": params.width + 2 * SAFETY_MARGIN,
        "rows": rows,
        # At equal clearance: ours against the database's line held in our margin, and ours with its room.
        "ours_never_slower_at_our_clearance": all(
            row["database_raceline_laptime_at_clearance_s"] is None
            or t <= row["database_raceline_laptime_at_clearance_s"] for row, t in zip(rows, ours)),
        "ours_never_slower_at_database_clearance": all(
            row["ours_at_database_clearance"] is not None
            and row["ours_at_database_clearance"]["laptime_s"] <= row["database_raceline_laptime_s"] for row in rows),
        "max_plan_cpu_s": max(row["ours"]["plan_cpu_s"] for row in rows),
        "load_average": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
        "command": shlex.join(["python", "scripts/bench_raceline.py", *sys.argv[1:]]),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
