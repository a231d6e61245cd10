"""The CSV logs of a training run and its training curve."""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from f1tenth_mj import files  # noqa: E402

EPISODE_FIELDS = (
    "episode", "step", "return", "length", "lap_time", "completed", "crashed", "physics_failure", "truncated"
)
UPDATE_FIELDS = ("step", "updates", "critic_loss", "actor_loss")


class CsvLog:
    """An append-only CSV file with a fixed header, flushed after every row; rewritten only whole (atomically).

    `float_digits` significant digits per float (None: as many as give the float back exactly).
    """

    def __init__(self, path: Path, fields: Sequence[str], float_digits: int | None = 6):
        self.path = Path(path)
        self.fields = tuple(fields)
        self.float_digits = float_digits
        text = self.path.read_text() if self.path.is_file() else ""
        header, newline, _ = text.partition("\n")
        if not newline:  # new, or cut before its header was complete
            files.write_text(self.path, ",".join(self.fields) + "\n")
        elif header != ",".join(self.fields):
            raise ValueError(f"{self.path} does not have the header {','.join(self.fields)}")
        elif not text.endswith("\n"):  # the last row was cut short by an interruption: drop it
            files.write_text(self.path, text[: text.rindex("\n") + 1])

    def rows(self) -> list[dict[str, str]]:
        """All complete rows as written (strings); a row missing a value is left out."""
        with self.path.open(newline="") as f:
            return [r for r in csv.DictReader(f) if all(r.get(k) not in (None, "") for k in self.fields)]

    def append(self, row: dict[str, object]) -> None:
        """Write one row; a missing or extra field raises ValueError."""
        if set(row) != set(self.fields):
            raise ValueError(f"row fields {sorted(row)} differ from {sorted(self.fields)}")
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow(_format(row[k], self.float_digits) for k in self.fields)

    def rewrite(self, rows: Sequence[dict[str, object]]) -> None:
        """Replace the rows (as `rows` returns them, or values as `append` takes them) at once: an interruption
        leaves the old file or the new one, never a part."""
        with files.replaced(self.path, newline="") as f:
            writer = csv.writer(f)
            writer.writerow(self.fields)
            writer.writerows([_format(r[k], self.float_digits) for k in self.fields] for r in rows)

    def keep_only(self, keep: Callable[[dict[str, str]], bool]) -> None:
        """Drop the rows `keep` rejects (those written after the checkpoint a run resumes from)."""
        self.rewrite([r for r in self.rows() if keep(r)])


def _format(value: object, float_digits: int | None = 6) -> str:
    """Compact text for a CSV cell: floats with `float_digits` significant digits (None: exact), bools as 0/1."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return repr(value) if float_digits is None else f"{value:.{float_digits}g}"
    return str(value)


def moving_average(values: Sequence[float], window: int) -> np.ndarray:
    """Mean of the last `window` values at each index (fewer at the start)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return values
    sums = np.cumsum(np.insert(values, 0, 0.0))
    starts = np.maximum(np.arange(1, values.size + 1) - window, 0)
    return (sums[1:] - sums[starts]) / (np.arange(1, values.size + 1) - starts)


CURVE_AXES = {"episode": "episode number", "step": "environment steps"}
"""The x-axes a training curve offers: its column of episodes.csv and the label."""


def plot_training_curve(episodes_csv: Path, png: Path, window: int = 100, title: str = "", x: str = "episode") -> None:
    """The paper's training graph (episode returns and their moving average) above the completion and crash
    rates, against the episode number (x="episode") or the environment steps at each episode's end (x="step")."""
    if x not in CURVE_AXES:
        raise ValueError(f"unknown x-axis {x!r}; choose one of {', '.join(CURVE_AXES)}")
    with Path(episodes_csv).open(newline="") as f:
        rows = list(csv.DictReader(f))
    abscissa = np.array([int(r[x]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    completed = np.array([float(r["completed"]) for r in rows])
    crashed = np.array([float(r["crashed"]) for r in rows])

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5), height_ratios=(2, 1))
    top.plot(abscissa, returns, color="tab:blue", alpha=0.25, linewidth=0.8, label="episode return")
    top.plot(abscissa, moving_average(returns, window), color="tab:blue", linewidth=2.0,
             label=f"mean of the last {window}")
    top.set_ylabel("episode return")
    top.grid(True, linestyle="--")
    top.legend(loc="best", fontsize=8)
    bottom.plot(abscissa, moving_average(completed, window), color="tab:green", label="laps completed")
    bottom.plot(abscissa, moving_average(crashed, window), color="tab:red", label="crashes")
    bottom.set_ylim(-0.05, 1.05)
    bottom.set_ylabel(f"rate (last {window})")
    bottom.set_xlabel(CURVE_AXES[x])
    bottom.grid(True, linestyle="--")
    bottom.legend(loc="center right", fontsize=8)
    if title:
        top.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
