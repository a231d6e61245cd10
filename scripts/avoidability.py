"""Whether the range finder sees a task's obstacles in time to steer around them at the racing line's speed: the
share of the task's obstacle layouts (and squares) that pass f1tenth_mj/evaluation/avoidability.py's sight test,
an upper bound on any agent's completion with obstacles. One JSON line per beam count; the last one summarises.
--agent RUN_DIR[:STEP] judges that run's own task (track, preset, beams) instead, and races the checkpoint (default
its last) over --laps laps of it, counting how they end: a lap, a crash into a square the racing line runs
through (one to swerve round), into a square beside the line, into a wall; and how many of the square crashes
came passing the square on its side with less room (square_narrower_side) and how many with the square out of
the range finder's view (square_out_of_view: beside or behind the car); of the wall crashes, how many came
while passing a square (wall_passing_square), and how many of those on its narrower side (wall_narrower_side).
--teacher ORACLE (search, search_in_sight, search_fine, search_fine_in_sight) races the laps again with that
oracle labelling every decision, and reports how closely the agent follows it (`evaluation.agreement`: DAgger's
check of a pupil on its own laps).

    python scripts/avoidability.py --track ../shared/maps/porto/porto.yaml [--episodes 1000] [--num-beams 10 20]
    python scripts/avoidability.py --agent results/ablation/runs/ou03/cth_mincurve/seed_0 --laps 200
    python scripts/avoidability.py --agent RUN_DIR --laps 20 --episodes 20 --teacher search_in_sight
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import tasks
from f1tenth_mj import cli_errors
from f1tenth_mj.assets import track_argument
from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.envs import load_course
from f1tenth_mj.evaluation.agents import run_track
from f1tenth_mj.evaluation.agreement import oracle_agreement
from f1tenth_mj.evaluation.avoidability import avoidability, crash_causes
from f1tenth_mj.evaluation.benchmark import Evaluator, Setup
from f1tenth_mj.planners.search import ORACLES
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
    parser.add_argument("--agent", default=None, metavar="RUN_DIR[:STEP]",
                        help="a training run whose task is judged and whose checkpoint races --laps laps of it")
    parser.add_argument("--laps", type=cli_errors.positive_int, default=200, help="laps the --agent races")
    parser.add_argument("--teacher", default=None, choices=ORACLES,
                        help="an oracle that labels every decision of the --agent's laps (kinematic runs only)")
    args = parser.parse_args(argv)
    with cli_errors.usage(parser):
        if args.teacher is not None and args.agent is None:
            raise ValueError(f"--teacher {args.teacher} labels an agent's laps: give --agent RUN_DIR[:STEP]")
        if args.agent is not None:
            args.run, args.step = _run_checkpoint(args.agent)
            env = json.loads((args.run / "config.json").read_text())["env"]
            args.task, args.preset = env["task"], env.get("preset", args.preset)
            args.track = run_track(args.run, env["track"])
            args.simulator = env["simulator"]
            args.num_beams = [env["num_beams"]] if env.get("num_beams") else None
            if args.teacher is not None and args.simulator != "kinematic":
                raise ValueError(f"--teacher {args.teacher} predicts with the kinematic model; {args.run} races in "
                                 f"{args.simulator!r}")
        args.track = track_argument(args.track, args.maps_dir)
        load_course(str(args.track))
    results = [avoidability(args.task, args.track, args.preset, args.episodes, args.seed, beams)
               for beams in (args.num_beams or [None])]
    for result in results:
        print(json.dumps(result))
    summary = {"command": " ".join(["python scripts/avoidability.py", *sys.argv[1:]]),
               "avoidable_layouts": {str(r["num_beams"]): r["avoidable_layouts"] for r in results},
               "avoidable_layouts_grip": {str(r["num_beams"]): r["avoidable_layouts_grip"] for r in results}}
    if args.agent is not None:
        evaluator = Evaluator(Setup(f"{args.run}:{args.step}", str(args.track), args.simulator, True, args.seed))
        causes = crash_causes(evaluator, args.laps)
        summary.update(agent=str(args.run), step=args.step, laps=args.laps, endings=causes)
        if args.teacher is not None:
            summary[args.teacher] = oracle_agreement(evaluator, args.laps, args.teacher)
    print(json.dumps(summary))


def _run_checkpoint(text: str) -> tuple[Path, int]:
    """RUN_DIR[:STEP] as (run folder, step): the run's last checkpoint when no step is given."""
    from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only for a run)

    folder, _, step = text.partition(":")
    run = Path(folder)
    if not (run / "config.json").is_file():
        raise ValueError(f"--agent {text}: {run} is not a training run (no config.json)")
    steps = checkpoint.checkpoint_steps(run)
    if not steps:
        raise ValueError(f"--agent {text}: {run} holds no checkpoint")
    if not step:
        return run, steps[-1]
    if not step.isdigit() or int(step) not in steps:
        raise ValueError(f"--agent {text}: no checkpoint at step {step!r} (steps: {', '.join(map(str, steps))})")
    return run, int(step)


if __name__ == "__main__":
    cli_errors.run(main)
