"""Figures of tracks: the map in grey, the center line and its width bounds."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import Affine2D

_MARGIN = 1.0  # metres of map shown around the track


def plot_track(track, ax=None):
    """Draws the track's map (free light, walls dark), center line, width bounds and start; returns the axes."""
    if ax is None:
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
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{track.name}: {track.length:.1f} m")
    return ax
