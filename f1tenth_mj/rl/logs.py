"""The CSV logs of a training run and its training curve."""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

EPISODE_FIELDS = (
    "episode", "step", "return", "length", "lap_time", "completed", "crashed", "physics_failure", "truncated"
)
UPDATE_FIELDS = ("step", "updates", "critic_loss", "actor_loss")


class CsvLog:
    """An append-only CSV file with a fixed header, flushed after every row."""

    def __init__(self, path: Path, fields: Sequence[str]):
        self.path = Path(path)
        self.fields = tuple(fields)
        if not self.path.is_file():
            self.path.write_text(",".join(self.fields) + "\n")
        elif self.path.read_text().splitlines()[0] != ",".join(self.fields):
            raise ValueError(f"{self.path} does not have the header {','.join(self.fields)}")

    def rows(self) -> list[dict[str, str]]:
        """All rows as written (strings)."""
        with self.path.open(newline="") as f:
            return list(csv.DictReader(f))

    def append(self, row: dict[str, object]) -> None:
        """Write one row; a missing or extra field raises ValueError."""
        if set(row) != set(self.fields):
            raise ValueError(f"row fields {sorted(row)} differ from {sorted(self.fields)}")
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(_format(row[k]) for k in self.fields)

    def keep_only(self, keep: Callable[[dict[str, str]], bool]) -> None:
        """Drop the rows `keep` rejects (those written after the checkpoint a run resumes from)."""
        rows = [r for r in self.rows() if keep(r)]
        with self.path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(self.fields)
            writer.writerows([r[k] for k in self.fields] for r in rows)


def _format(value: object) -> str:
    """Compact text for a CSV cell: floats with 6 significant digits, bools as 0/1."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def moving_average(values: Sequence[float], window: int) -> np.ndarray:
    """Mean of the last `window` values at each index (fewer at the start)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return values
    sums = np.cumsum(np.insert(values, 0, 0.0))
    starts = np.maximum(np.arange(1, values.size + 1) - window, 0)
    return (sums[1:] - sums[starts]) / (np.arange(1, values.size + 1) - starts)


def plot_training_curve(episodes_csv: Path, png: Path, window: int = 100, title: str = "") -> None:
    """The paper's training graph (average reward against episode) above the completion and crash rates."""
    with Path(episodes_csv).open(newline="") as f:
        rows = list(csv.DictReader(f))
    episode = np.array([int(r["episode"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    completed = np.array([float(r["completed"]) for r in rows])
    crashed = np.array([float(r["crashed"]) for r in rows])

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5), height_ratios=(2, 1))
    top.plot(episode, returns, color="tab:blue", alpha=0.25, linewidth=0.8, label="episode return")
    top.plot(episode, moving_average(returns, window), color="tab:blue", linewidth=2.0, label=f"average of {window}")
    top.set_ylabel("Average reward")
    top.grid(True, linestyle="--")
    top.legend(loc="best")
    bottom.plot(episode, moving_average(completed, window), color="tab:green", label="laps completed")
    bottom.plot(episode, moving_average(crashed, window), color="tab:red", label="crashes")
    bottom.set_ylim(-0.05, 1.05)
    bottom.set_ylabel(f"Rate (last {window})")
    bottom.set_xlabel("Episode number")
    bottom.grid(True, linestyle="--")
    bottom.legend(loc="center right")
    if title:
        top.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
