"""Training speed: env steps per second of the real training loop in both simulators (one agent), agent steps
per second of a population trained in one process, and the cost of one TD3 update (TorchRL, as the loop runs
it, and the same update in plain PyTorch: the floor). Figures on the wall clock and on this process's CPU
time (`*_cpu`), which a busy machine inflates less; the load average is printed beside them. The last line
printed is a JSON summary; --readme writes the README's training speed table from it.

    python scripts/bench_train.py [--track NAME_OR_YAML] [--steps 3000] [--population 6] [--readme]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from f1tenth_mj.cli import HelpFormatter
from f1tenth_mj.readme import replace_block
from f1tenth_mj.rl.speed import training_benchmark

README = Path(__file__).resolve().parents[1] / "README.md"


def positive(text: str) -> int:
    """An integer >= 1 (argparse type)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def table(r: dict) -> str:
    """The README's training speed table of a benchmark result."""
    return "\n".join([
        f"Measured with `python scripts/bench_train.py --steps {r['steps_per_run']} --population {r['population']}` on "
        f"`{r['track']}` ({r['cpu_count']} cores, load average {r['load_average'][0]} before, {r['load_average'][1]} after): "
        "environment steps per wall second of the real training loop (per CPU second in brackets).",
        "",
        "| what | figure |",
        "|---|---|",
        f"| one agent, kinematic | {r['train_kinematic_steps_per_s']:,} ({r['train_kinematic_steps_per_s_cpu']:,}) steps/s |",
        f"| one agent, MuJoCo | {r['train_mujoco_steps_per_s']:,} ({r['train_mujoco_steps_per_s_cpu']:,}) steps/s |",
        f"| population of {r['population']} in one process, kinematic | {r['population_agent_steps_per_s']:,} "
        f"({r['population_agent_steps_per_s_cpu']:,}) agent-steps/s |",
        f"| one TD3 update, one agent (TorchRL TD3Loss) | {r['update_ms']} ms CPU |",
        f"| one TD3 update, population of {r['population']} | {r['population_update_ms']} ms CPU "
        f"({r['population_update_ms'] / r['population']:.2f} per agent) |",
        f"| the same update in plain PyTorch, one agent (floor) | {r['plain_update_ms']} ms CPU |",
    ])


def main() -> None:
    """Run the benchmark, print the JSON summary last."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--track", default="oval_small", help="Built-in track name or map YAML.")
    parser.add_argument("--steps", type=positive, default=3000, help="Training steps per measured run (and agent).")
    parser.add_argument("--population", type=positive, default=6, help="Agents of the population measurement.")
    parser.add_argument("--readme", action="store_true", help="Write the README's training speed table.")
    args = parser.parse_args()
    result = training_benchmark(args.track, args.steps, args.population)
    if args.readme:
        replace_block(README, "bench_train", table(result))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
