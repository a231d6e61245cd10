"""The paper's protocol end to end: train every reward signal with several seeds, benchmark the agents beside
pure pursuit and Follow-the-Gap in both simulators, and write the results folder.

Resumable without loss: a run is finished when its newest checkpoint reached the protocol's steps, whatever
else its folder holds; an unfinished run continues from its last checkpoint with a replay buffer; every
evaluation records the checkpoint it evaluated and keeps its finished episodes, and is redone only when that
checkpoint changed. Nothing is deleted unless asked (`fresh`). Agents are named by their run key, the run
folder relative to the results folder, and a map by its path relative to the results folder, so a results
folder reads the same from any working directory. The work goes to an engine (`f1tenth_mj.engines`): a local
process pool or a Ray cluster.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

import tasks as suite
from f1tenth_mj.assets import resolve_map
from f1tenth_mj.engines import Unit, make_engine, write_atomic
from f1tenth_mj.evaluation import benchmark, plots, tables
from f1tenth_mj.maps import load_map
from f1tenth_mj.progress import Progress
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.presets import DEFAULT_PRESET, get_preset
from f1tenth_mj.rl.config import TrainConfig, apply_settings
from f1tenth_mj.rl.logs import plot_training_curve
from f1tenth_mj.rl.train import train_population
from f1tenth_mj.sim2real.transfer import transfer_matrix

BASELINES = {False: "pure_pursuit", True: "follow_the_gap"}
"""The paper's baseline of each benchmark (by obstacles on/off)."""

PROTOCOL_SETTINGS = ("env.task", "env.track", "env.simulator", "env.seed", "collector.steps", "collector.warmup_steps",
                     "logging.progress_bar", "logging.checkpoint_every")
"""Training settings the protocol sets itself: each run's identity, length and checkpoints."""

TRANSFER_BY_REWARD_TITLE = ("Sim-to-sim transfer by reward signal (Benchmark 2; an agent keeps its own run's "
                            "settings in the other simulator)")

EPISODES_PER_UNIT = 50
"""Episodes of one evaluation work unit (episodes are seeded by index, so any split gives the same episodes)."""


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What to train and how to benchmark it."""

    track: str
    """Built-in track name or map YAML path (`reproduce` stores a path relative to the results folder)."""
    tasks: tuple[str, ...] = suite.ALL_TASKS
    """Reward signals to train."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds of every task."""
    simulators: tuple[str, ...] = suite.SIMULATORS
    """Simulators to train and evaluate in."""
    steps: int = 100_000
    """Training steps per run (the paper's)."""
    warmup_steps: int = 1_000
    """Random-action steps at the start of each run."""
    laps_no_obstacles: int = 10
    """Episodes of Benchmark 1 per agent (deterministic agents repeat themselves without obstacles)."""
    laps_obstacles: int = 1000
    """Episodes of Benchmark 2 per agent (the paper's 1000)."""
    workers: int = 2
    """Parallel processes (local engine)."""
    segment_steps: int = 20_000
    """Steps of one training work unit (a run continues unit after unit from its last checkpoint): what an
    interrupted driver loses at most of each run in flight on an engine that ships results back (Ray)."""
    seed: int = 0
    """Seed of the evaluation episodes' obstacles."""
    training: dict = dataclasses.field(default_factory=dict)
    """Training settings of every run besides PROTOCOL_SETTINGS, as "section.field": value (e.g. "env.preset":
    "paper_code", "optim.exploration_kind": "ou"); the others keep TrainConfig's defaults (the paper's)."""
    simulator_preset_changes: dict = dataclasses.field(default_factory=dict)
    """Changes to the preset for one simulator's runs and baselines, on top of the training's
    "env.preset_changes", by simulator (e.g. {"mujoco": {"speed_scale": 0.7}}: each car at a speed its grip holds)."""

    @property
    def preset(self) -> str:
        """The environment preset every run trains in and the baselines race in."""
        return self.training.get("env.preset", DEFAULT_PRESET)

    def preset_changes(self, simulator: str) -> dict:
        """The changes to the preset that `simulator`'s runs train in and its baselines race in."""
        return {**self.training.get("env.preset_changes", {}), **self.simulator_preset_changes.get(simulator, {})}

    @classmethod
    def quick(cls, track: str = "oval_small") -> "Protocol":
        """A small version that runs in minutes: one seed, few steps, few laps."""
        return cls(track=track, seeds=(0,), steps=1_000, warmup_steps=300, laps_no_obstacles=2, laps_obstacles=10)

    def __post_init__(self):
        unknown = [t for t in self.tasks if t not in suite.ALL_TASKS]
        if unknown:
            raise ValueError(f"unknown tasks {unknown}; registered: {', '.join(suite.ALL_TASKS)}")
        bad = [s for s in self.simulators if s not in suite.SIMULATORS]
        if bad:
            raise ValueError(f"unknown simulators {bad}; choose from {', '.join(suite.SIMULATORS)}")
        if min(self.steps, self.segment_steps, self.laps_no_obstacles, self.laps_obstacles) < 1 or not self.seeds:
            raise ValueError(f"steps, laps and seeds must be positive: {self}")
        owned = sorted(set(self.training) & set(PROTOCOL_SETTINGS))
        if owned:
            raise ValueError(f"training settings {owned} are the protocol's own (tasks, seeds, simulators, steps)")
        apply_settings(TrainConfig(), self.training)  # an unknown or bad setting fails here, naming it
        for simulator, changes in self.simulator_preset_changes.items():
            if simulator not in self.simulators:
                raise ValueError(f"preset changes for simulator {simulator!r}, which the protocol does not run "
                                 f"(it runs {', '.join(self.simulators)})")
            if not isinstance(changes, dict):
                raise ValueError(f"preset changes for {simulator} must be a JSON object, got {changes!r}")
            get_preset(self.preset, self.preset_changes(simulator))  # a bad field or value fails here, naming it


@dataclasses.dataclass(frozen=True)
class Run:
    """One training run of the protocol."""

    task: str
    seed: int
    simulator: str

    @property
    def key(self) -> str:
        """The run's folder relative to the results folder: the agent's name in every table and file."""
        return f"runs/{self.simulator}/{self.task}/seed{self.seed}"


def runs(protocol: Protocol) -> list[Run]:
    """Every training run of the protocol, in a fixed order."""
    return [Run(task, seed, sim) for sim in protocol.simulators for task in protocol.tasks for seed in protocol.seeds]


# ----------------------------------------------------------------------------------------------- the track

def track_reference(track: str, root: Path) -> str:
    """How a results folder names its track: a built-in name as it is, a map YAML by its path relative to `root`."""
    resolve_map(track)  # an unknown name fails here, naming it
    if Path(track).suffix not in (".yaml", ".yml"):
        return str(track)
    path = Path(track).resolve()
    if not path.is_file():
        raise ValueError(f"track {str(track)!r}: no map YAML at {path}")
    return os.path.relpath(path, Path(root).resolve())


def resolve_track(reference: str, root: Path) -> str:
    """A track reference of the results folder `root` as `load_course` takes it from anywhere."""
    if Path(reference).suffix not in (".yaml", ".yml"):
        return reference
    # Lexically: `root` may not exist yet, and the reference was made between resolved paths.
    return os.path.normpath(Path(root).resolve() / reference)


def track_files(reference: str, root: Path) -> tuple[str, ...]:
    """The files of a track reference relative to `root` (its YAML and image; none for a built-in name)."""
    if Path(reference).suffix not in (".yaml", ".yml"):
        return ()
    spec = load_map(resolve_track(reference, root))
    return reference, os.path.relpath(spec.image_path, Path(root).resolve())


def track_digest(reference: str, root: Path) -> str | None:
    """SHA-256 of a map's files (None for a built-in name): the same map, wherever it was moved."""
    files = track_files(reference, root)
    base = Path(root).resolve()
    return hashlib.sha256(b"".join((base / f).read_bytes() for f in files)).hexdigest() if files else None


def stored_protocol(root: Path) -> Protocol:
    """The protocol a results folder was run with (its protocol.json)."""
    stored = json.loads((Path(root) / "protocol.json").read_text())
    fields = {f.name for f in dataclasses.fields(Protocol)}
    return Protocol(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in fields})


def _check_same_runs(root: Path, protocol: Protocol) -> None:
    """Refuses a results folder that holds runs trained with other settings or on another track."""
    path = root / "protocol.json"
    if not path.is_file():
        return
    stored = json.loads(path.read_text())
    if stored.get("training", {}) != protocol.training:
        raise ValueError(f"{root} holds runs trained with the settings {stored.get('training', {})}, not "
                         f"{protocol.training}: give another --out, or --fresh to discard them")
    if stored.get("simulator_preset_changes", {}) != protocol.simulator_preset_changes:
        raise ValueError(f"{root} holds runs trained with the simulators' preset changes "
                         f"{stored.get('simulator_preset_changes', {})}, not {protocol.simulator_preset_changes}: "
                         "give another --out, or --fresh to discard them")
    old, reference = stored["track"], protocol.track
    if old == reference:
        return
    if Path(old).suffix in (".yaml", ".yml") and Path(reference).suffix in (".yaml", ".yml"):
        # Folders written before tracks were stored relative to them hold a path relative to the working directory.
        if resolve_track(reference, root) in {resolve_track(old, root), str(Path(old).resolve())}:
            return
        if stored.get("track_sha256") and stored["track_sha256"] == track_digest(reference, root):
            return
    raise ValueError(f"{root} holds results on track {old!r}, not {reference!r}: give another --out, "
                     "or --fresh to discard them")


# ----------------------------------------------------------------------------------------------- training

def run_status(root: Path, run: Run, steps: int) -> str:
    """`finished` (newest checkpoint reached `steps`), `resume` (a checkpoint with its replay buffer), `stuck`
    (checkpoints short of `steps` without a replay buffer) or `new` (no checkpoint)."""
    folder = Path(root) / run.key
    done = checkpoint.checkpoint_steps(folder)
    if done and done[-1] >= steps:
        return "finished"
    if any(checkpoint.replay_path(folder, s).is_file() for s in done):
        return "resume"
    return "stuck" if done else "new"


def _start_step(root: Path, run: Run, steps: int) -> int:
    """The step an unfinished run continues from: its newest checkpoint with a replay buffer, else 0."""
    return checkpoint.latest_resumable(root / run.key) if run_status(root, run, steps) == "resume" else 0


def run_config(protocol: Protocol, run: Run, until: int) -> TrainConfig:
    """The training config of `run`, trained to step `until`; its track resolves from the results folder."""
    config = apply_settings(TrainConfig(), protocol.training)
    config.env.task, config.env.track, config.env.simulator, config.env.seed = (
        run.task, protocol.track, run.simulator, run.seed)
    config.env.preset_changes = protocol.preset_changes(run.simulator)
    config.collector.steps, config.collector.warmup_steps = until, protocol.warmup_steps
    config.logging.progress_bar = False
    # Short runs still checkpoint a few times, so an interrupted protocol loses little.
    config.logging.checkpoint_every = min(config.logging.checkpoint_every, max(1_000, protocol.steps // 5))
    return config


def check_protocol(protocol: Protocol) -> None:
    """Fails before any work unless each of the protocol's simulators builds its tasks with its settings (the
    MuJoCo car refuses a preset whose car carries no load on an axle, as paper_code's)."""
    for simulator in protocol.simulators:
        config = run_config(protocol, Run(protocol.tasks[0], protocol.seeds[0], simulator), protocol.steps)
        suite.load(config.env.task, **config.env.task_options())


def train_runs(protocol: Protocol, group: tuple[Run, ...], resume: bool, until: int) -> list[dict]:
    """Trains runs together as one population to step `until`, each in its folder `run.key` of the working
    directory (a results folder); their summaries in order. A run stopped before its first checkpoint starts
    afresh (checkpoint.prepare_run_dir empties its logs)."""
    configs = [run_config(protocol, run, until) for run in group]
    return train_population(configs, [Path(run.key) for run in group], resume=resume)


def populations(protocol: Protocol, root: Path, todo: list[Run]) -> list[tuple[Run, ...]]:
    """The unfinished runs as populations: runs of one simulator at one start step train together (one update
    call for all), cut into `protocol.workers` populations so that every worker has one."""
    groups: dict[tuple[str, int], list[Run]] = {}
    for run in todo:
        groups.setdefault((run.simulator, _start_step(root, run, protocol.steps)), []).append(run)
    out = []
    for members in groups.values():
        parts = min(protocol.workers, len(members))
        out.extend(tuple(members[i::parts]) for i in range(parts))
    return out


def training_unit(protocol: Protocol, root: Path, group: tuple[Run, ...]) -> Unit:
    """The work unit that trains a population of runs (at one start step) one segment further."""
    start = _start_step(root, group[0], protocol.steps)
    until = min(protocol.steps, (start // protocol.segment_steps + 1) * protocol.segment_steps)
    resume = start > 0
    maps = track_files(protocol.track, root)
    keys = tuple(run.key for run in group)
    return Unit(train_runs, (protocol, group, resume, until), inputs=(*maps, *keys) if resume else maps,
                outputs=keys, name=" + ".join(keys))


def train_all(protocol: Protocol, root: Path, engine, log=print) -> set[str]:
    """Trains every unfinished run on `engine`; returns the keys of the runs that were finished already."""
    status = {run: run_status(root, run, protocol.steps) for run in runs(protocol)}
    stuck = [run.key for run, s in status.items() if s == "stuck"]
    if stuck:
        raise ValueError(
            f"{len(stuck)} runs stopped short of {protocol.steps} steps and cannot continue (no replay buffer beside "
            f"their checkpoints): {', '.join(stuck)}; give --steps of at most their last checkpoint to use them "
            "as they are, or --fresh to train everything anew")
    finished = {run.key for run, s in status.items() if s == "finished"}
    todo = [run for run, s in status.items() if s != "finished"]
    log(f"[train] {len(finished)} of {len(status)} runs finished, {len(todo)} to train")
    if not todo:
        return finished
    reached = {run.key: _start_step(root, run, protocol.steps) for run in todo}
    progress = Progress("train", sum(protocol.steps - reached[r.key] for r in todo), "steps", log)
    for group in populations(protocol, root, todo):
        engine.submit(training_unit(protocol, root, group))
    finished_runs = len(finished)
    for unit, summaries in engine.finished():
        group, work = unit.args[1], 0
        for run, summary in zip(group, summaries):
            if summary["steps"] <= reached[run.key]:
                raise RuntimeError(f"training {run.key} did not get past step {reached[run.key]}")
            work += min(summary["steps"], protocol.steps) - reached[run.key]
            reached[run.key] = summary["steps"]
            finished_runs += run_status(root, run, protocol.steps) == "finished"
        if run_status(root, group[0], protocol.steps) != "finished":
            engine.submit(training_unit(protocol, root, group))
        more = f" and {len(group) - 1} more" if len(group) > 1 else ""
        progress.update(work, f"{group[0].key}{more} at step {summaries[0]['steps']} of {protocol.steps} "
                           f"({summaries[0]['steps_per_second'] * len(group):.0f} agent-steps/s); "
                           f"{finished_runs} of {len(status)} runs finished")
    return finished


# ----------------------------------------------------------------------------------------------- evaluation

@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One agent on one benchmark in one simulator: `laps` episodes kept in `folder` (relative to the results)."""

    folder: str
    setup: benchmark.Setup
    """Agent (a baseline or a run key) and episodes; the track is the protocol's reference."""
    laps: int
    run: Run | None = None
    """The trained agent's run (None for a baseline)."""


def evaluated_checkpoint(root: Path, run: Run) -> dict:
    """Which checkpoint an evaluation of `run` evaluates (its newest): file, step and SHA-256."""
    step = checkpoint.checkpoint_steps(root / run.key)[-1]
    path = checkpoint.checkpoint_path(root / run.key, step)
    return {"file": os.path.relpath(path, root), "step": step,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def evaluation_record(root: Path, evaluation: Evaluation) -> dict:
    """What `evaluation.json` records of an evaluation: its setup besides the track (its newer fields only when
    set, benchmark.newer_settings), and the checkpoint evaluated."""
    setup = {key: value for key, value in dataclasses.asdict(evaluation.setup).items()
             if key not in benchmark.NEWER_FIELDS}
    del setup["track"]  # one track per results folder, checked against protocol.json
    setup.update(benchmark.newer_settings(evaluation.setup))
    return {"setup": setup, "checkpoint": evaluated_checkpoint(root, evaluation.run) if evaluation.run else None}


def evaluate_episodes(setup: benchmark.Setup, indices: list[int]) -> list[dict]:
    """The episodes `indices` of an evaluation, as rows (the work unit of an evaluation chunk)."""
    evaluator = benchmark.Evaluator(setup)
    return [dataclasses.asdict(evaluator.episode(index)) for index in indices]


def _load_episodes(root: Path, evaluation: Evaluation, record: dict, adopt: bool) -> dict[int, dict]:
    """The finished episodes of an evaluation that are still valid, by index; a stale evaluation starts again.

    `adopt`: an evaluation written before evaluations recorded their checkpoint belongs to the current one
    (true when its run was finished before this invocation trained anything).
    """
    folder = root / evaluation.folder
    rows_path, record_path = folder / "episodes.json", folder / "evaluation.json"
    stored = json.loads(record_path.read_text()) if record_path.is_file() else None
    rows = json.loads(rows_path.read_text()) if rows_path.is_file() else []
    if stored == record or (stored is None and rows and adopt):
        if stored is None:
            write_atomic(record_path, json.dumps(record, indent=2) + "\n")
        return {row["episode"]: {**row, "agent": evaluation.setup.agent} for row in rows}
    # New, or made from another checkpoint: the rows go first, so no record ever vouches for another's episodes.
    write_atomic(rows_path, "[]")
    write_atomic(record_path, json.dumps(record, indent=2) + "\n")
    return {}


def evaluate_all(protocol: Protocol, root: Path, evaluations: list[Evaluation], finished: set[str], engine,
                 log=print) -> dict[str, list[benchmark.Episode]]:
    """Every evaluation's episodes by folder, running on `engine` only the episodes not already kept."""
    maps = track_files(protocol.track, root)
    kept, units, owner = {}, [], {}
    for evaluation in evaluations:
        record = evaluation_record(root, evaluation)
        adopt = evaluation.run is None or evaluation.run.key in finished
        kept[evaluation.folder] = _load_episodes(root, evaluation, record, adopt)
        missing = [i for i in range(evaluation.laps) if i not in kept[evaluation.folder]]
        inputs = maps if evaluation.run is None else (
            *maps, f"{evaluation.run.key}/config.json", record["checkpoint"]["file"])
        for start in range(0, len(missing), EPISODES_PER_UNIT):
            chunk = missing[start:start + EPISODES_PER_UNIT]
            units.append(Unit(evaluate_episodes, (evaluation.setup, chunk), inputs=inputs,
                              name=f"{evaluation.folder} episodes {chunk[0]}-{chunk[-1]}"))
            owner[id(units[-1])] = evaluation.folder
    total = sum(len(u.args[1]) for u in units)
    log(f"[evaluate] {len(evaluations)} evaluations, {total} episodes to run in {len(units)} units")
    if units:
        progress = Progress("evaluate", total, "episodes", log)
        for unit in units:
            engine.submit(unit)
        for count, (unit, rows) in enumerate(engine.finished(), 1):
            folder = owner[id(unit)]
            kept[folder].update({row["episode"]: row for row in rows})
            write_atomic(root / folder / "episodes.json", json.dumps([kept[folder][i] for i in sorted(kept[folder])]))
            progress.update(len(rows), f"{count}/{len(units)} {unit.name}")
    return {e.folder: [benchmark.Episode(**kept[e.folder][i]) for i in range(e.laps)] for e in evaluations}


def evaluations(protocol: Protocol) -> list[Evaluation]:
    """Every evaluation of the protocol: both benchmarks in each of its simulators, and Benchmark 2 of every
    agent in the protocol's other simulators (the transfer)."""
    found: dict[str, Evaluation] = {}

    def add(folder: str, agent: str, simulator: str, obstacles: bool, run: Run | None):
        laps = protocol.laps_obstacles if obstacles else protocol.laps_no_obstacles
        # A baseline races in the protocol's preset with the simulator's changes (the trained agents' own
        # follower); a trained agent in its run's own task, in any simulator.
        if run is None:
            preset, changes = protocol.preset, tuple(protocol.preset_changes(simulator).items())
        else:
            preset, changes = None, ()
        setup = benchmark.Setup(agent, protocol.track, simulator, obstacles, protocol.seed, preset=preset,
                                preset_changes=changes)
        found.setdefault(folder, Evaluation(folder, setup, laps, run))

    for simulator in protocol.simulators:
        for obstacles in (False, True):
            bench = "benchmark2" if obstacles else "benchmark1"
            add(f"eval/{simulator}/{bench}/{BASELINES[obstacles]}", BASELINES[obstacles], simulator, obstacles, None)
    for run in runs(protocol):
        for obstacles in (False, True):
            bench = "benchmark2" if obstacles else "benchmark1"
            add(f"eval/{run.simulator}/{bench}/{run.task}/seed{run.seed}", run.key, run.simulator, obstacles, run)
        for simulator in protocol.simulators:
            if simulator != run.simulator:
                add(f"eval/transfer/{run.simulator}_to_{simulator}/{run.task}/seed{run.seed}",
                    run.key, simulator, True, run)
    return list(found.values())


def _mean_std(values) -> tuple[float | None, float | None]:
    values = [v for v in values if v is not None]
    return (round(float(np.mean(values)), 3), round(float(np.std(values)), 3)) if values else (None, None)


def _over_seeds(per_seed: list[list[benchmark.Episode]]) -> tuple[tuple, tuple, list[dict]]:
    """(mean, spread) of the lap time and of the completion (%) over seeds, and each seed's summary."""
    summaries = [benchmark.summarize(eps) for eps in per_seed]
    return (_mean_std([s["mean_laptime_s"] for s in summaries]),
            _mean_std([100.0 * s["completion_rate"] for s in summaries]), summaries)


def seed_table(protocol: Protocol, results: dict, simulator: str, obstacles: bool) -> list[dict]:
    """One row per agent of a benchmark: lap time and completion as mean and spread over seeds."""
    paper = tables.is_paper_track(protocol.track)
    rows = []
    for agent in [BASELINES[obstacles], *protocol.tasks]:
        (time_mean, time_std), (done_mean, done_std), summaries = _over_seeds(results[(agent, simulator, obstacles)])
        row = {
            "Vehicle/Reward Name": tables.row_name(agent),
            "Avg. time (s)": time_mean, "Time spread over seeds (s)": time_std,
            "% Complete": done_mean, "Completion spread over seeds (%)": done_std,
            "Seeds": len(summaries), "Laps per seed": summaries[0]["laps"],
        }
        if paper:
            row["Paper avg. time (s)"], row["Paper % Complete"] = tables.PAPER_RESULTS[obstacles].get(
                tables.row_name(agent), (None, None))
        rows.append(row)
    return rows


def transfer_table(protocol: Protocol, transfer: dict[tuple[str, str], list[benchmark.Episode]]) -> list[dict]:
    """One row per reward signal and simulator it trained in: its agents' completion and lap time with obstacles
    in each of the protocol's simulators, as mean and spread over seeds (`transfer[(run key, raced in)]`: a run's
    episodes, as transfer_matrix reads them)."""
    rows = []
    for home in protocol.simulators:
        for task in protocol.tasks:
            keys = [run.key for run in runs(protocol) if (run.simulator, run.task) == (home, task)]
            row = {"Vehicle/Reward Name": tables.row_name(task), "Trained in": home}
            for simulator in protocol.simulators:
                (time_mean, _), (done_mean, done_std), _ = _over_seeds([transfer[(k, simulator)] for k in keys])
                row.update({f"% Complete in {simulator}": done_mean,
                            f"Completion spread in {simulator} (%)": done_std,
                            f"Avg. time in {simulator} (s)": time_mean})
            row["Seeds"] = len(keys)
            rows.append(row)
    return rows


def reproduce(protocol: Protocol, out: Path, log=print, engine: str = "local", address: str | None = None,
              fresh: bool = False) -> dict:
    """Runs the whole protocol into `out` on the engine named `engine` and returns its summary.

    `fresh` discards the runs and evaluations `out` holds first; without it nothing there is deleted.
    """
    out = Path(out).resolve()
    protocol = dataclasses.replace(protocol, track=track_reference(protocol.track, out))
    track_files(protocol.track, out)  # a map that cannot be read fails here, before anything is written
    if fresh:
        for name in ("runs", "eval", "protocol.json"):
            path = out / name
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    _check_same_runs(out, protocol)
    out.mkdir(parents=True, exist_ok=True)
    stored = {**dataclasses.asdict(protocol), "track_sha256": track_digest(protocol.track, out)}
    write_atomic(out / "protocol.json", json.dumps(stored, indent=2) + "\n")
    todo = evaluations(protocol)
    with contextlib.closing(make_engine(engine, out, protocol.workers, address)) as workers:
        finished = train_all(protocol, out, workers, log)
        episodes_of = evaluate_all(protocol, out, todo, finished, workers, log)
    trained = runs(protocol)

    # results[(agent, simulator, obstacles)] = one list of episodes per seed (one list for a baseline).
    results: dict[tuple[str, str, bool], list[list[benchmark.Episode]]] = {}
    for evaluation in todo:
        setup = evaluation.setup
        task = evaluation.run.task if evaluation.run else setup.agent
        if evaluation.run is None or evaluation.run.simulator == setup.simulator:
            results.setdefault((task, setup.simulator, setup.obstacles), []).append(episodes_of[evaluation.folder])

    summary = {"track": protocol.track, "tables": {}}
    for simulator in protocol.simulators:
        for obstacles in (False, True):
            name = f"{simulator}_{'benchmark2' if obstacles else 'benchmark1'}"
            rows = seed_table(protocol, results, simulator, obstacles)
            title = (f"{'Benchmark 2 (random obstacles)' if obstacles else 'Benchmark 1 (no obstacles)'} on "
                     f"{Path(protocol.track).stem}, {simulator} simulator")
            write_atomic(out / f"{name}.md", tables.to_markdown(rows, title))
            tables.write_csv(rows, out / f"{name}.csv")
            summary["tables"][name] = rows

    # Figures and the video are made here, from the driver's results folder, whichever engine trained.
    track = resolve_track(protocol.track, out)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    drawn = []  # the trajectory figures, drawn once all are known: they share one speed colour range
    for run in trained:
        if run.seed == protocol.seeds[0]:
            plot_training_curve(out / run.key / "episodes.csv", figures / f"training_{run.simulator}_{run.task}.png",
                                title=f"{tables.row_name(run.task)} ({run.simulator})")
            for obstacles in (False, True):
                evaluator = benchmark.Evaluator(benchmark.Setup(str(out / run.key), track, run.simulator,
                                                                obstacles, protocol.seed))
                drawn.append((run, obstacles, evaluator, evaluator.trajectory(0)))
    speeds = plots.shared_speed_range([trajectory for *_, trajectory in drawn])
    for run, obstacles, evaluator, trajectory in drawn:
        reference = getattr(evaluator.course, "mincurve" if "mincurve" in run.task else "centerline").line
        ax = plots.plot_trajectory(evaluator.course.track, trajectory, reference, evaluator.config.obstacle_size,
                                   title=f"{tables.row_name(run.task)} ({run.simulator}"
                                         f"{', obstacles' if obstacles else ''})", speed_range=speeds)
        plots.save(ax, figures / f"trajectory_{run.simulator}_{run.task}_{'obstacles' if obstacles else 'clear'}.png")

    # Every agent also races in the protocol's simulators it did not train in: the sim-to-sim transfer.
    if len(protocol.simulators) > 1:
        transfer = {(e.setup.agent, e.setup.simulator): episodes_of[e.folder]
                    for e in todo if e.run is not None and e.setup.obstacles}
        cells = transfer_matrix(transfer, {run.key: run.simulator for run in trained})
        write_atomic(out / "transfer.md", tables.to_markdown(cells, "Sim-to-sim transfer (Benchmark 2)"))
        tables.write_csv(cells, out / "transfer.csv")
        summary["transfer"] = cells
        rows = transfer_table(protocol, transfer)
        write_atomic(out / "transfer_by_reward.md", tables.to_markdown(rows, TRANSFER_BY_REWARD_TITLE))
        tables.write_csv(rows, out / "transfer_by_reward.csv")
        summary["transfer_by_reward"] = rows

    task = best_task(summary["tables"][f"{protocol.simulators[0]}_benchmark2"], protocol.tasks)
    if task is not None:
        from f1tenth_mj.render import render_episode  # needs a GL context: imported only to make the video

        run = next(r for r in trained if r.task == task and r.seed == protocol.seeds[0])
        setup = benchmark.Setup(str(out / run.key), track, run.simulator, True, protocol.seed)
        render_episode(benchmark.Evaluator(setup), out / "best_agent.mp4", camera="both", rays=True, raceline=True)
        summary["video"] = {"file": "best_agent.mp4", "task": task, "simulator": run.simulator, "seed": run.seed}
    write_atomic(out / "README.md", results_readme(protocol, summary))
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def fastest_task(rows: list[dict], task_names) -> str | None:
    """The task with the lowest mean lap time among those completing at least half their laps."""
    by_name = {tables.row_name(t): t for t in task_names}
    candidates = [r for r in rows if r["Vehicle/Reward Name"] in by_name and r["Avg. time (s)"] is not None
                  and (r["% Complete"] or 0) >= 50]
    if not candidates:
        return None
    return by_name[min(candidates, key=lambda r: r["Avg. time (s)"])["Vehicle/Reward Name"]]


def best_task(rows: list[dict], task_names) -> str | None:
    """The task that completes the most laps, the faster one of equals: the one worth a video."""
    by_name = {tables.row_name(t): t for t in task_names}
    candidates = [r for r in rows if r["Vehicle/Reward Name"] in by_name and r["Avg. time (s)"] is not None]
    if not candidates:
        return None
    best = min(candidates, key=lambda r: (-(r["% Complete"] or 0), r["Avg. time (s)"]))
    return by_name[best["Vehicle/Reward Name"]]


def _verdict(ours: bool, paper: bool | None) -> str:
    if paper is None:
        return "yes" if ours else "no"
    return f"{'yes' if ours else 'no'} (paper: {'yes' if paper else 'no'}; {'agrees' if ours == paper else 'differs'})"


def _findings(rows: list[dict], task_names, obstacles: bool, paper: bool) -> list[str]:
    by_task = {t: next(r for r in rows if r["Vehicle/Reward Name"] == tables.row_name(t)) for t in task_names}
    time = {t: r["Avg. time (s)"] for t, r in by_task.items()}
    paper_time = {t: r.get("Paper avg. time (s)") for t, r in by_task.items()}
    lines = []
    fastest = fastest_task(rows, task_names)
    paper_fastest = min(paper_time, key=lambda t: paper_time[t] or np.inf) if paper else None
    lines.append(f"- Fastest reward signal: {tables.row_name(fastest) if fastest else 'none completes half its laps'}"
                 + (f" (paper: {tables.row_name(paper_fastest)})" if paper else ""))
    if "no_racing" in time and time["no_racing"] is not None:
        racing = [t for t in time if t != "no_racing" and time[t] is not None]
        ours = all(time[t] < time["no_racing"] for t in racing) if racing else False
        lines.append("- Every racing reward laps faster than no racing reward: "
                     + _verdict(ours, True if paper else None))
    for signal in ("distance", "cth"):
        a, b = f"{signal}_mincurve", f"{signal}_centerline"
        if time.get(a) is not None and time.get(b) is not None:
            ours = time[a] < time[b]
            theirs = paper_time[a] < paper_time[b] if paper and paper_time.get(a) and paper_time.get(b) else None
            lines.append(f"- {tables.row_name(a)} faster than {tables.row_name(b)}: {_verdict(ours, theirs)}")
    racing = [t for t in time if t != "no_racing" and time[t] is not None]
    if "min_steering" in racing and len(racing) > 1:
        slowest = max(racing, key=time.get)
        theirs = (max((t for t in racing if paper_time.get(t)), key=paper_time.get) == "min_steering") if paper else None
        lines.append(f"- Minimum steering is the slowest racing reward: {_verdict(slowest == 'min_steering', theirs)}")
    if not obstacles:
        baseline = next(r for r in rows if r["Vehicle/Reward Name"] == tables.row_name(BASELINES[False]))["Avg. time (s)"]
        if baseline is not None and any(time[t] is not None for t in time):
            ours = all(time[t] > baseline for t in time if time[t] is not None)
            lines.append("- The path follower alone laps faster than every trained agent: "
                         + _verdict(ours, True if paper else None))
    if obstacles:
        done = {t: r["% Complete"] or 0 for t, r in by_task.items()}
        if "no_racing" in done and len(done) > 1:
            ours = all(done["no_racing"] >= done[t] for t in done)
            claim = "- No racing reward crashes least (completes the most laps): " + _verdict(ours, True if paper else None)
            if paper:
                claim += " (the paper's conclusion; its table puts CTH (center line) 0.1 points above it)"
            lines.append(claim)
        safest = max(done, key=done.get)
        best = f"{tables.row_name(safest)} ({done[safest]}%)" if done[safest] > 0 else "none, no agent completes a lap"
        lines.append(f"- Highest completion: {best}" + (" (paper: CTH (center line), 99.9%)" if paper else ""))
    return lines


def results_readme(protocol: Protocol, summary: dict) -> str:
    """The results folder's README: the tables, and what agrees with the paper and what does not, from the numbers."""
    paper = tables.is_paper_track(protocol.track)
    text = [
        f"# Results on {Path(protocol.track).stem}",
        "",
        "Made by `scripts/reproduce.py` from the runs in `runs/` and the episodes in `eval/`; every number below "
        "comes from those files.",
        "",
        f"Protocol: tasks {', '.join(protocol.tasks)}; seeds {list(protocol.seeds)}; {protocol.steps} training steps "
        f"per run; Benchmark 1 {protocol.laps_no_obstacles} laps and Benchmark 2 {protocol.laps_obstacles} laps per "
        f"agent and seed; simulators {', '.join(protocol.simulators)}.",
        "",
        f"Training settings besides TrainConfig's defaults (the paper's), in every run's `config.json`: "
        + (", ".join(f"`{k}` {v}" for k, v in protocol.training.items()) or "none")
        + f". Environment preset `{protocol.preset}`: the trained agents and the baselines race in it"
        + "".join(f"; in {sim}, with the changes {changes}" for sim, changes in protocol.simulator_preset_changes.items())
        + " (an agent raced in another simulator keeps its own run's settings).",
        "",
    ]
    for name, rows in summary["tables"].items():
        simulator, bench = name.split("_", 1)
        obstacles = bench == "benchmark2"
        text += [tables.to_markdown(rows, f"Benchmark {bench[-1]} ({simulator} simulator)"), ""]
        text += ["What the numbers say:", "", *_findings(rows, protocol.tasks, obstacles, paper), ""]
    if "transfer" in summary:
        text += [tables.to_markdown(summary["transfer"], "Sim-to-sim transfer (Benchmark 2)"), ""]
        text += [tables.to_markdown(summary["transfer_by_reward"], TRANSFER_BY_REWARD_TITLE), ""]
    figures = "Figures: `figures/` (training curves, trajectories with and without obstacles)"
    if "video" in summary:
        figures += "; video: `best_agent.mp4` (the agent of Benchmark 2 that completes the most laps)"
    text += [figures + ".", ""]
    return "\n".join(text)


def readme_tables(summary: dict, out: Path, readme: Path) -> str:
    """The protocol's benchmark tables with the paper's numbers beside them, and its transfer by reward signal when
    it has one, for the Markdown file `readme`."""
    protocol = stored_protocol(Path(out))
    results_readme_path = os.path.relpath(Path(out).resolve() / "README.md", Path(readme).resolve().parent)
    text = [f"Made by `scripts/reproduce.py` ({results_readme_path} says how, and what agrees with the paper), "
            f"with seeds {list(protocol.seeds)}, {protocol.steps} training steps per run (the paper: 100000), "
            f"{protocol.laps_no_obstacles} laps of Benchmark 1 and {protocol.laps_obstacles} of Benchmark 2 "
            f"(the paper: 1000) per agent, in the `{protocol.preset}` preset."]
    for name, rows in summary["tables"].items():
        simulator, bench = name.split("_", 1)
        obstacles = bench == "benchmark2"
        title = f"{'Benchmark 2: random obstacles' if obstacles else 'Benchmark 1: no obstacles'}, {simulator} simulator"
        text += ["", tables.to_markdown(rows, title)]
    if "transfer_by_reward" in summary:
        text += ["", tables.to_markdown(summary["transfer_by_reward"], TRANSFER_BY_REWARD_TITLE)]
    return "\n".join(text)
