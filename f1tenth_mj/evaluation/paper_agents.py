"""The paper's six published agents in our tasks: the fidelity benchmark of the presets.

The authors published the actors of their six modification-planner agents (../shared/paper_agents/). An actor
reads the authors' 14 inputs [v / 7, delta / 0.4, v_ref / 7, delta_ref / 0.4, 10 ranges / 4 m] with a positive
steering angle turning right and beam 0 on the car's left; our tasks give the same quantities with a positive
angle turning left and beam 0 on the car's right. `PaperAgent` mirrors one into the other and back. The authors'
map of Porto is ours shifted (their origin differs); `authors_reference` carries their reference path and start
pose into our frame, so that their follower sees the path it was trained on.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import yaml

import tasks
from f1tenth_mj.envs import OUTCOMES, episode_outcome
from f1tenth_mj.planners.waypoint_follower import Waypoints

AGENTS = {
    "ModEmp": "no_racing",
    "ModCenterDis": "distance_centerline",
    "ModRefDis": "distance_mincurve",
    "ModCenterCth": "cth_centerline",
    "ModRefCth": "cth_mincurve",
    "ModSteer": "min_steering",
}
"""The published agents by file prefix, with the task of the reward signal the paper names for each."""

WEIGHTS = "{name}_porto_final_actor_state_dict.pt"
AUTHORS_MAP = "porto_authors_final.yaml"
AUTHORS_PATH = "porto_authors_final_opti.csv"


class PaperActor:
    """The authors' actor network (14 -> 200 -> 200 -> 1, ReLU, tanh) on numpy arrays."""

    def __init__(self, state: dict[str, np.ndarray]):
        try:
            self.layers = [(state[f"l{i}.weight"], state[f"l{i}.bias"]) for i in (1, 2, 3)]
        except KeyError as missing:
            raise ValueError(f"not an actor of the paper: no tensor {missing} (keys {sorted(state)})") from None

    @classmethod
    def load(cls, path: Path) -> "PaperActor":
        """The actor of a state_dict file."""
        from f1tenth_mj.rl.paper_weights import load_state_arrays  # noqa: PLC0415  (torch only to read the file)

        return cls(load_state_arrays(path))

    def __call__(self, inputs: np.ndarray) -> float:
        """The action in [-1, 1] for the authors' 14 inputs."""
        x = np.asarray(inputs, np.float64)
        for i, (weight, bias) in enumerate(self.layers):
            x = weight @ x + bias
            x = np.maximum(x, 0.0) if i < 2 else np.tanh(x)
        return float(x[0])


def authors_inputs(observation) -> np.ndarray:
    """Our task observation as the authors' 14 inputs: steering angles negated, beams in reverse order."""
    return np.concatenate([
        observation["speed"], -observation["steering"], observation["pp_speed"], -observation["pp_steering"],
        observation["ranges"][::-1],
    ]).astype(np.float64)


class PaperAgent:
    """A published actor driving our task: our observation in, our steering correction out (mirrored)."""

    def __init__(self, name: str, actor: PaperActor):
        self.name = name
        self.actor = actor

    def __call__(self, observation) -> np.ndarray:
        """The task action for a task observation."""
        return np.array([-self.actor(authors_inputs(observation))], np.float32)


def load_agent(name: str, agents_dir: Path) -> PaperAgent:
    """The published agent `name` (a key of AGENTS) from its folder."""
    if name not in AGENTS:
        raise ValueError(f"unknown paper agent {name!r}; choose from {', '.join(AGENTS)}")
    path = Path(agents_dir) / WEIGHTS.format(name=name)
    if not path.is_file():
        raise ValueError(f"no weights for {name} at {path}")
    return PaperAgent(name, PaperActor.load(path))


@dataclasses.dataclass(frozen=True)
class Reference:
    """A reference path with its start pose, in our map's frame."""

    waypoints: Waypoints
    start: tuple[float, float, float]


def authors_reference(agents_dir: Path, map_yaml: Path) -> Reference:
    """The authors' Porto reference path (open, as theirs) and start ((0, 0) heading +x) moved into map_yaml's frame.

    Both maps place the same image; the shift between frames is the difference of their origins.
    """
    agents_dir = Path(agents_dir)
    ours = yaml.safe_load(Path(map_yaml).read_text())["origin"]
    theirs = yaml.safe_load((agents_dir / AUTHORS_MAP).read_text())["origin"]
    shift = np.array(ours[:2], np.float64) - np.array(theirs[:2], np.float64)
    path = np.loadtxt(agents_dir / AUTHORS_PATH, delimiter=",", ndmin=2)
    if path.shape[1] != 6:
        raise ValueError(f"{agents_dir / AUTHORS_PATH}: expected 6 columns (s, x, y, theta, kappa, v), got {path.shape[1]}")
    waypoints = Waypoints(path[:, 1:3] + shift, path[:, 5], closed=False)
    return Reference(waypoints, (float(shift[0]), float(shift[1]), 0.0))


def authors_results(agents_dir: Path) -> dict[str, dict[str, float]]:
    """The authors' own simulator's results per agent, read from the table of the agents' README:
    completion (%) and lap time (s) with and without obstacles."""
    text = (Path(agents_dir) / "README.md").read_text()
    cell = r"\s*([\d.]+)%\s*/\s*([\d.]+)\s*s\s*"
    results = {}
    for match in re.finditer(rf"^\|\s*(pure pursuit alone|\w+)\s*\|{cell}\|{cell}\|(?:{cell}\|)?", text, flags=re.M):
        name, *numbers = match.groups()
        completion, lap_time, completion_free, lap_time_free = (float(v) for v in numbers[:4])
        results[name] = dict(completion=completion, lap_time=lap_time,
                             completion_free=completion_free, lap_time_free=lap_time_free)
        if numbers[4] is not None:  # the paper's table, where it has the agent
            results[name].update(paper_completion=float(numbers[4]), paper_lap_time=float(numbers[5]))
    return results


@dataclasses.dataclass(frozen=True)
class Lap:
    """One evaluated lap attempt."""

    outcome: str
    """"completed", "crashed", "timeout" or "physics_failure"."""
    lap_time: float
    """Lap time (s), NaN unless completed."""
    obstacles: int
    """Obstacles on the track."""


def run_laps(env, agent, laps: int) -> list[Lap]:
    """`laps` episodes of the task environment driven by agent, each accounted for."""
    results = []
    for _ in range(laps):
        timestep = env.reset()
        while not timestep.last():
            timestep = env.step(agent(timestep.observation))
        observation = timestep.observation
        outcome = episode_outcome(observation)
        lap_time = float(observation["lap_time"][0]) if outcome == "completed" else float("nan")
        results.append(Lap(outcome, lap_time, len(env.task.obstacle_positions)))
    return results


def summary(laps: list[Lap]) -> dict:
    """Completion (%), mean lap time (s) of the completed laps (None without any), counts of each outcome and
    mean obstacles: plain JSON values."""
    times = [lap.lap_time for lap in laps if lap.outcome == "completed"]
    outcomes = {kind: sum(lap.outcome == kind for lap in laps) for kind in OUTCOMES}
    return dict(
        laps=len(laps),
        completion=100.0 * len(times) / len(laps) if laps else None,
        lap_time=float(np.mean(times)) if times else None,
        outcomes=outcomes,
        mean_obstacles=float(np.mean([lap.obstacles for lap in laps])) if laps else None,
    )


REFERENCES = ("authors", "preset")
"""Reference path and start of an evaluation: the authors' (moved into our frame), or the preset's own."""


@dataclasses.dataclass(frozen=True)
class Setup:
    """Where the published agents are evaluated."""

    preset: str = "paper_code"
    """A registered preset (presets.PRESETS)."""
    simulator: str = "kinematic"
    """One of sim.SIMULATORS."""
    track: str = "../shared/maps/porto/porto.yaml"
    """Map YAML (the agents were trained on Porto)."""
    agents_dir: str = "../shared/paper_agents"
    """Folder of the published agents, their README and the authors' Porto files."""
    reference: str = "authors"
    """One of REFERENCES."""
    seed: int = 0
    """Seed of the tasks: obstacle layouts, range noise."""

    def __post_init__(self):
        if self.reference not in REFERENCES:
            raise ValueError(f"unknown reference {self.reference!r}; choose one of {', '.join(REFERENCES)}")


def make_env(setup: Setup, agent: str, obstacles: bool):
    """The task of an agent's reward signal under the setup."""
    options = {}
    if setup.reference == "authors":
        reference = authors_reference(Path(setup.agents_dir), Path(setup.track))
        options = dict(waypoints=reference.waypoints, start=reference.start)
    return tasks.load(AGENTS[agent], track=setup.track, simulator=setup.simulator, obstacles=obstacles,
                      seed=setup.seed, preset=setup.preset, **options)


def evaluate(setup: Setup, agents, laps: int, free_laps: int, on_laps=None) -> list[dict]:
    """One row per agent: its summary over `laps` laps with obstacles and `free_laps` without;
    on_laps(agent, obstacles, laps) sees each finished set of laps."""
    rows = []
    for name in agents:
        agent = load_agent(name, Path(setup.agents_dir))
        row = dict(agent=name, preset=setup.preset, simulator=setup.simulator, reference=setup.reference,
                   seed=setup.seed)
        for key, obstacles, count in (("obstacles", True, laps), ("free", False, free_laps)):
            if count <= 0:
                continue
            results = run_laps(make_env(setup, name, obstacles), agent, count)
            if on_laps is not None:
                on_laps(name, obstacles, results)
            row[key] = summary(results)
        rows.append(row)
    return rows


def _result(completion: float | None, lap_time: float | None, digits: int = 2) -> str:
    """A table cell "completion % / lap time s" ("-" for what is missing)."""
    if completion is None:
        return "-"
    time = "-" if lap_time is None or not np.isfinite(lap_time) else f"{lap_time:.{digits}f} s"
    return f"{completion:.1f}% / {time}"


def table(rows: list[dict], authors: dict[str, dict[str, float]]) -> str:
    """A Markdown table of the rows beside the authors' simulator's results (completion %, lap time s)."""

    def cell(result: dict | None) -> str:
        return "-" if result is None else f"{_result(result['completion'], result['lap_time'])} ({result['laps']} laps)"

    lines = ["| agent | preset | simulator | with obstacles | authors' simulator | without obstacles | authors' simulator |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        ref = authors.get(row["agent"], {})
        theirs = _result(ref.get("completion"), ref.get("lap_time"))
        theirs_free = f"{ref['completion_free']:.0f}% / {ref['lap_time_free']:.2f} s" if ref else "-"
        lines.append(f"| {row['agent']} | {row['preset']} | {row['simulator']} | {cell(row.get('obstacles'))} | "
                     f"{theirs} | {cell(row.get('free'))} | {theirs_free} |")
    return "\n".join(lines) + "\n"


def versus_authors(finals: list[dict], fidelity: list[dict], authors: dict[str, dict[str, float]]) -> str:
    """Markdown: our trained agents (learning_curve.final_rows: each variant and task at its last step over its
    seeds) beside the published agent of the same reward signal in the same preset and simulator (fidelity rows of
    `evaluate`), in the authors' simulator and in the paper's table (completion %, lap time s with obstacles)."""
    lines = ["| reward signal | ours: variant, steps, seeds x laps | ours: % complete (range) / lap time | "
             "published agent here | published agent, authors' simulator | paper's table |",
             "|---|---|---|---|---|---|"]
    by_task = {task: agent for agent, task in AGENTS.items()}
    for final in finals:
        agent = by_task.get(final["task"])
        here = next((row["obstacles"] for row in fidelity if row["agent"] == agent and row["preset"] == final["preset"]
                     and row["simulator"] == final["simulator"] and "obstacles" in row), {})
        ref = authors.get(agent, {})
        spread = f"% ({final['completion_min']:.1f}-{final['completion_max']:.1f}) /"
        ours = _result(final["completion"], final["lap_time"]).replace("% /", spread, 1)
        lines.append(
            f"| {agent or '-'} ({final['task']}) | {final['variant']}, {final['step']}, {final['seeds']} x {final['laps']} | "
            f"{ours} | "
            f"{_result(here.get('completion'), here.get('lap_time'))} | "
            f"{_result(ref.get('completion'), ref.get('lap_time'))} | "
            f"{_result(ref.get('paper_completion'), ref.get('paper_lap_time'), digits=1)} |")
    return "\n".join(lines) + "\n"


def within_targets(row: dict, authors: dict[str, dict[str, float]], points: float = 3.0, share: float = 0.03) -> bool:
    """Whether an agent's completion is within `points` and its lap time within `share` of the authors'
    simulator, with and without obstacles (where measured)."""
    ref = authors[row["agent"]]
    checks = []
    for key, completion, lap_time in (("obstacles", "completion", "lap_time"), ("free", "completion_free", "lap_time_free")):
        if key in row:
            ours = row[key]
            checks.append(abs(ours["completion"] - ref[completion]) <= points)
            checks.append(ours["lap_time"] is not None and abs(ours["lap_time"] - ref[lap_time]) <= share * ref[lap_time])
    return all(checks)
