"""Global planning: the minimum-curvature racing line, its time-optimal speed profile, raceline files."""

from f1tenth_mj.plan.raceline import Raceline, centerline_plan, plan_raceline
from f1tenth_mj.plan.speed import SpeedLimits, lap_time, speed_profile

__all__ = ["Raceline", "SpeedLimits", "centerline_plan", "lap_time", "plan_raceline", "speed_profile"]
