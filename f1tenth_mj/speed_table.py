"""The README's speed table, made from the JSON summaries that the speed benchmarks save (scripts/bench.py, ...).

A benchmark saves its summary as `results/speed/<benchmark>.json`: each figure under the key of its row, the
same figure per CPU second under `<key>_cpu`, the 1-minute load average of the machine when it was measured
under `loads[<key>]`, and the command, track and time of the run. The table has one row per figure of every
saved summary, benchmarks in the order of ROWS; a benchmark adds rows by adding its entry to ROWS.
"""

from __future__ import annotations

import collections
import dataclasses
import json
from pathlib import Path

SPEED_DIR = Path(__file__).resolve().parents[1] / "results" / "speed"
"""Where the benchmarks save their summaries (`<benchmark>.json`)."""


@dataclasses.dataclass(frozen=True)
class Row:
    """One figure of a benchmark summary in the table."""

    what: str
    """What runs, e.g. `MuJoCo car`."""
    setting: str
    """How, e.g. `10 beams at 10 Hz`; `{name}` takes the summary's entry `name`."""
    key: str
    """Summary key of the figure (per wall-clock second); `<key>_cpu` holds it per CPU second."""
    unit: str = "simulated s"
    """What the figure counts per second."""


ROWS: dict[str, tuple[Row, ...]] = {
    "simulators": (
        Row("MuJoCo car", "the paper's 10 beams at 10 Hz", "mujoco_rtf_10"),
        Row("MuJoCo car", "1080-beam 270-degree LiDAR at 40 Hz", "mujoco_rtf_1080"),
        Row("kinematic model, one car", "the paper's 10 beams at 10 Hz", "kinematic_rtf_10"),
        Row("kinematic model, one car", "1080-beam 270-degree LiDAR at 40 Hz", "kinematic_rtf_1080"),
        Row("kinematic model, batched", "{cars} cars, 10 beams at 10 Hz", "kinematic_batched_rtf_10", "car-seconds"),
    ),
    "training": (
        Row("training loop, one agent", "kinematic, TD3 (TorchRL)", "train_kinematic_steps_per_s", "env steps"),
        Row("training loop, one agent", "MuJoCo car, TD3 (TorchRL)", "train_mujoco_steps_per_s", "env steps"),
        Row("training loop, population", "{population} agents in one process, kinematic", "population_agent_steps_per_s",
            "agent steps"),
        Row("training loop, protocol", "{protocol_runs} kinematic runs, {protocol_workers} worker processes",
            "protocol_agent_steps_per_s", "agent steps"),
        Row("TD3 update", "one agent, TorchRL TD3Loss", "updates_per_s", "updates"),
        Row("TD3 update", "population of {population}, one TD3Loss call", "population_updates_per_s", "agent updates"),
        Row("TD3 update", "one agent, plain PyTorch (the floor)", "plain_updates_per_s", "updates"),
        Row("TD3 update", "population of {population}, plain PyTorch (the floor)", "plain_population_updates_per_s",
            "agent updates"),
    ),
}
"""The rows of each benchmark, by the `benchmark` name of its summary."""


def save_summary(summary: dict, folder: Path = SPEED_DIR) -> Path:
    """Writes a benchmark's summary to folder/<benchmark>.json (replacing that benchmark's last one); returns the path."""
    name = summary.get("benchmark")
    if name not in ROWS:
        raise ValueError(f"summary of unknown benchmark {name!r}: known are {sorted(ROWS)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    path.write_text(json.dumps(summary, indent=1) + "\n")
    return path


def load_summaries(folder: Path = SPEED_DIR) -> list[dict]:
    """The saved summaries of the benchmarks of ROWS, in its order (those never saved are left out)."""
    folder = Path(folder)
    return [json.loads((folder / f"{name}.json").read_text()) for name in ROWS if (folder / f"{name}.json").exists()]


def _figure(value) -> str:
    if value is None:
        return "-"
    return f"{value:,.0f}" if value >= 1000 else f"{value:.1f}" if value < 100 else f"{value:.0f}"


def speed_table(summaries: list[dict]) -> str:
    """Markdown: the table of every figure of the summaries, and the command each benchmark ran."""
    lines = [
        "Figures per wall-clock second on one core (seconds simulated, steps, updates: see unit), per CPU second of",
        "the benchmark's process (which other jobs sharing the machine inflate less), and the machine's 1-minute",
        "load average when each figure was measured (a load near the run's CPU count, given below, or above it",
        "slows every figure).",
        "",
        "| what | setting | per wall-clock second | per CPU second | unit | load average |",
        "|---|---|---|---|---|---|",
    ]
    runs = []
    for summary in summaries:
        name = summary.get("benchmark")
        if name not in ROWS:
            raise ValueError(f"summary of unknown benchmark {name!r}: known are {sorted(ROWS)}")
        loads = summary.get("loads", {})
        for row in ROWS[name]:
            load = loads.get(row.key)
            lines.append(f"| {row.what} | {row.setting.format_map(collections.defaultdict(lambda: '?', summary))} | {_figure(summary.get(row.key))} | "
                         f"{_figure(summary.get(f'{row.key}_cpu'))} | {row.unit} | "
                         f"{'-' if load is None else f'{load:.2f}'} |")
        runs.append(f"{name}: `{summary.get('command', '?')}` on `{summary.get('track', '?')}`, "
                    f"{summary.get('date', '?')}, {summary.get('cpus', '?')} CPUs")
    return "\n".join(lines + [""] + [f"- {run}" for run in runs]) + "\n"
