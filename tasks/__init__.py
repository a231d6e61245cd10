"""The task suite: one dm_control task per reward signal of the paper.

    import tasks
    env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", seed=0)

Each module declares its tasks in a `containers.TaggedTasks` registry, as dm_control's suite does.
"""

from __future__ import annotations

import collections.abc  # noqa: F401  (dm_control.utils.containers uses it without importing it)

from f1tenth_mj.sim import SIMULATORS
from tasks import cth, distance, min_steering, no_racing

_MODULES = (no_racing, distance, cth, min_steering)
_TASKS = {name: factory for module in _MODULES for name, factory in module.SUITE.items()}

ALL_TASKS = tuple(_TASKS)
"""Names of every registered task."""

def tagged(tag: str) -> tuple[str, ...]:
    """Names of the tasks that carry a tag (e.g. "centerline", "mincurve", "position", "velocity", "action")."""
    return tuple(name for module in _MODULES for name in module.SUITE.tagged(tag))


def load(task: str, track="oval_small", simulator: str = "mujoco", obstacles: bool = True, seed=None, **options):
    """The dm_control Environment of a task on a track (built-in name or map YAML) and simulator."""
    if task not in _TASKS:
        raise ValueError(f"unknown task {task!r}; registered tasks: {', '.join(ALL_TASKS)}")
    if simulator not in SIMULATORS:
        raise ValueError(f"unknown simulator {simulator!r}; choose one of {', '.join(SIMULATORS)}")
    return _TASKS[task](track=track, simulator=simulator, obstacles=obstacles, seed=seed, **options)
