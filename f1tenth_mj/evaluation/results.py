"""An evaluation's folder: episodes kept as they end, an interrupted evaluation resumed from them, a finished
one replaced only when asked.

    DIR/evaluation.json   what was asked: agents, track, simulator, obstacles, seed, time limit, laps
    DIR/episodes.csv      one row per finished episode, appended as each ends, sorted once all have
    DIR/summary.json      written last: it marks a finished evaluation

and the tables and figures of OUTPUTS beside them.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from f1tenth_mj import files
from f1tenth_mj.evaluation.benchmark import EPISODE_FIELDS, Episode
from f1tenth_mj.rl.logs import CsvLog

log = logging.getLogger(__name__)

REQUEST, EPISODES, SUMMARY = "evaluation.json", "episodes.csv", "summary.json"
OUTPUTS = (REQUEST, EPISODES, SUMMARY, "comparison.md", "comparison.csv", "comparison.png", "trajectory_*.png",
           "training_*.png")
"""What an evaluation writes into its folder (globs): all that --force removes, and nothing else."""


class ResultsFolder:
    """The folder of one evaluation `request` (a JSON-ready dict of what was asked)."""

    def __init__(self, path, request: dict):
        self.path = Path(path)
        self.request = json.loads(json.dumps(request))  # as it reads back from evaluation.json
        self._log: CsvLog | None = None

    def check(self, force: bool = False) -> None:
        """Refuses, writing nothing, a folder that holds a finished evaluation or an unfinished one of another
        request (unless `force`) or that is a file. An unfinished one of this request will be resumed."""
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{self.path} is a file, not a folder")
        if force or not self.path.is_dir():
            return
        if (self.path / SUMMARY).exists():
            raise ValueError(f"{self.path} already holds a finished evaluation ({SUMMARY}); "
                             "pass --force to replace it")
        if not (self.path / REQUEST).is_file():
            if (self.path / EPISODES).exists():
                raise ValueError(f"{self.path} holds an {EPISODES} of an unknown evaluation; pass --force to replace it")
            return
        try:
            previous = json.loads((self.path / REQUEST).read_text())
        except ValueError:
            raise ValueError(f"{self.path / REQUEST} cannot be read; pass --force to replace the evaluation") from None
        if previous != self.request:
            differences = ", ".join(f"{key} {previous.get(key)!r} (now {self.request.get(key)!r})"
                                    for key in sorted(set(previous) | set(self.request))
                                    if previous.get(key) != self.request.get(key))
            raise ValueError(f"{self.path} holds an unfinished evaluation of another request: {differences}; "
                             "rerun that command to finish it, or pass --force to replace it")

    def open(self, force: bool = False) -> dict[str, list[Episode]]:
        """Makes the folder ready to take episodes (after `check`): with `force`, removes what a previous
        evaluation wrote (OUTPUTS) first. Returns the episodes an interrupted evaluation of this request finished,
        by agent."""
        if force and self.path.is_dir():
            for pattern in OUTPUTS:
                for path in self.path.glob(pattern):
                    path.unlink()
        self.path.mkdir(parents=True, exist_ok=True)
        if not (self.path / REQUEST).is_file():
            files.write_text(self.path / REQUEST, json.dumps(self.request, indent=2) + "\n")
        self._log = _episodes_log(self.path)
        finished = _by_agent(self._log, {})
        if finished:
            count = sum(map(len, finished.values()))
            log.warning(f"{self.path}: resuming the interrupted evaluation from its {count} finished episodes")
        return finished

    def append(self, episode: Episode) -> None:
        """Keeps one finished episode (on disk at once)."""
        self._log.append(dataclasses.asdict(episode))

    def finished_count(self) -> int:
        """Episodes kept so far."""
        return len(self._log.rows()) if self._log else 0

    def finish(self, episodes: list[Episode], summary) -> None:
        """Writes the episodes in order (agent by agent, by index) and then the summary that marks the end."""
        self._log.rewrite([dataclasses.asdict(e) for e in episodes])
        files.write_text(self.path / SUMMARY, json.dumps(summary, indent=2) + "\n")


def read_finished(path) -> tuple[dict, dict[str, list[Episode]]]:
    """A finished evaluation's request and its episodes by agent, in the request's order; a ValueError naming the
    folder if it holds no evaluation or an unfinished one."""
    path = Path(path)
    if not (path / REQUEST).is_file():
        raise ValueError(f"{path} holds no evaluation ({REQUEST})")
    if not (path / SUMMARY).is_file():
        raise ValueError(f"{path} holds an unfinished evaluation (no {SUMMARY}): rerun its command to finish it")
    request = json.loads((path / REQUEST).read_text())
    return request, _by_agent(_episodes_log(path), {agent: [] for agent in request["agents"]})


def _episodes_log(path: Path) -> CsvLog:
    return CsvLog(path / EPISODES, EPISODE_FIELDS, float_digits=None)


def _by_agent(log: CsvLog, episodes: dict[str, list[Episode]]) -> dict[str, list[Episode]]:
    """The log's episodes appended to `episodes` by agent (an agent it lacks is added in the order met)."""
    for row in log.rows():
        episode = Episode.from_row(row)
        episodes.setdefault(episode.agent, []).append(episode)
    return episodes
