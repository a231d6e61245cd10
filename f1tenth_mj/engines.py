"""Where the protocol's work runs: a local process pool, or a Ray cluster that shares no filesystem.

A work unit is a picklable function called as `fn(*args)` with a results folder as its working directory, so
it reads and writes paths relative to that folder (`..` included, for a map that lives beside it). The local
engine runs it in the driver's results folder itself. The Ray engine runs it on any node, in a fresh folder
holding copies of the unit's `inputs`; what the unit leaves in its `outputs` travels back as bytes and is
written into the driver's results folder, which stays the one truth. Both take units with `submit` and
hand back results with `finished` as units finish, so a result can submit the next unit.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from f1tenth_mj.processes import stop_pool, worker_pool

ENGINES = ("local", "ray")
"""The engines `make_engine` knows, by name."""


@dataclasses.dataclass(frozen=True)
class Unit:
    """One piece of work: `fn(*args)` run with a results folder as its working directory."""

    fn: Callable[..., Any]
    """A module-level function (picklable); its return value comes back to the driver."""
    args: tuple = ()
    """Its arguments (picklable)."""
    inputs: tuple[str, ...] = ()
    """Files or folders it reads, relative to the results folder; copied to where it runs when that is elsewhere."""
    outputs: tuple[str, ...] = ()
    """Folders it writes, inside the results folder; copied back whole when it runs elsewhere."""
    name: str = ""
    """What progress lines and errors call it."""


def write_atomic(path: Path, data: bytes | str) -> None:
    """Writes a file through a temporary beside it, so an interruption leaves the old file or the new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def _call(root: str, fn: Callable[..., Any], args: tuple) -> Any:
    with contextlib.chdir(root):
        return fn(*args)


class LocalEngine:
    """Units in the driver's own results folder: inline for one worker, else in a pool of fresh processes."""

    def __init__(self, root: Path, workers: int = 2):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        self.root, self.workers = Path(root).resolve(), workers
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._waiting: list[Unit] = []
        self._running: dict[concurrent.futures.Future, Unit] = {}

    def submit(self, unit: Unit) -> None:
        """Queues a unit; it runs when `finished` is iterated."""
        if self.workers == 1:
            self._waiting.append(unit)
            return
        if self._pool is None:
            self._pool = worker_pool(self.workers, "spawn")  # a fresh interpreter per worker: no inherited threads
        self._running[self._pool.submit(_call, str(self.root), unit.fn, unit.args)] = unit

    def finished(self) -> Iterator[tuple[Unit, Any]]:
        """(unit, result) as each unit finishes, until none is left, units submitted meanwhile included."""
        while self._waiting:
            unit = self._waiting.pop(0)
            yield unit, _call(str(self.root), unit.fn, unit.args)
        while self._running:
            done, _ = concurrent.futures.wait(self._running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                yield self._running.pop(future), future.result()

    def close(self) -> None:
        """Ends the worker processes: at once when units are unfinished (they are dropped, not waited for: an
        interrupted training unit continues from its run's last intact checkpoint the next time), else cleanly
        (a terminated pool leaves its queues' semaphores for the resource tracker to warn about)."""
        unfinished = bool(self._waiting or self._running)
        self._waiting.clear()
        if self._pool is not None:
            if unfinished:
                stop_pool(self._pool)
            else:
                self._pool.shutdown()
            self._pool = None
        self._running.clear()


def _inside(root: Path, relative: str) -> Path:
    """`root / relative`, normalised lexically (the file may not exist yet)."""
    return Path(os.path.normpath(root / relative))


def pack(root: Path, paths: Iterable[str]) -> dict[str, bytes]:
    """The bytes of the files at `paths` (files or folders, relative to `root`), keyed by relative path."""
    root, files = Path(root), {}
    for relative in paths:
        path = _inside(root, relative)
        found = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path] if path.is_file() else []
        for file in found:
            if not file.name.endswith(".tmp"):  # a write in progress, not a result
                files[os.path.relpath(file, root)] = file.read_bytes()
    return files


def _within(relative: str, folders: Iterable[str]) -> bool:
    parts = Path(os.path.normpath(relative)).parts
    return any(parts[: len(Path(f).parts)] == Path(os.path.normpath(f)).parts for f in folders)


def unpack(root: Path, changed: dict[str, bytes], deleted: Iterable[str], outputs: Iterable[str]) -> None:
    """Writes what a unit changed into `root` and removes what it removed, only inside its `outputs` folders.

    Checkpoints (`step_*.pt`) are written last, so a driver interrupted mid-way holds the older checkpoint
    with logs at least as new: what a resume expects.
    """
    outputs = [os.path.normpath(o) for o in outputs]
    for relative in [*changed, *deleted]:
        if relative.startswith("..") or os.path.isabs(relative) or not _within(relative, outputs):
            raise ValueError(f"a unit returned {relative!r}, outside its output folders {outputs}")
    for relative in sorted(changed, key=lambda r: (Path(r).name.startswith("step_"), r)):
        write_atomic(_inside(root, relative), changed[relative])
    for relative in deleted:
        _inside(root, relative).unlink(missing_ok=True)


def _depth_above(paths: Iterable[str]) -> int:
    """How many folders above the results folder the relative paths reach."""
    return max((Path(os.path.normpath(p)).parts.count("..") for p in paths), default=0)


def run_elsewhere(fn: Callable[..., Any], args: tuple, files: dict[str, bytes], outputs: tuple[str, ...]):
    """Runs a unit in a fresh folder holding `files`; returns (result, changed files, deleted files) of `outputs`."""
    with tempfile.TemporaryDirectory(prefix="f1tenth_mj-") as tmp:
        # Deep enough that inputs such as ../../maps/x.yaml still land inside the temporary folder.
        root = Path(tmp, *["up"] * _depth_above(files), "results")
        root.mkdir(parents=True)
        for relative, data in files.items():
            path = _inside(root, relative)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        result = _call(str(root), fn, args)
        after = pack(root, outputs)
    changed = {r: data for r, data in after.items() if files.get(r) != data}
    deleted = [r for r in files if _within(r, outputs) and r not in after]
    return result, changed, deleted


class RayEngine:
    """Units as plain Ray tasks (one CPU each) on a cluster; files travel as task arguments and return values."""

    def __init__(self, root: Path, address: str | None = None):
        try:
            import ray  # noqa: PLC0415  (optional: only this engine needs it)
        except ImportError:
            raise ValueError("the ray engine needs Ray: pip install -e '.[ray]'") from None
        self.ray, self.root = ray, Path(root).resolve()
        self._started = not ray.is_initialized()
        if self._started:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report leaves the machine unasked
            ray.init(address=address, log_to_driver=False)
        self._task = ray.remote(num_cpus=1, max_retries=0)(run_elsewhere)
        self._waiting: list[Unit] = []
        self._running: dict[Any, Unit] = {}
        self._window = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))

    def submit(self, unit: Unit) -> None:
        """Queues a unit; it is sent to the cluster, with its input files, when there is room."""
        self._waiting.append(unit)

    def finished(self) -> Iterator[tuple[Unit, Any]]:
        """(unit, result) as each unit finishes, until none is left, units submitted meanwhile included."""
        ray = self.ray
        while self._waiting or self._running:
            # Files are packed only when their unit goes out: a protocol's replay buffers never all sit in memory.
            while self._waiting and len(self._running) < self._window:
                unit = self._waiting.pop(0)
                self._running[self._task.remote(unit.fn, unit.args, pack(self.root, unit.inputs), unit.outputs)] = unit
            (ref,), _ = ray.wait(list(self._running), num_returns=1)
            unit = self._running.pop(ref)
            try:
                result, changed, deleted = ray.get(ref)
            except ray.exceptions.RayTaskError as error:
                raise error.as_instanceof_cause() from None  # the unit's own error, not Ray's wrapper
            unpack(self.root, changed, deleted, unit.outputs)
            yield unit, result

    def close(self) -> None:
        """Cancels what is still running and disconnects (stopping the cluster when this engine started it)."""
        self._waiting.clear()
        for ref in self._running:
            self.ray.cancel(ref, force=True)
        self._running.clear()
        if self._started:
            self.ray.shutdown()


def make_engine(name: str, root: Path, workers: int = 2, address: str | None = None):
    """The engine called `name` for the results folder `root`: `local` (`workers` processes) or `ray` (at `address`)."""
    if name == "local":
        if address is not None:
            raise ValueError(f"--address {address!r} needs --engine ray")
        return LocalEngine(root, workers)
    if name == "ray":
        return RayEngine(root, address)
    raise ValueError(f"unknown engine {name!r}; choose from {', '.join(ENGINES)}")
