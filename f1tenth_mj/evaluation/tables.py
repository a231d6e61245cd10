"""Comparison tables in the layout of the paper's result tables, with the paper's numbers beside ours."""

from __future__ import annotations

import csv
from pathlib import Path

ROW_NAMES = {
    "pure_pursuit": "Reference Path Follower",
    "follow_the_gap": "Follow The Gap",
    "no_racing": "No Racing Reward",
    "distance_centerline": "Distance (center line)",
    "distance_mincurve": "Distance (min. curve line)",
    "cth_centerline": "CTH (center line)",
    "cth_mincurve": "CTH (min. curve line)",
    "min_steering": "Minimum steering",
}
"""The paper's row name of each task or baseline."""

PAPER_TRACK = "porto"
"""The track the paper's tables were measured on."""

PAPER_RESULTS = {
    # Benchmark 1 (no obstacles): lap time (s); the paper gives no completion rate.
    False: {
        "Reference Path Follower": (7.2, None),
        "No Racing Reward": (10.7, None),
        "Distance (center line)": (8.5, None),
        "Distance (min. curve line)": (9.6, None),
        "CTH (center line)": (9.5, None),
        "CTH (min. curve line)": (8.5, None),
        "Minimum steering": (9.8, None),
    },
    # Benchmark 2 (random obstacles, 1000 laps): average lap time (s), % complete.
    True: {
        "Follow The Gap": (9.8, 84.0),
        "No Racing Reward": (11.1, 99.8),
        "Distance (center line)": (10.0, 95.8),
        "Distance (min. curve line)": (9.9, 98.3),
        "CTH (center line)": (9.4, 99.9),
        "CTH (min. curve line)": (8.8, 94.3),
        "Minimum steering": (10.2, 97.0),
    },
}
"""The paper's Tables (Benchmark 1 and 2) by obstacles on/off, then by row name: (time, % complete)."""

_NAME = "Vehicle/Reward Name"


def row_name(task: str) -> str:
    """The paper's name for a task or baseline; other names are kept."""
    return ROW_NAMES.get(task, task)


def comparison_rows(summaries: list[dict], obstacles: bool, paper: bool) -> list[dict]:
    """One row per summary (needs `task` besides summarize's keys); the paper's columns when `paper`."""
    rows = []
    for summary in summaries:
        name = row_name(summary["task"])
        mean, std = summary["mean_laptime_s"], summary["std_laptime_s"]
        row = {
            _NAME: name,
            "Agent": summary["agent"],
            "Avg. time (s)": None if mean is None else round(mean, 2),
            "Std. time (s)": None if std is None else round(std, 2),
            "% Complete": round(100.0 * summary["completion_rate"], 1),
            "Crashed": summary["crashed"],
            "Timeouts": summary["timeouts"],
            "Physics failures": summary["physics_failures"],
            "Laps": summary["laps"],
        }
        if paper:
            paper_time, paper_complete = PAPER_RESULTS[obstacles].get(name, (None, None))
            row["Paper avg. time (s)"] = paper_time
            row["Paper % Complete"] = paper_complete
        rows.append(row)
    return rows


def to_markdown(rows: list[dict], title: str = "") -> str:
    """A GitHub Markdown table; missing values print as a dash."""
    header = list(rows[0])
    cell = lambda v: "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = [f"**{title}**", ""] if title else []
    lines += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(row[k]) for k in header) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def write_comparison(summaries: list[dict], out_dir, obstacles: bool, track: str) -> list[dict]:
    """Writes comparison.md and comparison.csv for a benchmark on a track; the paper's numbers on its track."""
    if not summaries:
        raise ValueError("no summaries to compare")
    paper = is_paper_track(track)
    rows = comparison_rows(summaries, obstacles, paper)
    benchmark = "Benchmark 2 (random obstacles)" if obstacles else "Benchmark 1 (no obstacles)"
    out_dir = Path(out_dir)
    (out_dir / "comparison.md").write_text(to_markdown(rows, f"{benchmark} on {Path(track).stem}"))
    write_csv(rows, out_dir / "comparison.csv")
    return rows


def write_csv(rows: list[dict], path) -> Path:
    """Writes table rows (dicts with the same keys) as CSV."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


def is_paper_track(track: str) -> bool:
    """Whether a track name or map path is the paper's Porto track."""
    return Path(str(track)).stem.lower() == PAPER_TRACK
