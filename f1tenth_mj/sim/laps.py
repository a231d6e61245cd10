"""Lap counting from the arc length of the car's projection onto the center line."""

from __future__ import annotations

import math


def arc_step(s_prev, s, length: float):
    """Signed arc length from s_prev to s the shorter way round (floats or arrays): a car moves far less than half a lap between updates."""
    # Plain operators: on floats they stay floats (numpy's scalars would cost more than the lap counter's update).
    return (s - s_prev + length / 2) % length - length / 2


def lap_completed(progress, laps, length: float):
    """Whether the progress has passed the next multiple of the length (floats and ints, or arrays)."""
    return progress >= (laps + 1) * length


class LapCounter:
    """Unwrapped progress along a closed line; a lap counts when the progress passes the next multiple of its length.

    Progress is measured from the reset point, so with the default start pose (s = 0) a lap completes on
    crossing the start line forwards after driving the whole lap. Reversing across the start line lowers
    the progress, so driving forwards again first has to make that distance up: nothing is counted twice.
    """

    def __init__(self, centerline):
        self.length = float(centerline.length)
        if not self.length > 0:
            raise ValueError(f"a lap counter needs a line of positive length, got {self.length!r}")
        self.reset(0.0)

    def reset(self, s0: float, time: float = 0.0) -> None:
        """Start counting at arc length s0 and time."""
        self._s = self._checked(s0)
        self._lap_start = float(time)
        self.progress = 0.0
        self.laps = 0
        self.lap_times: list[float] = []

    def update(self, s: float, time: float) -> bool:
        """Advance to arc length s at time; True on the update that completes a lap."""
        s = self._checked(s)
        self.progress += arc_step(self._s, s, self.length)
        self._s = s
        if not lap_completed(self.progress, self.laps, self.length):
            return False
        self.laps += 1
        self.lap_times.append(float(time) - self._lap_start)
        self._lap_start = float(time)
        return True

    @staticmethod
    def _checked(s: float) -> float:
        if not math.isfinite(s):
            raise ValueError(f"arc length must be finite, got {s!r}")
        return float(s)
