"""Figures of tracks: the map in grey, the center line and its width bounds; the racing line by planned speed."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import Affine2D

_MARGIN = 1.0  # metres of map shown around the track


def plot_track(track, ax=None):
    """Draws the track's map (free light, walls dark), center line, width bounds, start and a legend below;
    returns the axes (a figure adding to it calls `legend_below` again)."""
    own_figure = ax is None
    if own_figure:
        ax = Figure(figsize=(7, 6), layout="constrained").add_subplot()
    if track.map is not None:
        grid = track.map
        x0, y0, yaw = grid.origin
        rows, cols = grid.shape
        image = ax.imshow(
            np.where(grid.free, 0.93, 0.45), cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest",
            extent=(x0, x0 + cols * grid.resolution, y0, y0 + rows * grid.resolution),
        )
        image.set_transform(Affine2D().rotate_around(x0, y0, yaw) + ax.transData)
    line = track.centerline
    left = line.xy + track.w_left[:, None] * line.normals
    right = line.xy - track.w_right[:, None] * line.normals
    for points, color, label in ((line.xy, "tab:blue", "center line"), (left, "tab:orange", "width bounds"),
                                 (right, "tab:orange", None)):
        loop = np.vstack([points, points[:1]])
        ax.plot(loop[:, 0], loop[:, 1], "-", color=color, lw=1.0, label=label)
    x, y, heading = track.start_pose
    ax.annotate("", xy=(x + np.cos(heading), y + np.sin(heading)), xytext=(x, y),
                arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.5))
    ax.plot([x], [y], "o", color="tab:red", ms=4, label="start")
    edges = np.vstack([left, right])
    ax.set_xlim(edges[:, 0].min() - _MARGIN, edges[:, 0].max() + _MARGIN)
    ax.set_ylim(edges[:, 1].min() - _MARGIN, edges[:, 1].max() + _MARGIN)
    if own_figure:
        fit_to_track(ax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{track.name}: {track.length:.1f} m")
    legend_below(ax)
    return ax


def plot_raceline(track, raceline, ax=None):
    """The track with the racing line as dots coloured by planned speed; its own length and lap time in the title."""
    ax = plot_track(track, ax)
    points = ax.scatter(*raceline.line.xy.T, c=raceline.v, s=3, cmap="viridis", zorder=3,
                        label="racing line (colour: planned speed)")
    colorbar(ax, points, "planned speed (m/s)")
    legend_below(ax)
    ax.set_title(f"{track.name}: racing line {raceline.line.length:.1f} m, {raceline.lap_time:.2f} s "
                 f"(center line {track.length:.1f} m)")
    return ax


def fit_to_track(ax, width: float = 8.0) -> None:
    """Sizes the axes' figure to the track's aspect (room for title, colour bar and legend), not a square."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    ax.figure.set_size_inches(width, 1.7 + 0.85 * width * (y1 - y0) / (x1 - x0))


def colorbar(ax, mappable, label: str):
    """A colour bar just right of the axes and exactly as tall as them (an equal-aspect track plot included)."""
    return ax.figure.colorbar(mappable, cax=ax.inset_axes((1.02, 0.0, 0.03, 1.0)), label=label)


def legend_below(ax, columns: int = 3):
    """The legend under the axes, off the track."""
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=columns, fontsize=8, frameon=False)
