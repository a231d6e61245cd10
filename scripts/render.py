"""Renders one episode of an agent offscreen to an H.264 MP4 (chase and/or top-down camera).

    python scripts/render.py pure_pursuit --track oval_small --simulator kinematic --camera both --rays --out lap.mp4
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from f1tenth_mj import render  # first: it chooses the OpenGL back end before mujoco is imported
from f1tenth_mj import cli_errors, files
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.evaluation import benchmark


def parse_args(argv=None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("agent", help="pure_pursuit, follow_the_gap, or a training run folder (RUN_DIR[:CHECKPOINT])")
    benchmark.add_setup_flags(parser)
    parser.add_argument("--episode", type=cli_errors.nonnegative_int, default=0,
                        help="episode index of the evaluation to render")
    parser.add_argument("--camera", default="chase", choices=render.CAMERAS, help="view; both puts them side by side")
    parser.add_argument("--rays", action="store_true", help="draw the range-finder beams")
    parser.add_argument("--raceline", action="store_true", help="draw the racing line")
    parser.add_argument("--fps", type=cli_errors.positive_int, default=30, help="frames per simulated second")
    parser.add_argument("--width", type=cli_errors.positive_int, default=640,
                        help="width of one camera's image (px, even)")
    parser.add_argument("--height", type=cli_errors.positive_int, default=480, help="height of the images (px, even)")
    parser.add_argument("--out", required=True, type=Path, help="output MP4")
    parser.add_argument("--force", action="store_true", help="replace the output file if it exists")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        if args.out.suffix.lower() != ".mp4":
            raise ValueError(f"--out {args.out} must end in .mp4 (the video is H.264 in MP4)")
        cli_errors.check_output_file(args.out, args.force)
        args.setup = benchmark.setup_from_flags(args.agent, args)
        args.evaluator = benchmark.Evaluator(args.setup)
    return args


def main(argv=None) -> dict:
    """Renders the episode to the video (written whole or not at all) and prints a line of JSON about it."""
    args = parse_args(argv)
    start = time.perf_counter()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with files.replacing(args.out) as video:
        frames, outcome = render.render_episode(args.evaluator, video, args.episode, args.camera, args.width,
                                                args.height, args.fps, args.rays, args.raceline)
    wall = time.perf_counter() - start
    result = dict(out=str(args.out), outcome=outcome, frames=frames, video_s=round(frames / args.fps, 2),
                  wall_s=round(wall, 2), frames_per_wall_s=round(frames / wall, 1))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    cli_errors.run(main)
