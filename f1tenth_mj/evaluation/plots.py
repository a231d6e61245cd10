"""Figures of the results: the paper's trajectory figure, and a lap-time / completion scatter of a comparison."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.transforms import Affine2D  # noqa: E402

from f1tenth_mj.evaluation.benchmark import Trajectory  # noqa: E402
from f1tenth_mj.evaluation.tables import row_name  # noqa: E402
from f1tenth_mj.plots import plot_track  # noqa: E402


def plot_trajectory(track, trajectory: Trajectory, reference=None, obstacle_size: float = 0.6, ax=None,
                    title: str = ""):
    """The track in grey, the reference line dashed green, the path coloured by speed, obstacles, a crash as x."""
    if len(trajectory.poses) < 2:
        raise ValueError(f"a trajectory needs at least 2 poses to draw, got {len(trajectory.poses)}")
    own_figure = ax is None
    if own_figure:
        _, ax = plt.subplots()
    plot_track(track, ax)
    if own_figure:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        ax.figure.set_size_inches(8.0, 1.5 + 7.0 * (y1 - y0) / (x1 - x0))  # fit the track's aspect
    if reference is not None:
        loop = np.vstack([reference.xy, reference.xy[:1]])
        ax.plot(loop[:, 0], loop[:, 1], "--", color="tab:green", lw=1.2, label="reference")
    for x, y, yaw in trajectory.obstacles:
        square = Rectangle((x - obstacle_size / 2, y - obstacle_size / 2), obstacle_size, obstacle_size, color="black")
        square.set_transform(Affine2D().rotate_around(x, y, yaw) + ax.transData)
        ax.add_patch(square)
    xy = trajectory.poses[:, :2]
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    path = LineCollection(segments, cmap="plasma", linewidths=2.0)
    path.set_array(0.5 * (trajectory.speeds[:-1] + trajectory.speeds[1:]))
    ax.add_collection(path)
    ax.figure.colorbar(path, ax=ax, label="speed (m/s)", fraction=0.03, pad=0.02)
    if trajectory.outcome in ("crashed", "physics_failure"):
        ax.plot(*xy[-1], "x", color="red", ms=12, mew=3, label=trajectory.outcome.replace("_", " "))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title)
    return ax


def plot_comparison(summaries: list[dict], ax=None, title: str = ""):
    """Each agent as a point: completion rate (%) against mean lap time (s) over completed laps."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4.5))
    for summary in summaries:
        if summary["mean_laptime_s"] is None:
            continue  # no completed lap: no lap time to place it at
        completion = 100.0 * summary["completion_rate"]
        ax.errorbar(summary["mean_laptime_s"], completion, xerr=summary["std_laptime_s"], fmt="o", capsize=3)
        ax.annotate(row_name(summary["task"]), (summary["mean_laptime_s"], completion), fontsize=8,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("mean lap time (s)")
    ax.set_ylabel("laps completed (%)")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    return ax


def save(ax, path) -> Path:
    """Writes an axes' figure as PNG and closes it."""
    path = Path(path)
    ax.figure.tight_layout()
    ax.figure.savefig(path, dpi=120)
    plt.close(ax.figure)
    return path


def plot_fidelity(rows: list[dict], authors: dict[str, dict[str, float]], key: str = "obstacles"):
    """Completion with obstacles (key="obstacles") or without ("free") of each published agent, one bar per
    preset and simulator, beside the authors' simulator's (black ticks)."""
    agents = list(dict.fromkeys(row["agent"] for row in rows))
    settings = list(dict.fromkeys((row["preset"], row["simulator"]) for row in rows))
    _, ax = plt.subplots(figsize=(9.5, 3.5))
    width = 0.8 / max(len(settings), 1)
    for k, (preset, simulator) in enumerate(settings):
        values = [next((row[key]["completion"] for row in rows if row["agent"] == agent and row.get(key)
                        and (row["preset"], row["simulator"]) == (preset, simulator)), np.nan) for agent in agents]
        ax.bar(np.arange(len(agents)) + (k - (len(settings) - 1) / 2) * width, values, width,
               label=f"{preset}, {simulator}")
    field = "completion" if key == "obstacles" else "completion_free"
    theirs = [authors.get(agent, {}).get(field, np.nan) for agent in agents]
    ax.scatter(np.arange(len(agents)), theirs, marker="_", s=600, color="black", zorder=3, label="authors' simulator")
    ax.set_xticks(np.arange(len(agents)), agents)
    ax.set_ylabel(f"completion {'with' if key == 'obstacles' else 'without'} obstacles (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return ax
