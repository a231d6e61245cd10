"""Tables (Markdown + CSV) and figures (PNG) of the sim-to-real comparison."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from f1tenth_mj.evaluation.plots import save  # noqa: E402
from f1tenth_mj.evaluation.tables import to_markdown  # noqa: E402
from f1tenth_mj.plots import fit_to_track, legend_below, plot_track  # noqa: E402
from f1tenth_mj.sim2real.closed_loop import Drive  # noqa: E402
from f1tenth_mj.sim2real.open_loop import QUANTITIES, Comparison  # noqa: E402

# Apart from plot_track's own colours (blue center line, orange bounds).
_COLOURS = {"kinematic": "tab:purple", "mujoco": "tab:red"}


def _rounded(value, digits: int = 4):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (float, np.floating)):
        return value
    return None if not np.isfinite(value) else float(f"{value:.{digits}g}")


def write_table(rows: list[dict], stem, title: str = "") -> list[Path]:
    """Writes rows as STEM.md and STEM.csv (floats to 4 significant digits); returns both paths."""
    if not rows:
        raise ValueError(f"no rows to write to {stem}")
    rows = [{key: _rounded(value) for key, value in row.items()} for row in rows]
    stem = Path(stem)
    markdown, table = stem.with_suffix(".md"), stem.with_suffix(".csv")
    markdown.write_text(to_markdown(rows, title))
    with open(table, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return [markdown, table]


NOISE = 1e-6
"""Largest magnitude (SI units) of a series that is only rounding noise: such a panel is left out."""

_LABELS = {"speed": "speed (m/s)", "yaw_rate": "yaw rate (rad/s)", "lateral_accel": "lateral accel. (m/s$^2$)",
           "slip_angle": "slip angle (rad)", "deviation": "path deviation (m)"}


def shown_panels(comparison: Comparison) -> list[str]:
    """The quantities (of QUANTITIES, then "deviation") whose series in either simulator exceed NOISE somewhere."""
    series = {key: (getattr(comparison.reference, key), getattr(comparison.other, key)) for key in QUANTITIES}
    series["deviation"] = (comparison.deviation,)
    return [key for key, values in series.items()
            if any(np.nanmax(np.abs(v), initial=0.0) > NOISE for v in values)]


def plot_manoeuvre(comparison: Comparison, path, names=("kinematic", "mujoco")) -> Path:
    """Speed, yaw rate, lateral acceleration, slip angle and path deviation against time, both simulators overlaid;
    a panel of rounding noise only (below NOISE in both) is left out and named in the title."""
    keys = shown_panels(comparison) or ["speed"]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 1.5 + 1.8 * len(keys)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    onset = comparison.reference.time[comparison.manoeuvre.onset]
    for ax, key in zip(axes, keys):
        if key == "deviation":
            ax.plot(comparison.reference.time, comparison.deviation, color="black", lw=1.2)
        else:
            for name, trace in zip(names, (comparison.reference, comparison.other)):
                ax.plot(trace.time, getattr(trace, key), color=_COLOURS.get(name), lw=1.2, label=name)
        ax.set_ylabel(_LABELS[key])
        ax.axvline(onset, color="grey", ls=":", lw=1.0)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if keys[0] != "deviation":
        axes[0].legend(loc="best", fontsize=8)
    left_out = [_LABELS[key].split(" (")[0] for key in _LABELS if key not in keys]
    note = f"\n(not shown, below {NOISE:g} in both: {', '.join(left_out)})" if left_out else ""
    axes[0].set_title(comparison.manoeuvre.name + note, fontsize=10)
    return save(axes[0], path)


def plot_validity(rows: list[dict], width: float, path) -> Path:
    """Largest path deviation over the validity distance against the kinematic steady lateral acceleration."""
    _, ax = plt.subplots(figsize=(6.5, 4.5))
    for speed in sorted({r["speed"] for r in rows}):
        cases = sorted((r for r in rows if r["speed"] == speed), key=lambda r: r["lateral_accel_kin_ss"])
        ax.plot([c["lateral_accel_kin_ss"] for c in cases], [c["deviation_max_m"] for c in cases], "o-",
                ms=3, label=f"{speed:g} m/s")
    ax.axhline(width, color="black", ls="--", lw=1.0, label=f"car width {width:g} m")
    ax.set_yscale("log")
    ax.set_xlabel("kinematic steady-state lateral acceleration (m/s$^2$)")
    ax.set_ylabel("max path deviation (m)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save(ax, path)


def plot_paths(track, drives: dict[str, Drive], path, title: str = "") -> Path:
    """The track with the driven paths of one episode in each simulator overlaid."""
    _, ax = plt.subplots()
    plot_track(track, ax)
    fit_to_track(ax)
    for k, (name, drive) in enumerate(drives.items()):
        # Dashed after the first: two simulators' paths often lie on one another.
        ax.plot(drive.xy[:, 0], drive.xy[:, 1], "--" if k else "-", color=_COLOURS.get(name), lw=1.3,
                label=f"{name}: {drive.episode.outcome}")
    legend_below(ax)
    if title:
        ax.set_title(title)
    return save(ax, path)
