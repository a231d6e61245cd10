"""Whether the range finder sees a task's obstacles in time to steer around them at the racing line's speed: the
share of the task's obstacle layouts (and squares) that pass f1tenth_mj/evaluation/avoidability.py's sight test,
an upper bound on any agent's completion with obstacles. One JSON line per beam count; the last one summarises.

    python scripts/avoidability.py --track ../shared/maps/porto/porto.yaml [--episodes 1000] [--num-beams 10 20]
"""

from __future__ import annotations

import argparse
import json
import sys

import tasks
from f1tenth_mj import cli_errors
from f1tenth_mj.assets import track_argument
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.envs import load_course
from f1tenth_mj.evaluation.avoidability import avoidability
from f1tenth_mj.presets import PRESETS


def main(argv: list[str] | None = None) -> None:
    """Check the arguments, judge every layout, print one JSON line per beam count and a summary last."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--task", default="cth_mincurve", choices=tasks.ALL_TASKS, help="task whose layouts are judged")
    parser.add_argument("--track", default="oval_small", help="built-in track name or map YAML")
    parser.add_argument("--maps-dir", default=None, help="folder of your maps (--track NAME)")
    parser.add_argument("--preset", default="testbed", choices=list(PRESETS), help="environment preset")
    parser.add_argument("--episodes", type=cli_errors.positive_int, default=1000, help="obstacle layouts judged")
    parser.add_argument("--seed", type=cli_errors.nonnegative_int, default=0, help="seed of the layouts")
    parser.add_argument("--num-beams", nargs="+", type=cli_errors.positive_int, default=None,
                        help="beam counts to judge (default: the preset's)")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        args.track = track_argument(args.track, args.maps_dir)
        load_course(str(args.track))
    results = [avoidability(args.task, args.track, args.preset, args.episodes, args.seed, beams)
               for beams in (args.num_beams or [None])]
    for result in results:
        print(json.dumps(result))
    summary = {"command": " ".join(["python scripts/avoidability.py", *sys.argv[1:]]),
               "avoidable_layouts": {str(r["num_beams"]): r["avoidable_layouts"] for r in results},
               "avoidable_layouts_grip": {str(r["num_beams"]): r["avoidable_layouts_grip"] for r in results}}
    print(json.dumps(summary))


if __name__ == "__main__":
    cli_errors.run(main)
