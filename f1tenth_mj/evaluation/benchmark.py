"""The paper's benchmarks: N laps of one agent, each from the start pose at rest, every episode accounted for.

Episode n of an evaluation seeded S draws its obstacles from `np.random.default_rng([S, n])`, so the results
do not depend on how the episodes are spread over worker processes.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import itertools
import multiprocessing
import signal
from typing import Callable, Iterable

import numpy as np

from f1tenth_mj import cli_errors
from f1tenth_mj.assets import track_argument
from f1tenth_mj.envs import Course, load_course
from f1tenth_mj.evaluation.agents import Agent, AgentSpec, make_agent
from f1tenth_mj.processes import worker_pool
from f1tenth_mj.sim import SIMULATORS, make_simulator
from f1tenth_mj.sim.base import SimConfig, SimState, Simulator
from f1tenth_mj.sim.obstacles import sample_obstacles
from f1tenth_mj.vehicle import VehicleParams

OUTCOMES = ("completed", "crashed", "timeout", "physics_failure")
"""How an episode ends; exactly one per episode."""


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


def default_time_limit(course: Course) -> float:
    """Three planned lap times plus 5 s: the tasks' own episode limit."""
    return 3.0 * course.mincurve.lap_time + 5.0


def episode_obstacles(course: Course, config: SimConfig, seed: int, episode: int, enabled: bool) -> np.ndarray:
    """The obstacles of episode `episode` of an evaluation seeded `seed` (none when disabled)."""
    if not enabled:
        return np.zeros((0, 3))
    rng = np.random.default_rng([seed, episode])
    low, high = config.num_obstacles
    count = int(rng.integers(low, high + 1))
    return sample_obstacles(course.track, rng, count, size=config.obstacle_size)


def outcome_of(state: SimState, time_limit: float) -> str | None:
    """How the episode ended at this state, or None while it goes on."""
    if state.physics_failure:
        return "physics_failure"
    if state.crashed:
        return "crashed"
    if state.laps >= 1:
        return "completed"
    if state.time >= time_limit - 1e-9:
        return "timeout"
    return None


def run_episode(
    sim: Simulator,
    agent: Agent,
    obstacles: np.ndarray,
    time_limit: float,
    on_step: Callable[[Simulator, SimState], None] | None = None,
) -> tuple[str, SimState]:
    """Drives one episode from the start pose at rest to its end; `on_step(sim, state)` sees every control step."""
    state = sim.reset(obstacles=obstacles)
    agent.reset()
    every = sim.config.planner_every
    if on_step is not None:
        on_step(sim, state)
    while (outcome := outcome_of(state, time_limit)) is None:
        speed, steering = agent.act(state)
        if on_step is None:
            state = sim.step(speed, steering, n_steps=every)
            continue
        # One control step at a time for the callback; the references are held exactly as n_steps holds them.
        for _ in range(every):
            state = sim.step(speed, steering)
            on_step(sim, state)
            if state.crashed or state.physics_failure:
                break
    return outcome, state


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
    """Episode time limit (s); None: default_time_limit."""


def add_setup_flags(parser) -> None:
    """Adds the command-line flags of a Setup besides its agent: --track, --simulator, --obstacles, --seed, --time-limit."""
    parser.add_argument("--track", required=True, help="built-in track name, map name (see --maps-dir) or map YAML path")
    cli_errors.add_maps_dir_flag(parser)
    parser.add_argument("--simulator", default="mujoco", choices=SIMULATORS, help="simulator to race in")
    parser.add_argument("--obstacles", action="store_true", help="random obstacles per lap (Benchmark 2)")
    parser.add_argument("--seed", type=cli_errors.nonnegative_int, default=0, help="seed of the episodes' obstacles")
    parser.add_argument("--time-limit", type=cli_errors.positive_float, default=None,
                        help="episode time limit (s); default the tasks'")


def setup_from_flags(agent: str, args) -> Setup:
    """The Setup of an agent from the flags of add_setup_flags (a map name becomes its YAML path)."""
    return Setup(agent, track_argument(args.track, args.maps_dir), args.simulator, args.obstacles, args.seed, args.time_limit)


class Evaluator:
    """One simulator and one agent on one course, built once and run for many episodes."""

    def __init__(self, setup: Setup, params: VehicleParams | None = None):
        if setup.simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {setup.simulator!r}; choose one of {', '.join(SIMULATORS)}")
        self.setup = setup
        spec = AgentSpec.parse(setup.agent)
        self.params = params or spec.preset().vehicle
        self.config = spec.sim_config()
        self.course = load_course(setup.track, self.params)
        self.sim = make_simulator(setup.simulator, self.course.track, self.params, self.config)
        self.agent = make_agent(spec, self.course, self.params, self.config)
        self.time_limit = setup.time_limit or default_time_limit(self.course)
        if not self.time_limit > 0:
            raise ValueError(f"time_limit must be positive, got {setup.time_limit!r}")

    def obstacles(self, episode: int) -> np.ndarray:
        """The obstacles of an episode."""
        return episode_obstacles(self.course, self.config, self.setup.seed, episode, self.setup.obstacles)

    def episode(self, index: int, on_step: Callable[[Simulator, SimState], None] | None = None) -> Episode:
        """Runs episode `index`."""
        obstacles = self.obstacles(index)
        outcome, state = run_episode(self.sim, self.agent, obstacles, self.time_limit, on_step)
        return Episode(
            agent=self.setup.agent,
            episode=index,
            outcome=outcome,
            lap_time=float(state.lap_times[0]) if outcome == "completed" else float("nan"),
            time=float(state.time),
            progress=float(state.progress / self.course.track.length),
            num_obstacles=len(obstacles),
            x=float(state.pose[0]),
            y=float(state.pose[1]),
        )

    def trajectory(self, index: int) -> Trajectory:
        """Episode `index` again, recorded at the control rate."""
        recorder = _Recorder()
        outcome = self.episode(index, on_step=recorder).outcome
        return Trajectory(np.array(recorder.poses), np.array(recorder.speeds), self.obstacles(index), outcome)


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
        _stop(pool)
        raise
    pool.shutdown()


def _stop(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Drops the queued episodes and ends the workers mid-episode (shutdown alone waits for them)."""
    processes = list((pool._processes or {}).values())  # no public way before Python 3.14; shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()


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
