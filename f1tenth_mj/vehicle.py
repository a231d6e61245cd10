"""Vehicle parameters: the one description of the car that both simulators read."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """An F1TENTH car (the common F1TENTH parameters; steering and speed limits of the paper's car)."""

    lf: float = 0.15875
    """Centre of gravity to front axle (m)."""
    lr: float = 0.17145
    """Centre of gravity to rear axle (m)."""
    width: float = 0.31
    """Body width (m)."""
    length: float = 0.58
    """Body length (m)."""
    mass: float = 3.74
    """Total mass (kg)."""
    yaw_inertia: float = 0.04712
    """Yaw moment of inertia about the centre of gravity (kg m^2)."""
    cg_height: float = 0.074
    """Centre of gravity above the ground (m)."""
    wheel_radius: float = 0.05
    """Wheel radius (m)."""
    wheel_width: float = 0.045
    """Tyre width (m)."""
    track_width: float = 0.27
    """Distance between the left and right wheel centres (m)."""
    max_steering: float = 0.4
    """Steering limit of the bicycle-model angle (rad), the paper's car."""
    max_steering_rate: float = 3.2
    """Steering rate limit (rad/s)."""
    max_speed: float = 7.0
    """Speed limit (m/s), the paper's car."""
    max_accel: float = 9.51
    """Longitudinal acceleration limit (m/s^2)."""
    max_decel: float = 9.51
    """Braking limit (m/s^2)."""
    friction: float = 1.0
    """Tyre-road friction coefficient."""
    plan_grip: float = 0.6
    """Fraction of the friction limit the racing plan uses: at 0.8 pure pursuit loses the MuJoCo car on every
    built-in track, at 0.6 it laps them all (and Porto in 7.7 s; the paper's code planned with mu = 0.523: 7.2 s)."""
    speed_gain: float = 10.0
    """Proportional gain of the speed loop: accel = gain (v_ref - v), clipped (the paper's code)."""
    steering_gain: float = 40.0
    """Proportional gain of the steering loop: rate = gain (delta_ref - delta), clipped (the paper's code)."""

    @property
    def wheelbase(self) -> float:
        """Front to rear axle (m)."""
        return self.lf + self.lr

    @property
    def max_lateral_accel(self) -> float:
        """Friction-limited acceleration (m/s^2)."""
        return self.friction * 9.81

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"VehicleParams.{field.name} must be a positive number, got {value!r}")
