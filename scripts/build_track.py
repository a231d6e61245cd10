"""Builds a track from a map: center line CSV, MuJoCo scene and a figure; prints a JSON summary last."""

import argparse
import json
import sys
from pathlib import Path

from f1tenth_mj import scene
from f1tenth_mj.plots import plot_track
from f1tenth_mj.track import load_track


def parse_point(text: str) -> tuple[float, float]:
    """'X,Y' in metres as a pair of floats."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("map", metavar="MAP_OR_NAME", help="map YAML path or built-in track name")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the outputs into")
    parser.add_argument("--centerline", type=Path, help="center-line CSV (race-track database format) to use instead of extracting")
    parser.add_argument("--direction", choices=("ccw", "cw"), help="driving direction (default: the CSV's, else ccw)")
    parser.add_argument("--start", type=parse_point, help="start point X,Y (m); s = 0 at its projection")
    args = parser.parse_args()

    try:
        track = load_track(args.map, direction=args.direction, start=args.start, centerline_csv=args.centerline)
        spec = scene.track_spec(track)
        spec.compile()  # fail here, not in whoever loads track.xml
    except ValueError as error:
        sys.exit(f"build_track: {error}")

    args.out.mkdir(parents=True, exist_ok=True)
    outputs = {
        "centerline": track.write_centerline_csv(args.out / "centerline.csv"),
        "scene": args.out / "track.xml",
        "figure": args.out / "track.png",
    }
    outputs["scene"].write_text(scene.scene_xml(spec))
    plot_track(track).figure.savefig(outputs["figure"], dpi=150)

    width = track.w_left + track.w_right
    summary = {
        "track": track.name,
        "centerline_length_m": round(track.length, 3),
        "min_width_m": round(float(width.min()), 3),
        "max_width_m": round(float(width.max()), 3),
        "start_pose": [round(v, 3) for v in track.start_pose],
        "outputs": {key: str(path) for key, path in outputs.items()},
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
