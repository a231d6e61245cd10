"""The transfer matrix: agents trained in one simulator, evaluated in each, cell by (trained in, evaluated in).

A cell pools the episodes of every agent trained in its row's simulator; its drop is measured from the
row's diagonal cell (the same agents at home): completion lost and lap time gained.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from f1tenth_mj.evaluation.benchmark import SIMULATORS, Episode, summarize


def trained_in(run_dir) -> str:
    """The simulator a training run trained in, from its `config.json`."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ValueError(f"{run_dir!r} is not a training run directory (no config.json)")
    simulator = json.loads(path.read_text())["env"]["simulator"]
    if simulator not in SIMULATORS:
        raise ValueError(f"{path}: unknown simulator {simulator!r}; expected one of {', '.join(SIMULATORS)}")
    return simulator


def _cell(trained: str, evaluated: str, agents: list[str], episodes: list[Episode]) -> dict:
    cell = dict(trained_in=trained, evaluated_in=evaluated, agents=len(agents), episodes=len(episodes))
    if episodes:
        summary = summarize(episodes)
        cell.update({key: summary[key] for key in ("completed", "crashed", "timeouts", "physics_failures",
                                                     "completion_rate", "mean_laptime_s")})
    else:
        cell.update(completed=0, crashed=0, timeouts=0, physics_failures=0, completion_rate=None, mean_laptime_s=None)
    return cell


def transfer_matrix(results: dict[tuple[str, str], list[Episode]], homes: dict[str, str]) -> list[dict]:
    """A cell for every (trained in, evaluated in) pair of SIMULATORS from {(agent, evaluated in): episodes}.

    `homes` maps each agent to the simulator it trained in; every agent needs episodes in every simulator.
    """
    for agent, home in homes.items():
        if home not in SIMULATORS:
            raise ValueError(f"agent {agent!r} trained in unknown simulator {home!r}")
        missing = [sim for sim in SIMULATORS if (agent, sim) not in results]
        if missing:
            raise ValueError(f"agent {agent!r} has no episodes in {', '.join(missing)}")
    cells = []
    for trained in SIMULATORS:
        agents = [a for a, home in homes.items() if home == trained]
        row = [_cell(trained, evaluated, agents, [e for a in agents for e in results[(a, evaluated)]])
               for evaluated in SIMULATORS]
        home_cell = row[SIMULATORS.index(trained)]
        for cell in row:
            cell["completion_drop"] = _difference(home_cell["completion_rate"], cell["completion_rate"])
            cell["laptime_increase_s"] = _difference(cell["mean_laptime_s"], home_cell["mean_laptime_s"])
        cells.extend(row)
    return cells


def agent_transfer_rows(results: dict[tuple[str, str], list[Episode]], homes: dict[str, str]) -> list[dict]:
    """One row per agent and evaluation simulator, with the drop from the agent's own simulator."""
    rows = []
    for agent, home in homes.items():
        at_home = summarize(results[(agent, home)])
        for evaluated in SIMULATORS:
            summary = summarize(results[(agent, evaluated)])
            rows.append(dict(
                agent=agent, trained_in=home, evaluated_in=evaluated, episodes=summary["laps"],
                completion_rate=summary["completion_rate"], mean_laptime_s=summary["mean_laptime_s"],
                completion_drop=at_home["completion_rate"] - summary["completion_rate"],
                laptime_increase_s=_difference(summary["mean_laptime_s"], at_home["mean_laptime_s"]),
            ))
    return rows


def _difference(a, b) -> float | None:
    return None if a is None or b is None else float(np.float64(a) - np.float64(b))
