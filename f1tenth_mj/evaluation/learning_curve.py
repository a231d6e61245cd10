"""Learning curves: every checkpoint of training runs evaluated on laps with obstacles (Benchmark 2).

Each checkpoint races in its run's own task (reward signal, preset, speed rule, beams: what it trained in),
from the start line, with the obstacles of the evaluation seed. `learning_curves.csv` holds one row per
(run, checkpoint step): completion rate and mean lap time over the same seeded laps for every checkpoint, so
the curves compare step by step. Rows are appended as they finish and a rerun skips the (run, step) pairs
already there; each row keeps its checkpoint file's SHA-1 (the first 12 hex digits), so a run trained afresh in
the same folder is raced again rather than tabled with its predecessor's numbers (rows written before the column
existed are kept as they are). The figure overlays the reward signals: the mean over a task's seeds, with the
range over seeds shaded.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import concurrent.futures  # noqa: E402

from f1tenth_mj.evaluation import benchmark  # noqa: E402
from f1tenth_mj.evaluation.agents import run_track  # noqa: E402
from f1tenth_mj.evaluation.tables import row_name  # noqa: E402
from f1tenth_mj.rl.config import EnvConfig  # noqa: E402
from f1tenth_mj.presets import DEFAULT_PRESET  # noqa: E402
from f1tenth_mj.processes import worker_pool  # noqa: E402

FIELDS = ("run", "task", "seed", "simulator", "step", "laps", "completion_rate", "mean_laptime_s", "checkpoint")

log = logging.getLogger(__name__)


def find_runs(folder: Path) -> list[Path]:
    """The training run folders (those with a config.json) at or below `folder`, sorted. A run whose checkpoints
    were not kept (a clone holds only the committed ones) is tabled from the rows already in learning_curves.csv."""
    folder = Path(folder)
    from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only where runs are read)

    candidates = [folder] if (folder / "config.json").is_file() else [p.parent for p in folder.rglob("config.json")]
    runs = sorted(candidates)
    if not runs:
        raise ValueError(f"no training run (a folder with config.json) in {folder}")
    bare = [run for run in runs if not checkpoint.checkpoint_steps(run)]
    if bare:
        log.warning(f"{len(bare)} of the {len(runs)} runs in {folder} keep no checkpoints: only their rows already "
                    "in learning_curves.csv are tabled")
    return runs


def checkpoint_steps(run: Path, every: int, up_to: int | None = None) -> list[int]:
    """The run's checkpoint steps on the grid of `every` steps, and its last one (of those at or below `up_to`)."""
    from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only where runs are read)

    steps = [s for s in checkpoint.checkpoint_steps(run) if up_to is None or s <= up_to]
    return [s for s in steps if s % every == 0 or s == steps[-1]]


def _read(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [{key: row.get(key) or "" for key in FIELDS} for row in csv.DictReader(f)]


def _header(path: Path) -> str:
    with path.open(newline="") as f:
        return f.readline().rstrip("\r\n")


def _write(path: Path, rows: Sequence[dict[str, str]]) -> None:
    """All of `rows` under FIELDS' header, replacing the file in one step (a crash leaves the old file whole)."""
    part = path.with_name(path.name + ".part")
    with part.open("w", newline="") as f:
        writer = csv.DictWriter(f, FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    part.replace(path)


def fingerprint(run: Path, step: int) -> str:
    """The first 12 hex digits of the SHA-1 of the run's checkpoint file at `step`."""
    from f1tenth_mj.rl import checkpoint  # noqa: PLC0415  (torch only where runs are read)

    return hashlib.sha1(checkpoint.checkpoint_path(run, step).read_bytes()).hexdigest()[:12]


def _stale(row: dict[str, str]) -> bool:
    """A row raced a checkpoint that is no longer the file at its path (its run was trained again in place)."""
    from f1tenth_mj.rl import checkpoint  # noqa: PLC0415

    run, step = row["run"], int(row["step"])
    kept = checkpoint.checkpoint_path(run, step).is_file()
    return bool(row["checkpoint"]) and kept and fingerprint(run, step) != row["checkpoint"]


def evaluate_checkpoint(run: Path, step: int, laps: int, seed: int) -> dict:
    """Completion and lap time of a run's checkpoint over `laps` laps with obstacles in its own task (the
    benchmark's episodes 0..laps-1 of seed `seed`)."""
    env_cfg = EnvConfig(**json.loads((Path(run) / "config.json").read_text())["env"])
    setup = benchmark.Setup(f"{run}:{step}", run_track(run, env_cfg.track), env_cfg.simulator, True, seed)
    result = benchmark.summarize(benchmark.evaluate(setup, laps, workers=1))
    return {
        "run": str(run), "task": env_cfg.task, "seed": env_cfg.seed, "simulator": env_cfg.simulator, "step": step,
        "laps": laps, "completion_rate": result["completion_rate"], "mean_laptime_s": result["mean_laptime_s"],
        "checkpoint": fingerprint(run, step),
    }  # fmt: skip


def evaluate_curves(runs: Sequence[Path], out: Path, laps: int, every: int, seed: int = 0, workers: int = 2,
                    up_to: int | None = None) -> list[dict[str, str]]:
    """Evaluate every checkpoint step of `runs` (at or below `up_to`) not yet in OUT/learning_curves.csv
    (appending each row as it finishes; a row of an earlier checkpoint at the same path is replaced); returns
    all its rows at or below `up_to`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "learning_curves.csv"
    rows = _read(path)
    wanted = {str(run) for run in runs}
    stale = [r for r in rows if r["run"] in wanted and _stale(r)]
    for r in stale:
        log.warning(f"{r['run']} step {r['step']}: its checkpoint changed since it was raced; racing it again")
    if stale or not path.is_file() or _header(path) != ",".join(FIELDS):
        rows = [r for r in rows if r not in stale]
        _write(path, rows)
    done = {(r["run"], int(r["step"])) for r in rows}
    todo = [(run, step) for run in runs for step in checkpoint_steps(run, every, up_to) if (str(run), step) not in done]
    with worker_pool(workers, "forkserver") as pool:
        futures = [pool.submit(evaluate_checkpoint, run, step, laps, seed) for run, step in todo]
        for future in concurrent.futures.as_completed(futures):
            row = future.result()
            with path.open("a", newline="") as f:
                csv.DictWriter(f, FIELDS, lineterminator="\n").writerow(row)
            rows.append({k: str(v) for k, v in row.items()})
    return [r for r in rows if up_to is None or int(r["step"]) <= up_to]


def variant_of(run: str) -> str:
    """The variant a run belongs to: the folder above its task folder (OUT/<task>/seed_<seed>)."""
    return Path(run).parents[1].name


def final_rows(rows: Sequence[dict[str, str]]) -> list[dict]:
    """Each variant (the folder above a run's task folder) and task at its runs' last common step: completion (%)
    as the mean over seeds with its range, the mean lap time, and the preset and simulator its runs trained in."""
    groups: dict[tuple[str, str], dict[str, list[dict[str, str]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[(variant_of(r["run"]), r["task"])][r["run"]].append(r)
    finals = []
    for (variant, task), runs in sorted(groups.items()):
        step = min(max(int(r["step"]) for r in run_rows) for run_rows in runs.values())
        last = [next(r for r in run_rows if int(r["step"]) == step) for run_rows in runs.values()
                if any(int(r["step"]) == step for r in run_rows)]
        completion = np.array([100 * float(r["completion_rate"]) for r in last])
        times = np.array([float(r["mean_laptime_s"]) for r in last if r["mean_laptime_s"] not in ("", "None")])
        config = Path(last[0]["run"]) / "config.json"
        env = json.loads(config.read_text())["env"] if config.is_file() else {}
        finals.append(dict(
            variant=variant, task=task, step=step, seeds=len(last), laps=int(last[0]["laps"]),
            completion=float(completion.mean()), completion_min=float(completion.min()),
            completion_max=float(completion.max()),
            lap_time=float(times.mean()) if len(times) else None,
            lap_time_min=float(times.min()) if len(times) else None,
            lap_time_max=float(times.max()) if len(times) else None,
            preset=env.get("preset", DEFAULT_PRESET), simulator=last[0]["simulator"],
        ))  # fmt: skip
    return finals


def final_table(rows: Sequence[dict[str, str]]) -> str:
    """Markdown of final_rows: completion and lap time, the mean over seeds with their range."""
    lines = ["| variant | task | steps | seeds | laps per seed | % complete (mean, range) | lap time s (mean, range) |",
             "|---|---|---|---|---|---|---|"]
    for f in final_rows(rows):
        time_text = "-" if f["lap_time"] is None else f"{f['lap_time']:.2f} ({f['lap_time_min']:.2f}-{f['lap_time_max']:.2f})"
        lines.append(f"| {f['variant']} | {f['task']} | {f['step']} | {f['seeds']} | {f['laps']} | "
                     f"{f['completion']:.1f} ({f['completion_min']:.1f}-{f['completion_max']:.1f}) | {time_text} |")
    return "\n".join(lines) + "\n"


def plot_curves(rows: Sequence[dict[str, str]], path: Path, title: str = "Benchmark 2 (obstacles)") -> None:
    """Completion rate and lap time vs training steps, one line per variant and task (mean over seeds), the range
    over seeds shaded; the variant is named only where the rows hold several."""
    by_line: dict[tuple[str, str], dict[int, list[tuple[float, float]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        laptime = float(r["mean_laptime_s"]) if r["mean_laptime_s"] not in ("", "None") else np.nan
        by_line[(variant_of(r["run"]), r["task"])][int(r["step"])].append((100 * float(r["completion_rate"]), laptime))
    several = len({variant for variant, _ in by_line}) > 1
    fig, (ax_c, ax_t) = plt.subplots(1, 2, figsize=(11, 4))
    # Past ten lines the default colours repeat: twenty colours, then line styles, keep every line its own.
    colours = plt.get_cmap("tab10" if len(by_line) <= 10 else "tab20").colors
    for i, ((variant, task), points) in enumerate(sorted(by_line.items())):
        style = {"color": colours[i % len(colours)], "linestyle": ("-", "--", ":")[i // len(colours) % 3]}
        steps = sorted(points)
        values = [np.array(points[s]) for s in steps]
        for ax, column in ((ax_c, 0), (ax_t, 1)):
            mean = [np.nanmean(v[:, column]) if np.isfinite(v[:, column]).any() else np.nan for v in values]
            low = [np.nanmin(v[:, column]) if np.isfinite(v[:, column]).any() else np.nan for v in values]
            high = [np.nanmax(v[:, column]) if np.isfinite(v[:, column]).any() else np.nan for v in values]
            label = f"{variant}: {row_name(task)}" if several else row_name(task)
            ax.plot(steps, mean, marker="o", label=label, **style)
            ax.fill_between(steps, low, high, color=style["color"], alpha=0.2)
    ax_c.set(xlabel="training steps", ylabel="laps completed (%)", ylim=(0, 100), title=title)
    ax_t.set(xlabel="training steps", ylabel="mean lap time of completed laps (s)", title="lap time")
    for ax in (ax_c, ax_t):
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
    fig.tight_layout()
    # One legend under both plots, laid out after them, so that many lines lengthen the figure instead of
    # squashing the plots.
    handles, labels = ax_c.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3 if len(labels) > 4 else 2,
               fontsize=8, frameon=False)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
