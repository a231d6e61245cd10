"""Figures of the results: the paper's trajectory figure, and a lap-time / completion scatter of a comparison."""

from __future__ import annotations

import itertools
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
from f1tenth_mj.plots import colorbar, fit_to_track, legend_below, plot_track  # noqa: E402


def plot_trajectory(track, trajectory: Trajectory, reference=None, obstacle_size: float = 0.6, ax=None,
                    title: str = "", speed_range: tuple[float, float] | None = None):
    """The track in grey, the reference line dashed green (None: none, as for Follow-the-Gap), the path coloured
    by speed over `speed_range` (m/s; the figures of one comparison share `shared_speed_range`), obstacles, a crash
    as x; the legend under the track."""
    if len(trajectory.poses) < 2:
        raise ValueError(f"a trajectory needs at least 2 poses to draw, got {len(trajectory.poses)}")
    own_figure = ax is None
    if own_figure:
        _, ax = plt.subplots()
    plot_track(track, ax)
    if own_figure:
        fit_to_track(ax)
    if reference is not None:
        loop = np.vstack([reference.xy, reference.xy[:1]])
        ax.plot(loop[:, 0], loop[:, 1], "--", color="tab:green", lw=1.2, label="reference")
    for x, y, yaw in trajectory.obstacles:
        square = Rectangle((x - obstacle_size / 2, y - obstacle_size / 2), obstacle_size, obstacle_size, color="black")
        square.set_transform(Affine2D().rotate_around(x, y, yaw) + ax.transData)
        ax.add_patch(square)
    if len(trajectory.obstacles):
        ax.plot([], [], "s", color="black", label="obstacle")
    xy = trajectory.poses[:, :2]
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    path = LineCollection(segments, cmap="plasma", linewidths=2.0, label="path (colour: speed)")
    path.set_array(0.5 * (trajectory.speeds[:-1] + trajectory.speeds[1:]))
    if speed_range is not None:
        path.set_clim(*speed_range)
    ax.add_collection(path)
    colorbar(ax, path, "speed (m/s)")
    if trajectory.outcome in ("crashed", "physics_failure"):
        ax.plot(*xy[-1], "x", color="red", ms=12, mew=3, label=trajectory.outcome.replace("_", " "))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    legend_below(ax, columns=4)
    if title:
        ax.set_title(title)
    return ax


def shared_speed_range(trajectories) -> tuple[float, float]:
    """One speed colour range (m/s) for the trajectory figures of a comparison: 0 to the fastest speed driven."""
    top = max((float(np.max(t.speeds)) for t in trajectories if len(t.speeds)), default=1.0)
    return 0.0, max(top, 1e-3)


def comparison_points(summaries: list[dict], names: list[str] | None = None,
                      ) -> list[tuple[str, float | None, float | None, float]]:
    """Each agent's label, mean and spread of lap time (None without a completed lap) and completion (%). The
    label is its reward signal's name, followed by its own name (`names`, in order; default its summary's agent)
    where several agents share a reward signal, so that seeds of one task are told apart."""
    labels = [row_name(s["task"]) for s in summaries]
    names = names if names is not None else [s.get("agent", "") for s in summaries]
    if len(names) != len(summaries):
        raise ValueError(f"{len(names)} names for {len(summaries)} agents")
    return [(f"{label} ({name})" if labels.count(label) > 1 else label, s["mean_laptime_s"], s["std_laptime_s"],
             100.0 * s["completion_rate"]) for label, name, s in zip(labels, names, summaries)]


def plot_comparison(summaries: list[dict], ax=None, title: str = "", names: list[str] | None = None):
    """Each agent as a point: completion rate (%) against mean lap time (s) over completed laps; an agent that
    completed no lap is drawn hollow at the right edge, at 0 %. The legend under the plot names each point, labelled
    as `comparison_points` makes them."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5.5))
    points = comparison_points(summaries, names)
    times = [time for _, time, _, _ in points if time is not None]
    # No lap time to place it at: beyond the slowest lap, labelled so.
    edge = 1.1 * max(times) if times else 1.0
    # Seeds of one recipe land within a few tenths of each other: labels beside the points would overlap, so
    # each point gets its own colour and marker and the legend names it.
    styles = itertools.cycle(itertools.product("os^Dv<>p", plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for (name, time, spread, completion), (marker, colour) in zip(points, styles):
        if time is None:
            ax.errorbar(edge, completion, fmt=marker, mfc="none", color=colour, label=f"{name} (no lap)")
        else:
            ax.errorbar(time, completion, xerr=spread, fmt=marker, color=colour, capsize=3, label=name)
    ax.set_xlabel("mean lap time (s)")
    ax.set_ylabel("laps completed (%)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    legend_below(ax, columns=2)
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
