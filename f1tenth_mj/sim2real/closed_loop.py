"""Closed-loop comparison: the same agents, track and seeds in both simulators, episode by episode.

Episodes run through the evaluation benchmark (`Evaluator.episode`), with a recorder of every control step.
Two driven paths are matched by progress along the track's center line: for each point of one path the
other path's position at the same progress is interpolated, over the progress both reached.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools

import numpy as np

from f1tenth_mj.evaluation.benchmark import SIMULATORS, Episode, Evaluator, Setup
from f1tenth_mj.processes import worker_pool


@dataclasses.dataclass(frozen=True)
class Drive:
    """One episode of one agent in one simulator, recorded at the control rate."""

    simulator: str
    episode: Episode
    time: np.ndarray
    """(T,) simulated time (s)."""
    xy: np.ndarray
    """(T, 2) centre of gravity (m)."""
    progress: np.ndarray
    """(T,) distance driven along the center line since the start (m)."""
    slip_angle: np.ndarray
    """(T,) side-slip angle of the centre of gravity (rad)."""
    speed: np.ndarray
    """(T,) longitudinal speed (m/s)."""

    @property
    def peak_slip(self) -> float:
        """Largest side-slip angle magnitude of the episode (rad)."""
        return float(np.max(np.abs(self.slip_angle)))


@functools.lru_cache(maxsize=4)
def _evaluator(setup: Setup) -> Evaluator:
    # Building a simulator and planning the course's lines is the slow part; reuse them per process.
    return Evaluator(setup)


def drive_episodes(setup: Setup, laps: int) -> list[Drive]:
    """Episodes 0..laps-1 of an evaluation setup, each recorded."""
    evaluator = _evaluator(setup)
    drives = []
    for index in range(laps):
        rows = []
        record = lambda sim, s: rows.append((s.time, *s.pose[:2], s.progress, s.slip_angle, s.speed))  # noqa: E731
        episode = evaluator.episode(index, on_step=record)
        data = np.array(rows, dtype=np.float64)
        drives.append(Drive(setup.simulator, episode, data[:, 0], data[:, 1:3], data[:, 3], data[:, 4], data[:, 5]))
    return drives


def _drive_job(job: tuple[Setup, int]) -> list[Drive]:
    return drive_episodes(*job)


def drive_in_both(agents, track: str, laps: int, seed: int = 0, obstacles: bool = False,
                  time_limit: float | None = None, workers: int = 2,
                  progress=None) -> dict[tuple[str, str], list[Drive]]:
    """Every agent name in every simulator, the same `laps` seeded episodes each: {(agent, simulator): drives};
    `progress(laps, name)` is told as each agent's episodes in one simulator have ended."""
    if laps < 1:
        raise ValueError(f"laps must be >= 1, got {laps!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    jobs = [(Setup(agent, str(track), sim, obstacles, seed, time_limit), laps)
            for agent in agents for sim in SIMULATORS]
    def done(setup: Setup) -> None:
        if progress:
            progress(laps, f"{setup.agent} in {setup.simulator}")

    if workers == 1 or len(jobs) == 1:
        results = []
        for job in jobs:
            results.append(_drive_job(job))
            done(job[0])
    else:
        # spawn, as the benchmark does: a forked torch or GL state can hang the child.
        with worker_pool(min(workers, len(jobs)), "spawn") as pool:
            futures = {pool.submit(_drive_job, job): job[0] for job in jobs}
            for future in concurrent.futures.as_completed(futures):
                done(futures[future])
            results = [future.result() for future in futures]
    return {(setup.agent, setup.simulator): drives for (setup, _), drives in zip(jobs, results)}


def progress_matched_distance(a: Drive, b: Drive) -> np.ndarray:
    """Distance from each point of `a` to `b`'s position at the same center-line progress, where both reached it."""
    # Progress can step back (a correction, a crash rebound); the running maximum keeps it a valid abscissa.
    pb, keep = np.unique(np.maximum.accumulate(b.progress), return_index=True)
    inside = (a.progress >= max(pb[0], a.progress[0])) & (a.progress <= pb[-1])
    x = np.interp(a.progress[inside], pb, b.xy[keep, 0])
    y = np.interp(a.progress[inside], pb, b.xy[keep, 1])
    return np.hypot(x - a.xy[inside, 0], y - a.xy[inside, 1])


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(values)) if values else None


def closed_loop_rows(drives: dict[tuple[str, str], list[Drive]], reference: str = "kinematic",
                     other: str = "mujoco") -> list[dict]:
    """One row per agent: completion, lap time and peak slip in each simulator, and the paths' distance."""
    rows = []
    for agent in dict.fromkeys(a for a, _ in drives):
        ref, oth = drives[(agent, reference)], drives[(agent, other)]
        if len(ref) != len(oth):
            raise ValueError(f"agent {agent!r}: {len(ref)} {reference} episodes but {len(oth)} {other} episodes")
        distances = [progress_matched_distance(r, o) for r, o in zip(ref, oth)]
        row = dict(agent=agent, laps=len(ref))
        for name, side in ((reference, ref), (other, oth)):
            done = [d.episode.lap_time for d in side if d.episode.outcome == "completed"]
            row[f"completion_{name}"] = len(done) / len(side)
            row[f"laptime_{name}_s"] = _mean(done)
            row[f"peak_slip_{name}"] = max(d.peak_slip for d in side)
        row["rms_path_m"] = _mean([np.sqrt(np.mean(d**2)) for d in distances if len(d)])
        row["max_path_m"] = max((float(d.max()) for d in distances if len(d)), default=None)
        rows.append(row)
    return rows
