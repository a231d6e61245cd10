"""Worker processes that end with the process that started them, however it ends (SIGKILL included).

A pool worker left behind by a killed parent waits on its task queue for ever, or finishes the long episode it
was given, burning a core for nothing. Every pool of the project starts its workers through `worker_pool`.
Imports nothing of the project.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import multiprocessing.connection
import os
import threading
from collections.abc import Callable


def exit_with_parent() -> None:
    """Ends this process as soon as the process that started it ends (in a worker; nothing in a main process)."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch():
        multiprocessing.connection.wait([parent.sentinel])  # readable once the parent has ended
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _start_worker(initializer: Callable | None, initargs: tuple) -> None:
    exit_with_parent()
    if initializer is not None:
        initializer(*initargs)


def worker_pool(workers: int, start_method: str, initializer: Callable | None = None,
                initargs: tuple = ()) -> concurrent.futures.ProcessPoolExecutor:
    """A process pool of `workers` started by `start_method` ("spawn" or "forkserver") whose workers end with
    this process; `initializer(*initargs)` runs in each worker first, as ProcessPoolExecutor's."""
    context = multiprocessing.get_context(start_method)
    return concurrent.futures.ProcessPoolExecutor(workers, context, _start_worker, (initializer, initargs))


def stop_pool(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Drops a pool's queued work and ends its workers at once, mid-task (shutdown alone waits for them)."""
    processes = list((pool._processes or {}).values())  # no public way before Python 3.14; shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=10)
        if process.is_alive():  # SIGTERM ignored
            process.kill()
