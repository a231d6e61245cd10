"""Classic planners, plain callables of the simulator state that return (speed_ref, steering_ref)."""

import math


def require_positive(**values: float) -> None:
    """Refuse a planner setting that is not a finite positive number, naming it."""
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive, got {value!r}")
