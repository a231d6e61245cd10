"""Progress of a long stage as log lines: work done of the total, throughput and ETA."""

from __future__ import annotations

import sys
import time


def log_to_stderr(line: str) -> None:
    """Prints a progress line to stderr: a script's stdout is its own output (the JSON summary last)."""
    print(line, file=sys.stderr, flush=True)


class Progress:
    """Throughput and ETA of one stage, from the work done so far."""

    def __init__(self, stage: str, total: float, what: str, log=log_to_stderr):
        self.stage, self.total, self.what, self.log = stage, total, what, log
        self.done, self.started = 0.0, time.perf_counter()

    def update(self, work: float, line: str) -> None:
        """`work` more is done; logs `line` with the work done of the total, the stage's throughput and ETA."""
        self.done = min(self.total, self.done + work)
        rate = self.done / max(time.perf_counter() - self.started, 1e-9)
        eta = "done" if self.done >= self.total else f"ETA {(self.total - self.done) / rate / 60:.1f} min" if rate else ""
        self.log(f"[{self.stage}] {line}; {self.done:g}/{self.total:g} {self.what}, {rate:.1f} {self.what}/s overall; {eta}")
