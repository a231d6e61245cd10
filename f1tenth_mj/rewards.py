"""The paper's reward signals (Evans et al., "Reward Signal Design for Autonomous Racing", Section V).

Each signal is a pure function of one `RewardStep`, the facts of a planner step measured against the
signal's reference line. The terminal rewards (crash -1, lap complete +1) replace these, and are applied by
the task, not here.

Where the paper's published code differs from its text, the text is the default:
- code: the steering penalty is squared and paired with a speed bonus (0.01 v/v_max - 0.01 (delta/delta_max)^2);
  text: -beta_steering |delta_ref| / delta_max.
- code: the cross-track distance is divided by a fixed 0.5 m; text: by the track width.
- code: the racing reward is added to the terminal reward and clipped; text: the terminal reward replaces it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from f1tenth_mj.sim.laps import arc_step

BETA_DISTANCE = 0.5
"""Total extra reward for driving a whole lap with the distance reward (paper, Table of hyper-parameters)."""
BETA_HEADING = 0.04
"""Weight of the scaled speed along the reference line in the cross-track & heading reward."""
BETA_CROSS_TRACK = 0.004
"""Weight of the scaled cross-track distance in the cross-track & heading reward."""
BETA_STEERING = 0.01
"""Weight of the scaled steering magnitude in the minimum steering reward."""

CRASH_REWARD = -1.0
"""Reward of the step on which the car crashes (the episode ends)."""
LAP_REWARD = 1.0
"""Reward of the step on which the car completes its lap (the episode ends)."""


@dataclasses.dataclass(frozen=True)
class RewardStep:
    """One planner step, measured against a reference line."""

    s_before: float
    """Arc length of the car's projection on the reference line before the step (m)."""
    s_after: float
    """Arc length after the step (m)."""
    line_length: float
    """Length of the reference line (m)."""
    cross_track: float
    """Signed distance from the reference line after the step (m)."""
    heading_error: float
    """Car yaw minus the reference line's heading after the step (rad)."""
    speed: float
    """Car speed after the step (m/s)."""
    track_width: float
    """Full width of the track at the car (m)."""
    steering_ref: float
    """Steering reference the planner sent during the step (rad)."""
    max_speed: float
    """Vehicle speed limit (m/s)."""
    max_steering: float
    """Vehicle steering limit (rad)."""


def progress(step: RewardStep) -> float:
    """Signed arc length gained along the reference line, across the start line too (m)."""
    return float(arc_step(step.s_before, step.s_after, step.line_length))


def no_racing(step: RewardStep) -> float:
    """r = 0: the agent only learns not to crash and to finish."""
    return 0.0


def distance(step: RewardStep, beta: float = BETA_DISTANCE) -> float:
    """r = beta_distance (s_t+1 - s_t) / s_total."""
    return beta * progress(step) / step.line_length


def cross_track_heading(
    step: RewardStep, beta_heading: float = BETA_HEADING, beta_cross_track: float = BETA_CROSS_TRACK
) -> float:
    """r = beta_heading (V / V_max) cos(theta) - beta_cross_track |d_c| / track width."""
    velocity_term = beta_heading * (step.speed / step.max_speed) * np.cos(step.heading_error)
    return float(velocity_term - beta_cross_track * abs(step.cross_track) / step.track_width)


def min_steering(step: RewardStep, beta: float = BETA_STEERING) -> float:
    """r = -beta_steering |delta_ref| / delta_max."""
    return -beta * abs(step.steering_ref) / step.max_steering
