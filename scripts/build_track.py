"""Builds a track from a map: center line CSV, MuJoCo scene, racing line and figures; prints a JSON summary last."""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from f1tenth_mj import cli_errors, scene
from f1tenth_mj.assets import resolve_map
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.grid_cleaning import CleaningLimits
from f1tenth_mj.plan.mincurv import clearance
from f1tenth_mj.plan.raceline import (DATABASE_COMPARISON, OBJECTIVES, SAFETY_MARGIN, centerline_plan,
                                      compare_with_database, database_line, plan_raceline)
from f1tenth_mj.plan.speed import SpeedLimits
from f1tenth_mj.plots import plot_raceline, plot_track
from f1tenth_mj.track import load_track
from f1tenth_mj.vehicle import VehicleParams


def parse_point(text: str) -> tuple[float, float]:
    """'X,Y' in metres as a pair of floats."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("map", metavar="MAP_OR_NAME", help="map YAML path, map name (see --maps-dir) or built-in track name")
    cli_errors.add_maps_dir_flag(parser)
    parser.add_argument("--out", type=Path, required=True, help="folder to write the outputs into")
    parser.add_argument("--centerline", type=Path, help="center-line CSV (race-track database format) to use instead of extracting")
    parser.add_argument("--direction", choices=("ccw", "cw"),
                        help="driving direction (default: that of the center-line or racing-line CSV given or "
                             "beside the map, else ccw)")
    parser.add_argument("--start", type=parse_point,
                        help="start point X,Y (m); s = 0 at its projection (default: the CSV's first point, else "
                             "the world origin if on the track, else the middle of the longest straight)")
    parser.add_argument("--max-gap", type=float, default=CleaningLimits().max_gap,
                        help="widest opening in a wall (m) closed before the track is extracted")
    parser.add_argument("--no-clean", action="store_true",
                        help="extract the track from the grid as it is (no gaps closed, no specks or lines removed)")
    params = VehicleParams()
    parser.add_argument("--v-max", type=float, default=params.max_speed, help="speed limit of the profiles (m/s)")
    parser.add_argument("--a-max", type=float, default=params.max_lateral_accel,
                        help="friction circle radius of the profiles (m/s^2)")
    parser.add_argument("--vehicle-width", type=float, default=params.width + 2 * SAFETY_MARGIN,
                        help="width (m), safety margins included, that the racing line keeps inside the track")
    parser.add_argument("--objective", choices=OBJECTIVES, default="min_curvature",
                        help="racing line: least squared curvature, or least TOPPRA lap time over blends of it "
                             "with the shortest line")
    args = parser.parse_args()

    try:
        cleaning = None if args.no_clean else CleaningLimits(max_gap=args.max_gap)
        map_yaml = resolve_map(args.map, args.maps_dir)
        track = load_track(map_yaml, direction=args.direction, start=args.start, centerline_csv=args.centerline,
                           cleaning=cleaning)
        spec = scene.track_spec(track)
        spec.compile()  # fail here, not in whoever loads track.xml
        limits = SpeedLimits.from_params(params, v_max=args.v_max, a_max=args.a_max)
        started = time.perf_counter()
        raceline = plan_raceline(track, params, vehicle_width=args.vehicle_width, limits=limits,
                                 objective=args.objective)
        plan_seconds = time.perf_counter() - started
        center = centerline_plan(track, params, limits=limits)
        database = database_line(map_yaml, track.name)
        compared = None if database is None else compare_with_database(track, database, limits, args.vehicle_width)
    except ValueError as error:
        sys.exit(f"build_track: {error}")

    args.out.mkdir(parents=True, exist_ok=True)
    outputs = {
        "centerline": track.write_centerline_csv(args.out / "centerline.csv"),
        "scene": args.out / "track.xml",
        "figure": args.out / "track.png",
        "raceline": raceline.write_csv(args.out / "raceline.csv"),
        "raceline_figure": args.out / "raceline.png",
    }
    outputs["scene"].write_text(scene.scene_xml(spec))
    plot_track(track).figure.savefig(outputs["figure"], dpi=150)
    plot_raceline(track, raceline).figure.savefig(outputs["raceline_figure"], dpi=150)

    width = track.w_left + track.w_right
    summary = {
        "track": track.name,
        "direction": track.direction,
        "direction_from": track.direction_from,
        "map_defaults": list(track.map.defaulted),
        "cleaning": track.cleaning.summary() if track.cleaning else None,
        "centerline_length_m": round(track.length, 3),
        "min_width_m": round(float(width.min()), 3),
        "max_width_m": round(float(width.max()), 3),
        "start_pose": [round(v, 3) for v in track.start_pose],
        "raceline_length_m": round(raceline.line.length, 3),
        "raceline_laptime_s": round(raceline.lap_time, 3),
        "centerline_laptime_s": round(center.lap_time, 3),
        "objective": args.objective,
        # The race-track database's own line beside the map, timed with the same profile: as it is, and held as
        # far from the edges as ours (it was planned for another car and may come closer).
        **(compared or dict.fromkeys(DATABASE_COMPARISON)),
        "max_abs_curvature": round(float(np.abs(raceline.line.curvature).max()), 4),
        "min_clearance_m": round(float(clearance(track, raceline.line.xy).min()), 3),
        "plan_seconds": round(plan_seconds, 3),
        "outputs": {key: str(path) for key, path in outputs.items()},
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
