"""Reproduce the paper end to end: train the six reward signals, benchmark them, write the results folder.

    python scripts/reproduce.py --quick --out results/quick                       # minutes, built-in track
    python scripts/reproduce.py --track ../shared/maps/porto/porto.yaml --out results/porto   # the full protocol
    python scripts/reproduce.py --track ... --out results/porto --engine ray --address auto   # on a Ray cluster
    python scripts/reproduce.py --track ... --out results/porto --simulators kinematic --preset paper_code \
        --exploration-kind ou --exploration-noise 0.3 --warmup-policy actor   # in the authors' environment

Every training setting of scripts/train.py besides a run's identity and length is a flag here too, applied to
every run (and recorded in protocol.json); the baselines race in the runs' --preset with its changes.
--simulator-preset-changes gives one simulator's runs and baselines more changes (the MuJoCo car at the speed its
tyres hold); an agent raced in the other simulator (the transfer) keeps its own run's settings.

Rerunning after an interruption skips what is finished and continues what is not; nothing is deleted
unless --fresh. The summary JSON is printed last.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco: videos render offscreen

import tasks as suite  # noqa: E402
from f1tenth_mj import cli_errors  # noqa: E402
from f1tenth_mj.assets import track_argument  # noqa: E402
from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.engines import ENGINES  # noqa: E402
from f1tenth_mj.experiments import PROTOCOL_SETTINGS, Protocol, check_protocol, readme_tables, reproduce  # noqa: E402
from f1tenth_mj.readme import check_block, replace_block  # noqa: E402
from f1tenth_mj.rl.config import add_config_flags, given_flags  # noqa: E402
from f1tenth_mj.sim import SIMULATORS  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; unset options keep the protocol's (or --quick's) defaults."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--track", help="built-in track name, map name (see --maps-dir) or map YAML "
                                        "(default: oval_small with --quick)")
    cli_errors.add_maps_dir_flag(parser)
    parser.add_argument("--quick", action="store_true", help="small version: one seed, few steps and laps")
    parser.add_argument("--out", type=Path, required=True, help="results folder")
    parser.add_argument("--tasks", nargs="+", choices=suite.ALL_TASKS, metavar="TASK",
                        help=f"reward signals to train (default: all six: {', '.join(suite.ALL_TASKS)})")
    parser.add_argument("--seeds", type=cli_errors.nonnegative_int, nargs="+", help="training seeds (default 0 1 2)")
    parser.add_argument("--simulators", nargs="+", choices=SIMULATORS, help="simulators (default: kinematic mujoco)")
    parser.add_argument("--steps", type=cli_errors.positive_int, help="training steps per run (default 100000)")
    parser.add_argument("--laps-no-obstacles", type=cli_errors.positive_int,
                        help="Benchmark 1 episodes per agent (default 10)")
    parser.add_argument("--laps-obstacles", type=cli_errors.positive_int,
                        help="Benchmark 2 episodes per agent (default 1000)")
    parser.add_argument("--workers", type=cli_errors.positive_int, help="parallel processes (default 2)")
    parser.add_argument("--engine", choices=ENGINES, default="local",
                        help="where the work runs: local processes (default) or a Ray cluster")
    parser.add_argument("--address", help="Ray cluster to join with --engine ray: auto or HOST:PORT (default: start one here)")
    parser.add_argument("--fresh", action="store_true", help="discard the runs and evaluations in --out and start over")
    parser.add_argument("--simulator-preset-changes", type=cli_errors.json_object, metavar="JSON",
                        help="changes to the preset for one simulator's runs and baselines, on top of "
                             "--preset-changes, by simulator (e.g. '{\"mujoco\": {\"speed_scale\": 0.7}}')")
    parser.add_argument("--readme", type=Path, help="also write the result tables into this Markdown file's --block")
    parser.add_argument("--block", default="results",
                        help="name of the --readme block to fill, <!-- NAME:begin --> ... <!-- NAME:end --> (default results)")
    add_config_flags(parser, exclude=PROTOCOL_SETTINGS)
    args = parser.parse_args(argv)
    if args.track is None and not args.quick:
        parser.error("give --track MAP_OR_NAME, or --quick for the built-in oval_small")
    if args.address is not None and args.engine != "ray":
        parser.error(f"--address {args.address} needs --engine ray")
    with cli_errors.usage(parser):  # everything checked before hours of work and before any file is written
        if args.track is not None:
            args.track = track_argument(args.track, args.maps_dir)
        args.protocol = protocol_from_flags(args)
        check_protocol(args.protocol)
        if args.readme:
            check_block(args.readme, args.block)
        cli_errors.check_writable(args.out)
    return args


def protocol_from_flags(args) -> Protocol:
    """The protocol (or --quick's) with the options given."""
    protocol = Protocol.quick(args.track or "oval_small") if args.quick else Protocol(track=args.track)
    overrides = {name: getattr(args, name) for name in
                 ("tasks", "seeds", "simulators", "steps", "laps_no_obstacles", "laps_obstacles", "workers",
                  "simulator_preset_changes")
                 if getattr(args, name) is not None}
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return dataclasses.replace(protocol, **overrides, training=given_flags(args))


def main(argv=None) -> dict:
    """Builds the protocol from the flags and runs it."""
    args = parse_args(argv)
    protocol = args.protocol
    summary = reproduce(protocol, args.out, engine=args.engine, address=args.address, fresh=args.fresh)
    if args.readme:
        replace_block(args.readme, args.block, readme_tables(summary, args.out, args.readme))
    line = {"out": str(args.out), "track": protocol.track, "tables": list(summary["tables"]),
            "video": summary.get("video", {}).get("file")}
    print(json.dumps(line))
    return summary


if __name__ == "__main__":
    cli_errors.run(main)
