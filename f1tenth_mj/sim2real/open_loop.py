"""Open-loop comparison: the same command sequences in two simulators, on an open field, from one pose.

Definitions used throughout:

- lateral acceleration: the acceleration of the centre of gravity normal to its own path (left positive),
  from the recorded positions, so both simulators are measured by one yardstick;
- path deviation: the distance between the two centres of gravity at the same distance driven since the
  manoeuvre's onset, the MuJoCo path moved rigidly onto the kinematic pose at the onset (matched by arc
  length, so neither a lag of the speed loop nor the run-up counts as a parting);
- validity: a step steer is valid for the kinematic model when that deviation stays within one car width
  (`VehicleParams.width`, 0.31 m) over the first `distance` metres (default 10 m) after the step; the
  validity limit is the kinematic steady-state lateral acceleration at which the deviation crosses the
  car width, interpolated between the step steers of one speed, and the lowest of them over all speeds.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from scipy.signal import chirp, savgol_filter

from f1tenth_mj.maps import save_map
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig, Simulator
from f1tenth_mj.track import Track
from f1tenth_mj.vehicle import VehicleParams

VALIDITY_DISTANCE = 10.0
"""Driving after the onset (m) over which a step steer's paths must stay within a car width."""

STEADY_WINDOW = 1.0
"""Final seconds of a manoeuvre averaged for its steady-state values (s)."""

RUN_UP = 2.0
"""Straight driving at the manoeuvre's speed before its onset (s): the speed loop settles in about 1 s."""

FIELD_SIZE = 80.0
"""Side of the open field (m): room for every manoeuvre (the longest drives 60 m), walls never reached."""

FIELD_RESOLUTION = 0.2
"""Cell size of the open field's grid (m)."""

SWEEP_SPEEDS = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
"""Speeds of the validity sweep's step steers (m/s)."""

SWEEP_ACCELS = (1.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0, 12.0, 14.0)
"""Nominal kinematic lateral accelerations of the validity sweep (m/s^2), denser near the grip limit."""

QUANTITIES = ("speed", "yaw_rate", "lateral_accel", "slip_angle")
"""The Trace series every comparison row reports."""

_DIFF_WINDOW = 11


@dataclasses.dataclass(frozen=True)
class Manoeuvre:
    """A command sequence: speed and steering references for each control step."""

    name: str
    """Unique label, e.g. `step_steer_v7.0_d0.150`."""
    kind: str
    """`step_steer`, `speed_steps` or `sine_sweep`."""
    speed_ref: np.ndarray
    """(T,) speed reference of each control step (m/s)."""
    steering_ref: np.ndarray
    """(T,) steering reference of each control step (rad)."""
    onset: int
    """Control step at which the manoeuvre proper begins (after the straight run-up)."""
    speed: float
    """Speed of the manoeuvre (m/s): the run-up speed, or the top speed of a speed-step sequence."""
    steering: float
    """Steering of the manoeuvre (rad): the step, or the sweep's amplitude; 0 for speed steps."""

    def __post_init__(self):
        if self.speed_ref.shape != self.steering_ref.shape or self.speed_ref.ndim != 1:
            raise ValueError(f"{self.name}: speed_ref {self.speed_ref.shape} and steering_ref "
                             f"{self.steering_ref.shape} must be equal 1-D shapes")
        if not 0 <= self.onset < len(self.speed_ref):
            raise ValueError(f"{self.name}: onset {self.onset} outside the {len(self.speed_ref)} steps")


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def _check_speed(speed: float, params: VehicleParams) -> None:
    if not 0 < speed <= params.max_speed:
        raise ValueError(f"speed must be in (0, {params.max_speed}] m/s, got {speed!r}")


def step_steer(speed: float, steering: float, params: VehicleParams, config: SimConfig,
               distance: float = VALIDITY_DISTANCE) -> Manoeuvre:
    """Straight at `speed`, then a step to `steering` held for `distance` metres plus one second."""
    _check_speed(speed, params)
    if not abs(steering) <= params.max_steering:
        raise ValueError(f"steering must be within +-{params.max_steering} rad, got {steering!r}")
    dt = config.control_dt
    onset = _steps(RUN_UP, dt)
    total = onset + _steps(distance / speed + STEADY_WINDOW, dt)
    steer = np.where(np.arange(total) >= onset, steering, 0.0)
    return Manoeuvre(f"step_steer_v{speed:.1f}_d{steering:.3f}", "step_steer", np.full(total, float(speed)),
                     steer, onset, float(speed), float(steering))


def speed_steps(levels, params: VehicleParams, config: SimConfig, dwell: float = 1.5) -> Manoeuvre:
    """Straight ahead through the speed references `levels` (m/s), `dwell` seconds each, from rest."""
    levels = np.asarray(levels, dtype=np.float64)
    if levels.ndim != 1 or len(levels) == 0 or np.any(levels < 0) or np.any(levels > params.max_speed):
        raise ValueError(f"speed levels must be a non-empty list in [0, {params.max_speed}] m/s, got {levels!r}")
    speed = np.repeat(levels, _steps(dwell, config.control_dt))
    name = "speed_steps_" + "-".join(f"{v:g}" for v in levels)
    return Manoeuvre(name, "speed_steps", speed, np.zeros_like(speed), 0, float(levels.max()), 0.0)


def sine_sweep(speed: float, amplitude: float, params: VehicleParams, config: SimConfig,
               f0: float = 0.2, f1: float = 2.0, duration: float = 8.0) -> Manoeuvre:
    """Straight at `speed`, then a steering sine whose frequency rises linearly from f0 to f1 Hz."""
    _check_speed(speed, params)
    if not 0 < amplitude <= params.max_steering:
        raise ValueError(f"amplitude must be in (0, {params.max_steering}] rad, got {amplitude!r}")
    if not 0 < f0 < f1:
        raise ValueError(f"sweep frequencies must satisfy 0 < f0 < f1, got f0={f0!r}, f1={f1!r}")
    dt = config.control_dt
    onset = _steps(RUN_UP, dt)
    t = np.arange(_steps(duration, dt)) * dt
    # phi=-90 makes the sweep a sine: it starts at zero steering, no step at the onset.
    steer = np.concatenate([np.zeros(onset), amplitude * chirp(t, f0, duration, f1, phi=-90.0)])
    return Manoeuvre(f"sine_sweep_v{speed:.1f}_a{amplitude:.2f}", "sine_sweep", np.full(len(steer), float(speed)),
                     steer, onset, float(speed), float(amplitude))


def standard_manoeuvres(params: VehicleParams, config: SimConfig) -> list[Manoeuvre]:
    """The reported set: step steers of 0.15 rad at four speeds, a speed-step sequence, two sine sweeps."""
    return [
        *(step_steer(v, 0.15, params, config) for v in (1.0, 3.0, 5.0, 7.0)),
        speed_steps((2.0, 5.0, params.max_speed, 3.0, 0.0), params, config),
        sine_sweep(3.0, 0.15, params, config),
        sine_sweep(6.0, 0.1, params, config),
    ]


@dataclasses.dataclass(frozen=True)
class Trace:
    """What one simulator did under one manoeuvre, sampled at the reset and after every control step."""

    simulator: str
    time: np.ndarray
    """(T,) simulated time (s)."""
    xy: np.ndarray
    """(T, 2) centre of gravity (m)."""
    yaw: np.ndarray
    """(T,) heading, unwrapped (rad)."""
    speed: np.ndarray
    """(T,) longitudinal speed (m/s)."""
    yaw_rate: np.ndarray
    """(T,) yaw rate (rad/s)."""
    slip_angle: np.ndarray
    """(T,) side-slip angle of the centre of gravity (rad)."""
    steering: np.ndarray
    """(T,) bicycle steering angle (rad)."""
    ended: str
    """`crashed` or `physics_failure` when the run stopped before the manoeuvre's end, else empty."""

    @property
    def distance(self) -> np.ndarray:
        """(T,) path length driven since the reset (m)."""
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1))])

    @property
    def lateral_accel(self) -> np.ndarray:
        """(T,) acceleration normal to the driven path, left positive (m/s^2)."""
        # Local cubic fits over 0.1 s differentiate the positions without amplifying contact jitter.
        dt = float(self.time[1] - self.time[0])
        window = min(_DIFF_WINDOW, len(self.time) - (1 - len(self.time) % 2))
        velocity = savgol_filter(self.xy, window, 3, deriv=1, delta=dt, axis=0)
        accel = savgol_filter(self.xy, window, 3, deriv=2, delta=dt, axis=0)
        speed = np.linalg.norm(velocity, axis=1)
        normal = velocity[:, 0] * accel[:, 1] - velocity[:, 1] * accel[:, 0]
        return np.divide(normal, speed, out=np.zeros_like(speed), where=speed > 1e-6)


def drive(sim: Simulator, manoeuvre: Manoeuvre, pose) -> Trace:
    """Runs a manoeuvre open loop from `pose` at rest, one control step per command."""
    states = [sim.reset(pose=pose)]
    ended = ""
    for speed, steering in zip(manoeuvre.speed_ref, manoeuvre.steering_ref):
        state = sim.step(float(speed), float(steering))
        if state.physics_failure or state.crashed:
            ended = "physics_failure" if state.physics_failure else "crashed"
            break
        states.append(state)
    column = lambda key: np.array([getattr(s, key) for s in states], dtype=np.float64)  # noqa: E731
    poses = np.array([s.pose for s in states], dtype=np.float64)
    return Trace(
        simulator=type(sim).__name__, time=column("time"), xy=poses[:, :2], yaw=np.unwrap(poses[:, 2]),
        speed=column("speed"), yaw_rate=column("yaw_rate"), slip_angle=column("slip_angle"),
        steering=column("steering"), ended=ended,
    )


def aligned_path(reference: Trace, other: Trace, start: int) -> np.ndarray:
    """(T_other, 2) the other path moved rigidly so that its pose at step `start` is the reference's."""
    angle = reference.yaw[start] - other.yaw[start]
    c, s = np.cos(angle), np.sin(angle)
    return (other.xy - other.xy[start]) @ np.array([[c, s], [-s, c]]) + reference.xy[start]


def arc_matched_deviation(reference: Trace, other: Trace, start: int = 0) -> np.ndarray:
    """(T,) distance from each reference point to the other path's point at the same distance driven since `start`.

    The other path is first aligned to the reference at `start` (`aligned_path`): a run-up that ended a few
    centimetres apart, as two speed loops do, is not the manoeuvre's parting.
    """
    if start >= len(other.time):
        raise ValueError(f"the other run ended ({other.ended}) at step {len(other.time) - 1}, before step {start}")
    xy = aligned_path(reference, other, start)
    s_ref = reference.distance - reference.distance[start]
    s_other = other.distance - other.distance[start]
    # np.interp needs increasing abscissae; a car at rest adds repeated distances.
    s_other, keep = np.unique(s_other, return_index=True)
    x = np.interp(s_ref, s_other, xy[keep, 0])
    y = np.interp(s_ref, s_other, xy[keep, 1])
    deviation = np.hypot(x - reference.xy[:, 0], y - reference.xy[:, 1])
    # Before the onset the paths are not compared; beyond the other car's last point the comparison is
    # undefined: the run ended or it drove less far.
    deviation[:start] = np.nan
    deviation[s_ref > s_other[-1] + 1e-9] = np.nan
    return deviation


@dataclasses.dataclass(frozen=True)
class Comparison:
    """One manoeuvre in the reference simulator (the kinematic model) and the other (MuJoCo)."""

    manoeuvre: Manoeuvre
    reference: Trace
    other: Trace
    deviation: np.ndarray
    """(T_reference,) arc-matched path deviation (m), NaN before the onset and where the other run has no match."""

    def row(self, distance: float = VALIDITY_DISTANCE, width: float = VehicleParams().width) -> dict:
        """Per quantity: steady-state and peak values of both, RMS difference after the onset; path deviation."""
        m, ref, oth = self.manoeuvre, self.reference, self.other
        n = min(len(ref.time), len(oth.time))
        steady = max(m.onset, n - int(round(STEADY_WINDOW / (ref.time[1] - ref.time[0]))))
        row = dict(manoeuvre=m.name, kind=m.kind, speed=m.speed, steering=m.steering)
        for key in QUANTITIES:
            a, b = getattr(ref, key)[:n], getattr(oth, key)[:n]
            row.update({
                f"{key}_kin_ss": float(np.mean(a[steady:])), f"{key}_mj_ss": float(np.mean(b[steady:])),
                f"{key}_kin_peak": float(np.max(np.abs(a))), f"{key}_mj_peak": float(np.max(np.abs(b))),
                f"{key}_rms_diff": float(np.sqrt(np.mean((a[m.onset:] - b[m.onset:]) ** 2))),
            })
        window = (ref.distance - ref.distance[m.onset]) <= distance
        parting = self.deviation[window]
        parting = float(np.nanmax(parting)) if np.any(np.isfinite(parting)) else float("nan")
        finite = self.deviation[np.isfinite(self.deviation)]
        return dict(row, deviation_max_m=parting, deviation_end_m=float(finite[-1]) if len(finite) else float("nan"),
                    valid=bool(parting <= width), ended_kin=ref.ended, ended_mj=oth.ended)


def compare(reference_sim: Simulator, other_sim: Simulator, manoeuvre: Manoeuvre, pose) -> Comparison:
    """Drives one manoeuvre in both simulators from the same pose and matches the paths after the onset."""
    reference = drive(reference_sim, manoeuvre, pose)
    other = drive(other_sim, manoeuvre, pose)
    return Comparison(manoeuvre, reference, other, arc_matched_deviation(reference, other, manoeuvre.onset))


def open_field(size: float = FIELD_SIZE, resolution: float = FIELD_RESOLUTION) -> Track:
    """A square free field of side `size` metres centred on the origin, walled only at its edge."""
    if not size >= 20.0:
        raise ValueError(f"the open field needs a side of at least 20 m, got {size!r}")
    cells = int(round(size / resolution))
    free = np.zeros((cells, cells), dtype=bool)
    free[1:-1, 1:-1] = True
    with tempfile.TemporaryDirectory() as folder:
        spec = save_map(Path(folder) / "open_field.yaml", free, resolution, origin=(-size / 2, -size / 2, 0.0))
    # The center line only anchors the track's projection; the manoeuvres ignore it.
    angle = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    radius = size / 4
    half_width = size / 4 - 2 * resolution
    return Track.from_centerline(radius * np.column_stack([np.cos(angle), np.sin(angle)]), half_width, half_width,
                                 map=spec, name="open_field")


def field_start(track: Track) -> tuple[float, float, float]:
    """The manoeuvres' start pose, facing +x: 10 m in from the field's left edge and 20 m up from its bottom.

    Left of the start lies the most room: the sine sweeps drift up to 40 m to the left, the step steers
    circle within 10 m either side.
    """
    x0, y0, _ = track.map.origin
    return (x0 + 10.0, y0 + 20.0, 0.0)


@dataclasses.dataclass
class Bench:
    """The two simulators on the open field, built once and reset for every manoeuvre."""

    reference: Simulator
    other: Simulator
    pose: tuple[float, float, float]

    @classmethod
    def build(cls, params: VehicleParams | None = None, config: SimConfig | None = None,
              reference: str = "kinematic", other: str = "mujoco") -> Bench:
        """Both simulators by name on a fresh open field."""
        field = open_field()
        return cls(make_simulator(reference, field, params, config), make_simulator(other, field, params, config),
                   field_start(field))

    def compare(self, manoeuvre: Manoeuvre) -> Comparison:
        """One manoeuvre in both simulators."""
        return compare(self.reference, self.other, manoeuvre, self.pose)


def validity_sweep(bench: Bench, speeds=SWEEP_SPEEDS, lateral_accels=SWEEP_ACCELS,
                   distance: float = VALIDITY_DISTANCE, progress=None) -> list[dict]:
    """Step steers at each speed sized for each nominal kinematic lateral acceleration (m/s^2); one row each;
    `progress(1, name)` is told of each (speed, acceleration) case as it is done or skipped.

    The steering for a nominal acceleration a at speed v is atan(a L / v^2) (the kinematic model's
    steady turn, neglecting its small side-slip); steerings beyond the limit are skipped.
    """
    params = bench.reference.params
    config = bench.reference.config
    rows = []
    for speed in speeds:
        for accel in lateral_accels:
            steering = float(np.arctan(accel * params.wheelbase / speed**2))
            if steering <= params.max_steering:
                row = bench.compare(step_steer(speed, steering, params, config, distance)).row(distance, params.width)
                rows.append(dict(row, nominal_lateral_accel=float(accel)))
            if progress:
                progress(1, f"step steer {speed:g} m/s, {accel:g} m/s^2")
    return rows


def validity_limit(rows: list[dict], width: float = VehicleParams().width) -> dict:
    """The kinematic steady lateral acceleration where the deviation crosses `width`, per speed and overall.

    Per speed, the first crossing between consecutive step steers (sorted by lateral acceleration) is
    interpolated linearly; a speed whose step steers all stay within `width` has no crossing (None).
    """
    per_speed = {}
    for speed in sorted({r["speed"] for r in rows}):
        cases = sorted((r for r in rows if r["speed"] == speed), key=lambda r: r["lateral_accel_kin_ss"])
        accel = [c["lateral_accel_kin_ss"] for c in cases]
        # A run the other simulator ended early (a spin into the wall) has parted by definition.
        deviation = [c["deviation_max_m"] if np.isfinite(c["deviation_max_m"]) else np.inf for c in cases]
        limit = None
        for i, d in enumerate(deviation):
            if d > width:
                if i == 0:  # the first case already parted: the limit lies at or below it
                    limit = accel[0]
                else:  # an infinite d (an ended run) puts the crossing at the last valid case
                    fraction = (width - deviation[i - 1]) / (d - deviation[i - 1])
                    limit = accel[i - 1] + fraction * (accel[i] - accel[i - 1])
                break
        per_speed[f"{speed:g}"] = None if limit is None else float(limit)
    found = [v for v in per_speed.values() if v is not None]
    return dict(width_m=width, per_speed=per_speed, limit=min(found) if found else None)
