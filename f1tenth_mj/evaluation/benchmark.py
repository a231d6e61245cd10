"""The paper's benchmarks: N laps of one agent in its task, each from the start line at rest, every episode
accounted for.

Episode n of an evaluation seeded S draws its obstacles from the seed [S, n] (`envs.reseed`, as training seeds its episodes), so
the results do not depend on how the episodes are spread over worker processes.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import itertools
import multiprocessing
import signal
from typing import Callable, Iterable

import numpy as np

import tasks as suite
from f1tenth_mj import cli_errors
from f1tenth_mj.assets import track_argument
from f1tenth_mj.envs import OUTCOMES, episode_outcome, load_course, reseed
from f1tenth_mj.evaluation.agents import ACTING, AgentSpec, Baseline, beams_read
from f1tenth_mj.planners.search import ORACLES, make_oracle
from f1tenth_mj.presets import PRESETS, get_preset
from f1tenth_mj.processes import stop_pool, worker_pool
from f1tenth_mj.rl.config import EnvConfig
from f1tenth_mj.sim import SIMULATORS
from f1tenth_mj.sim.base import SimState, Simulator


@dataclasses.dataclass(frozen=True)
class Episode:
    """One evaluated lap attempt."""

    agent: str
    """Agent name as given."""
    episode: int
    """Index of the episode within the evaluation."""
    outcome: str
    """One of OUTCOMES."""
    lap_time: float
    """Time of the completed lap (s), NaN unless completed."""
    time: float
    """Simulated time when the episode ended (s)."""
    progress: float
    """Fraction of the lap driven along the center line."""
    num_obstacles: int
    """Obstacles on the track."""
    x: float
    """Final x of the car (m): where it crashed, for a crash."""
    y: float
    """Final y of the car (m)."""

    @classmethod
    def from_row(cls, row) -> "Episode":
        """An episode read back from its CSV row (strings, as `dataclasses.asdict` wrote them)."""
        kinds = {"str": str, "int": int, "float": float}
        return cls(**{f.name: kinds[f.type](row[f.name]) for f in dataclasses.fields(cls)})


EPISODE_FIELDS = tuple(f.name for f in dataclasses.fields(Episode))
"""Columns of an episodes CSV."""


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """The poses and speeds of one episode at the control rate, with its obstacles and outcome."""

    poses: np.ndarray
    """(T, 3) x, y, yaw."""
    speeds: np.ndarray
    """(T,) longitudinal speed (m/s)."""
    obstacles: np.ndarray
    """(K, 3) x, y, yaw of the obstacle centres."""
    outcome: str
    """One of OUTCOMES."""


class _Recorder:
    """A run_episode step callback that keeps every pose and speed."""

    def __init__(self):
        self.poses, self.speeds = [], []

    def __call__(self, sim: Simulator, state: SimState) -> None:
        self.poses.append(np.array(state.pose, dtype=float))
        self.speeds.append(state.speed)


@dataclasses.dataclass(frozen=True)
class Setup:
    """Everything a worker needs to rebuild the evaluation: picklable, so it crosses process boundaries."""

    agent: str
    """Agent name: a baseline or RUN_DIR[:CHECKPOINT]."""
    track: str
    """Built-in track name or map YAML path."""
    simulator: str
    """One of SIMULATORS."""
    obstacles: bool
    """Random obstacles per episode (Benchmark 2)."""
    seed: int
    """Seed of the episodes' obstacles."""
    time_limit: float | None = None
    """Episode time limit (s); None: the task's (its preset's, else three planned lap times plus 5 s)."""
    preset: str | None = None
    """Preset to race in (presets.PRESETS); None: a trained agent's own, the testbed for a baseline."""
    preset_changes: tuple[tuple[str, object], ...] = ()
    """Changes to that preset's settings by field (presets.get_preset), on top of a trained agent's own when
    `preset` is None: a rung between presets; as (field, value) pairs, so a Setup stays hashable."""
    act_by: str = "actor"
    """How a trained agent acts (agents.ACTING): its actor, or its critics' best action (a diagnostic)."""

    def __post_init__(self):
        # Refused here, in the parent process: a worker that fails to build its Evaluator breaks the whole pool.
        if self.agent in ORACLES and self.simulator != "kinematic":
            raise ValueError(f"agent {self.agent!r} predicts with the kinematic model; race it with --simulator "
                             f"kinematic, not {self.simulator!r}")


NEWER_FIELDS = ("preset_changes", "act_by")
"""Setup fields newer than the first evaluation records (of evaluate.py and the protocol): recorded only when
set, so that a record written before them still matches and its evaluation keeps its episodes."""


def newer_settings(setup: Setup) -> dict:
    """The NEWER_FIELDS of a setup that are not at their defaults, as plain JSON values (preset changes as an
    object)."""
    defaults = {field.name: field.default for field in dataclasses.fields(Setup)}
    values = {"preset_changes": dict(setup.preset_changes), "act_by": setup.act_by}
    return {key: values[key] for key in NEWER_FIELDS if getattr(setup, key) != defaults[key]}


def add_setup_flags(parser) -> None:
    """Adds the command-line flags of a Setup besides its agent: --track, --simulator, --obstacles, --seed,
    --time-limit, --preset, --preset-changes, --act-by."""
    parser.add_argument("--track", required=True, help="built-in track name, map name (see --maps-dir) or map YAML path")
    cli_errors.add_maps_dir_flag(parser)
    parser.add_argument("--simulator", default="mujoco", choices=SIMULATORS, help="simulator to race in")
    parser.add_argument("--obstacles", action="store_true", help="random obstacles per lap (Benchmark 2)")
    parser.add_argument("--seed", type=cli_errors.nonnegative_int, default=0, help="seed of the episodes' obstacles")
    parser.add_argument("--time-limit", type=cli_errors.positive_float, default=None,
                        help="episode time limit (s); default the tasks'")
    parser.add_argument("--preset", choices=PRESETS, default=None,
                        help="preset to race in (default: a trained agent's own; the testbed for a baseline)")
    parser.add_argument("--act-by", choices=ACTING, default="actor",
                        help="a trained agent acts by its actor, or (diagnostics) by its twin critics' best of 81 actions "
                             "(does the critic know better than the actor?) or by its target actor (TD3's "
                             "Polyak average of the actor)")
    parser.add_argument("--preset-changes", type=cli_errors.json_object, default={}, metavar="JSON",
                        help='changes to that preset\'s settings by field, e.g. {"speed_scale": 0.85} (on top of a '
                             "trained agent's own changes when --preset is not given)")


def setup_from_flags(agent: str, args) -> Setup:
    """The Setup of an agent from the flags of add_setup_flags (a map name becomes its YAML path)."""
    return Setup(agent, track_argument(args.track, args.maps_dir), args.simulator, args.obstacles, args.seed,
                 args.time_limit, args.preset, tuple(args.preset_changes.items()), args.act_by)


class Evaluator:
    """One agent in its task on one course, built once and run for many episodes.

    A trained agent races in its run's own task (preset, speed rule, beams; its reward unused), a baseline in
    the default task of `Setup.preset` with its references in the modification planner's seat: the same
    obstacles, crash test, lap rule and time limit as training. Every episode starts on the start line.
    """

    def __init__(self, setup: Setup):
        if setup.simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {setup.simulator!r}; choose one of {', '.join(SIMULATORS)}")
        self.setup = setup
        spec = AgentSpec.parse(setup.agent)
        if spec.run_dir is None and setup.act_by != "actor":
            raise ValueError(f"act_by {setup.act_by!r} needs a trained run; {setup.agent} has no trained networks")
        env = EnvConfig(**spec.env()) if spec.run_dir else EnvConfig()
        options = {**env.race_options(), "track": setup.track, "simulator": setup.simulator,
                   "obstacles": setup.obstacles}
        if setup.preset is not None or setup.preset_changes:
            # A named preset replaces the run's (and its changes); changes alone go on top of the run's own.
            base = {} if setup.preset is not None else env.preset_changes
            options["preset"] = get_preset(setup.preset or env.preset, {**base, **dict(setup.preset_changes)})
        if setup.time_limit is not None:
            options["time_limit"] = setup.time_limit
        if spec.run_dir is not None:
            self.policy = spec.policy(setup.act_by)
            options["num_beams"] = beams_read(self.policy.meta)
        self.env = suite.load(env.task, **options)
        task, self.sim = self.env.task, self.env.physics.sim
        self.course, self.config, self.params, self.time_limit = task.course, self.sim.config, self.sim.params, task.time_limit
        if spec.run_dir is not None and self.policy.privileged:
            self.policy.bind(self.env)
        if spec.name in ORACLES:
            self.policy = make_oracle(spec.name, self.env)
        elif spec.run_dir is None:
            task.planner = Baseline(spec.name, task.planner)
            self.policy = lambda observation: np.zeros(1, np.float32)

    def obstacles(self, index: int) -> np.ndarray:
        """The obstacles of episode `index`."""
        reseed(self.env.task.random, np.random.SeedSequence([self.setup.seed, index]))
        return self.env.task.draw_episode(self.env.physics)[1]

    def episode(self, index: int, on_step: Callable[[Simulator, SimState], None] | None = None) -> Episode:
        """Runs episode `index`; `on_step(sim, state)` sees its every control step, from the start."""
        physics = self.env.physics
        reseed(self.env.task.random, np.random.SeedSequence([self.setup.seed, index]))
        physics.on_step = on_step
        try:
            timestep = self.env.reset()
            if on_step is not None:
                on_step(self.sim, physics.state)
            while not timestep.last():
                timestep = self.env.step(self.policy(timestep.observation))
        finally:
            physics.on_step = None
        outcome, state = episode_outcome(timestep.observation), physics.state
        return Episode(
            agent=self.setup.agent,
            episode=index,
            outcome=outcome,
            lap_time=float(timestep.observation["lap_time"][0]) if outcome == "completed" else float("nan"),
            time=float(state.time),
            progress=float(state.progress / self.course.track.length),
            num_obstacles=len(self.env.task.obstacle_positions),
            x=float(state.pose[0]),
            y=float(state.pose[1]),
        )

    def trajectory(self, index: int) -> Trajectory:
        """Episode `index` again, recorded at the control rate."""
        recorder = _Recorder()
        outcome = self.episode(index, on_step=recorder).outcome
        return Trajectory(np.array(recorder.poses), np.array(recorder.speeds), self.env.task.obstacle_positions.copy(),
                          outcome)


_WORKER: Evaluator | None = None


def _init_worker(setup: Setup) -> None:
    global _WORKER
    # Ctrl-C is the parent's to handle (it keeps the finished episodes and ends the workers), not a traceback
    # from every worker; and a worker must not outlive a parent killed outright.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER = Evaluator(setup)


def _worker_episode(index: int) -> Episode:
    return _WORKER.episode(index)


def evaluate(
    setup: Setup,
    laps: int,
    workers: int = 2,
    progress: Callable[[int], None] | None = None,
    finished: Iterable[Episode] = (),
    on_episode: Callable[[Episode], None] | None = None,
) -> list[Episode]:
    """`laps` episodes of an agent, in order of episode index. The `finished` ones (of an interrupted evaluation)
    are kept and not run again; `on_episode(e)` sees every other one as soon as it ends (in any order), and
    `progress(n)` is told of each, the finished ones first. On an interruption the workers end at once."""
    if laps < 1:
        raise ValueError(f"laps must be >= 1, got {laps!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    done = {}
    for episode in finished:
        if episode.agent != setup.agent or not 0 <= episode.episode < laps:
            raise ValueError(f"finished episode {episode.episode} of {episode.agent!r} is not one of the {laps} "
                             f"episodes of {setup.agent!r}")
        done[episode.episode] = episode
    if progress and done:
        progress(len(done))
    todo = [index for index in range(laps) if index not in done]

    def record(episode: Episode) -> None:
        done[episode.episode] = episode
        if on_episode:
            on_episode(episode)
        if progress:
            progress(1)

    if workers == 1 and todo:
        evaluator = Evaluator(setup)
        for index in todo:
            record(evaluator.episode(index))
    elif todo:
        _evaluate_in_workers(setup, todo, workers, record)
    return [done[index] for index in range(laps)]


def _evaluate_in_workers(setup: Setup, todo: list[int], workers: int, record: Callable[[Episode], None]) -> None:
    load_course(setup.track)  # a bad track fails here with its own message, not as a broken worker pool
    # Workers fork from a clean server process that imported this module once: as safe as spawn (no
    # inherited torch threads or GL contexts) without paying the imports again in every worker.
    multiprocessing.get_context("forkserver").set_forkserver_preload([__name__])
    pool = worker_pool(min(workers, len(todo)), "forkserver", _init_worker, (setup,))
    queue = iter(todo)
    try:
        # One episode per task, a few queued per worker, each taken as it ends: an interruption loses no
        # finished episode and has little to cancel.
        running = {pool.submit(_worker_episode, index) for index in itertools.islice(queue, 2 * workers)}
        while running:
            done, running = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                record(future.result())
                running |= {pool.submit(_worker_episode, index) for index in itertools.islice(queue, 1)}
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown()


def summarize(episodes: list[Episode], **extra) -> dict:
    """Counts per outcome, the completion rate, and the lap time over completed laps (mean, spread, best)."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    counts = {outcome: sum(e.outcome == outcome for e in episodes) for outcome in OUTCOMES}
    times = np.array([e.lap_time for e in episodes if e.outcome == "completed"])
    stat = (lambda f: round(float(f(times)), 4)) if len(times) else (lambda f: None)
    return dict(
        agent=episodes[0].agent,
        **extra,
        laps=len(episodes),
        completed=counts["completed"],
        crashed=counts["crashed"],
        timeouts=counts["timeout"],
        physics_failures=counts["physics_failure"],
        completion_rate=counts["completed"] / len(episodes),
        mean_laptime_s=stat(np.mean),
        std_laptime_s=stat(np.std),
        min_laptime_s=stat(np.min),
        mean_progress=round(float(np.mean([e.progress for e in episodes])), 4),
    )
