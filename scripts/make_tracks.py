"""Draws the built-in tracks into assets/tracks/<name>/map.yaml + map.png."""

import argparse

from f1tenth_mj import trackgen
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.assets import TRACKS_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("names", nargs="*", help="tracks to draw (default: all built-in specs)")
    args = parser.parse_args()
    for name in args.names or trackgen.BUILTIN:
        if name not in trackgen.BUILTIN:
            parser.error(f"unknown track {name!r}; known: {', '.join(trackgen.BUILTIN)}")
        spec = trackgen.write_track(trackgen.BUILTIN[name], TRACKS_DIR / name / "map.yaml")
        print(f"{name}: {spec.shape[1]}x{spec.shape[0]} cells -> {spec.yaml_path}")


if __name__ == "__main__":
    main()
