"""Time-optimal speed profiles along a closed line: TOPPRA under a friction circle, and a forward-backward check."""

from __future__ import annotations

import dataclasses

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from f1tenth_mj.vehicle import VehicleParams

# Sides of the inscribed polygon standing in for the friction circle: the polygon is cos(pi / 64) = 0.9988
# of the circle, so the lap time moves by about 0.1 % from 64 sides on.
FRICTION_SIDES = 64

# A closed profile is planned over this many laps from and to rest; the middle lap is far enough from
# both ends that its start and end speeds agree.
_LAPS = 3


@dataclasses.dataclass(frozen=True)
class SpeedLimits:
    """What bounds the speed along a line: a speed limit, a friction circle, optional drive and brake limits."""

    v_max: float
    """Speed limit (m/s)."""
    a_max: float
    """Radius of the friction circle: combined lateral and longitudinal acceleration (m/s^2)."""
    accel: float | None = None
    """Longitudinal acceleration limit (m/s^2); None: only the friction circle."""
    decel: float | None = None
    """Braking limit (m/s^2), positive; None: only the friction circle."""

    def __post_init__(self):
        for name in ("v_max", "a_max", "accel", "decel"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"SpeedLimits.{name} must be positive, got {value!r}")

    @classmethod
    def from_params(cls, params: VehicleParams | None = None, **overrides) -> "SpeedLimits":
        """The car's limits (max_speed, friction * g, max_accel, max_decel), any of them overridden by keyword."""
        params = params or VehicleParams()
        limits = dict(v_max=params.max_speed, a_max=params.max_lateral_accel,
                      accel=params.max_accel, decel=params.max_decel)
        unknown = set(overrides) - set(limits)
        if unknown:
            raise ValueError(f"unknown speed limits {sorted(unknown)}")
        limits.update(overrides)
        return cls(**limits)


class _FrictionPolygon(toppra.constraint.LinearConstraint):
    """cos(t_j) s_ddot + sin(t_j) kappa(s) s_dot^2 <= a_max cos(pi / sides): the friction circle as a polygon."""

    def __init__(self, kappa: np.ndarray, limits: SpeedLimits, sides: int):
        super().__init__()
        self.set_discretization_type(toppra.constraint.DiscretizationType.Interpolation)
        self.identical = True
        self._kappa = kappa
        self._limits = limits
        angles = 2 * np.pi * np.arange(sides) / sides
        self._F = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        self._g = np.full(sides, limits.a_max * np.cos(np.pi / sides))

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        if len(gridpoints) != len(self._kappa):
            raise ValueError(f"expected {len(self._kappa)} gridpoints, got {len(gridpoints)}")
        # v = (u, kappa x): the longitudinal and lateral accelerations at each gridpoint.
        a = np.tile([1.0, 0.0], (len(gridpoints), 1))
        b = np.stack([np.zeros_like(self._kappa), self._kappa], axis=1)
        lim = self._limits
        # The circle bounds |u| by a_max already; infinite bounds break toppra's seidel solver.
        ubound = np.tile([-min(lim.decel or np.inf, lim.a_max), min(lim.accel or np.inf, lim.a_max)],
                         (len(gridpoints), 1))
        xbound = np.tile([0.0, lim.v_max**2], (len(gridpoints), 1))
        # toppra returns (..., ubound, xbound); its converter passes the last two through in place.
        return toppra.constraint.linear_constraint.canlinear_colloc_to_interpolate(
            a, b, np.zeros_like(a), self._F, self._g, ubound, xbound, gridpoints, identical=True)


def _check_line(s, kappa, length) -> tuple[np.ndarray, np.ndarray, float]:
    s = np.asarray(s, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    if s.ndim != 1 or s.shape != kappa.shape or len(s) < 3:
        raise ValueError(f"s and kappa must be matching 1-D arrays of >= 3 points, got {s.shape} and {kappa.shape}")
    if s[0] != 0 or np.any(np.diff(s) <= 0) or not length > s[-1]:
        raise ValueError(f"s must increase from 0 to below length={length}, got s[0]={s[0]}, s[-1]={s[-1]}")
    if not np.all(np.isfinite(kappa)):
        raise ValueError("kappa must be finite")
    return s, kappa, float(length)


def _laps(s, kappa, length) -> tuple[np.ndarray, np.ndarray]:
    """Knots of _LAPS laps end to end, closed by the first knot after the last lap."""
    grid = np.concatenate([s + k * length for k in range(_LAPS)] + [[_LAPS * length]])
    return grid, np.concatenate([np.tile(kappa, _LAPS), kappa[:1]])


def _middle_lap(v_laps: np.ndarray, n: int) -> np.ndarray:
    v = v_laps[n:2 * n].copy()
    if abs(v_laps[2 * n] - v[0]) > 1e-3 * max(v[0], 1.0):
        raise ValueError(f"the speed profile is not periodic ({v[0]:.3f} vs {v_laps[2 * n]:.3f} m/s): line too short?")
    return v


def _accelerations(s, v, length) -> np.ndarray:
    """Constant acceleration from each knot to the next, (v_next^2 - v^2) / (2 ds)."""
    ds = np.diff(np.append(s, length))
    return (np.roll(v, -1) ** 2 - v**2) / (2 * ds)


def speed_profile(s, kappa, length: float, limits: SpeedLimits, sides: int = FRICTION_SIDES):
    """Time-optimal speeds (N,) and accelerations (N,) at the knots s (N,) of a closed line with curvature kappa (TOPPRA)."""
    s, kappa, length = _check_line(s, kappa, length)
    if sides < 8:
        raise ValueError(f"sides must be >= 8, got {sides}")
    grid, kappa_laps = _laps(s, kappa, length)
    # Parametrise by arc length itself (a one-dimensional identity path): s_dot is the speed.
    path = toppra.SplineInterpolator(grid, grid[:, None])
    algorithm = toppra.algorithm.TOPPRA([_FrictionPolygon(kappa_laps, limits, sides)], path,
                                        gridpoints=grid, solver_wrapper="seidel")
    _, sd, _ = algorithm.compute_parameterization(0.0, 0.0)
    if sd is None:
        raise ValueError("TOPPRA found no feasible speed profile")
    v = _middle_lap(np.asarray(sd), len(s))
    return v, _accelerations(s, v, length)


def forward_backward(s, kappa, length: float, limits: SpeedLimits):
    """The same profile by the classic forward (accelerate) and backward (brake) passes on the friction circle."""
    s, kappa, length = _check_line(s, kappa, length)
    grid, kappa_laps = _laps(s, kappa, length)
    ds = np.diff(grid)
    a2 = limits.a_max**2
    accel, decel = limits.accel or np.inf, limits.decel or np.inf
    # Squared-speed limit from the speed limit and from lateral acceleration alone.
    x = np.minimum(limits.v_max**2, limits.a_max / np.maximum(np.abs(kappa_laps), 1e-9))
    x[0] = x[-1] = 0.0
    for i in range(len(ds)):
        spare = np.sqrt(max(a2 - (kappa_laps[i] * x[i]) ** 2, 0.0))
        x[i + 1] = min(x[i + 1], x[i] + 2 * ds[i] * min(accel, spare))
    for i in range(len(ds) - 1, -1, -1):
        spare = np.sqrt(max(a2 - (kappa_laps[i + 1] * x[i + 1]) ** 2, 0.0))
        x[i] = min(x[i], x[i + 1] + 2 * ds[i] * min(decel, spare))
    v = _middle_lap(np.sqrt(x), len(s))
    return v, _accelerations(s, v, length)


def lap_time(s, v, length: float | None = None) -> float:
    """Time to drive knots s at speeds v, at constant acceleration between knots; with length, back to s[0] too."""
    s = np.asarray(s, dtype=float)
    v = np.asarray(v, dtype=float)
    if s.shape != v.shape or s.ndim != 1 or len(s) < 2:
        raise ValueError(f"s and v must be matching 1-D arrays, got {s.shape} and {v.shape}")
    if np.any(v <= 0) or not np.all(np.isfinite(v)):
        raise ValueError(f"speeds must be positive and finite, got min {v.min()}")
    if length is not None:
        if not length > s[-1]:
            raise ValueError(f"length={length} must exceed the last knot s={s[-1]}")
        s, v = np.append(s, s[0] + length), np.append(v, v[0])
    return float(np.sum(2 * np.diff(s) / (v[:-1] + v[1:])))
