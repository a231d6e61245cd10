"""Named environment presets: one declaration of the settings a task runs under, chosen per task.

- `testbed`: the project's environment: the full car footprint, 3-4 always-passable 0.6 m squares anywhere
  across the track, pure pursuit on the racing line at its planned speed, MuJoCo-grade crash tests.
- `paper_text`: what the paper's text says (10 beams over 180 degrees to 4 m, 3-4 squares of 0.6 m "randomly
  spawned along the track", pure pursuit with a fixed look-ahead, v_ref = v_pf): our car and physics elsewhere;
  the text promises no passable gap, so none is kept.
- `paper_code`: the environment the authors' published agents were trained in (../shared/paper_agents/README.md):
  their waypoint follower, speed rule, car (a point within 0.1 m of a wall crashes; wheelbase 0.328 m,
  8 m/s^2), obstacle rule (1-6 axis-aligned 0.55 m squares on the racing line), ray-march range finder with
  its noise, start, lap rule (within 0.6 m of the start after 5 s) and 50 s timeout. Their car is a point on a
  kinematic bicycle referenced at its rear axle, so this preset is for the kinematic simulator.

Each preset selects options of the existing pieces (SimConfig, VehicleParams, the obstacle samplers, the path
followers and the planner's speed rules); `envs.make_environment(preset=...)` builds a task from one.
"""

from __future__ import annotations

import dataclasses

from f1tenth_mj.planners import require_positive
from f1tenth_mj.rewards import CRASH_REWARD
from f1tenth_mj.sim.base import SimConfig
from f1tenth_mj.vehicle import VehicleParams

FOLLOWERS = ("pure_pursuit", "waypoints")
"""Path followers: pure pursuit on the racing line, or the authors' follower on its waypoints."""

OBSTACLE_RULES = ("passable", "waypoints")
"""Obstacle samplers: squares anywhere inside the track (sim.obstacles.sample_obstacles), or the authors'
squares at random waypoints of the reference path (sim.obstacles.sample_waypoint_obstacles)."""

LAP_RULES = ("progress", "near_start")
"""When a lap counts: after one track length of progress along the center line, or (the authors') when the car
comes within lap_radius of its start after lap_min_time."""


@dataclasses.dataclass(frozen=True)
class Preset:
    """The settings of a task's environment besides its reward signal, track and simulator."""

    name: str
    """The registry name."""
    vehicle: VehicleParams = VehicleParams()
    """The car both simulators and the planner read."""
    sim: SimConfig = SimConfig()
    """Rates, sensor, crash test and obstacle count and size."""
    follower: str = "pure_pursuit"
    """One of FOLLOWERS."""
    lookahead: float = 1.0
    """Look-ahead of the follower (m)."""
    lookahead_time: float = 0.0
    """Pure pursuit only: look-ahead as the distance the planned speed covers in this time (s), at least
    `lookahead`; 0 keeps it fixed."""
    speed_scale: float = 1.0
    """Share of the path's planned speed the follower asks for."""
    waypoint_spacing: float = 0.75
    """Spacing (m) of the waypoints the racing line is resampled to for the "waypoints" follower and obstacle rule
    (the authors' Porto path: 38 waypoints over 27.8 m)."""
    speed_rule: str = "raceline"
    """The modification planner's speed rule (planners.modification.SPEED_RULES)."""
    v_max_planner: float = 6.0
    """Speed cap (m/s) of the "steering" speed rule."""
    f_s: float = 0.9
    """Share of the friction-limited speed of the "steering" speed rule."""
    obstacle_rule: str = "passable"
    """One of OBSTACLE_RULES."""
    obstacle_min_gap: float = VehicleParams().width + 0.4
    """Free lateral gap (m) the "passable" rule keeps beside the squares."""
    range_noise: float = 0.0
    """Standard deviation (m) of Gaussian noise on the range readings the agent observes."""
    range_proximity: float = 0.0
    """How the network reads ranges r: 0, as r / max_range (the paper's); c > 0 (m), as c / (r + c), which spreads
    the near ranges a close pass depends on (c reads 0.5) and keeps the far ones apart less."""
    start: str = "line"
    """Where episodes start (envs.STARTS)."""
    lap_rule: str = "progress"
    """One of LAP_RULES."""
    lap_radius: float = 0.6
    """Distance (m) to the start within which the "near_start" rule counts a lap."""
    lap_min_time: float = 5.0
    """Time (s) after the start that must pass before the "near_start" rule counts a lap."""
    time_limit: float | None = None
    """Episode time limit (s); None: three planned lap times plus 5 s."""
    crash_reward: float = CRASH_REWARD
    """Reward of the step that crashes (the paper's -1); a training change weighs a crash against the reward
    signal without changing the signal."""

    def __post_init__(self):
        if self.range_proximity < 0:
            raise ValueError(f"range_proximity must be >= 0 m, got {self.range_proximity}")
        if self.range_proximity and self.range_noise:
            raise ValueError(f"range_noise {self.range_noise} is added to ranges read as r / max_range: it needs "
                             f"range_proximity 0, not {self.range_proximity}")
        # The follower's numbers are checked here too, not only by the follower: evaluation builds its task in
        # worker processes, where an error would surface as a broken pool instead of one line naming the value.
        require_positive(lookahead=self.lookahead, speed_scale=self.speed_scale)
        if not (isinstance(self.crash_reward, (int, float)) and -1e6 < self.crash_reward <= 0):
            raise ValueError(f"crash_reward must be a number in (-1e6, 0], got {self.crash_reward!r}")
        if self.lookahead_time < 0:
            raise ValueError(f"lookahead_time must be >= 0 s, got {self.lookahead_time}")
        if self.lookahead_time and self.follower != "pure_pursuit":
            raise ValueError(f"lookahead_time {self.lookahead_time} is pure pursuit's; the {self.follower!r} "
                             f"follower's look-ahead is fixed")
        for field, allowed in (("follower", FOLLOWERS), ("obstacle_rule", OBSTACLE_RULES), ("lap_rule", LAP_RULES)):
            if getattr(self, field) not in allowed:
                raise ValueError(f"unknown {field} {getattr(self, field)!r}; choose one of {', '.join(allowed)}")

    def to_dict(self) -> dict:
        """The settings as plain JSON values, to record beside every run and result."""
        return dataclasses.asdict(self)


_REAR_AXLE = 1e-3  # centre of gravity to rear axle (m) of the paper code's car: at the axle, as positive as allowed

PRESETS = {
    preset.name: preset
    for preset in (
        Preset("testbed"),
        Preset("paper_text", obstacle_min_gap=0.01),
        Preset(
            "paper_code",
            # Their car is a kinematic bicycle referenced at its rear axle: with the centre of gravity there, the
            # point our kinematic model reports (and the follower, crash test, range finder and lap rule use) is
            # theirs, for the same rigid-body motion. (MuJoCo's car would carry no load on its front wheels.)
            vehicle=VehicleParams(lf=0.328 - _REAR_AXLE, lr=_REAR_AXLE, max_accel=8.0, max_decel=8.0, plan_grip=0.523),
            sim=SimConfig(num_obstacles=(1, 6), obstacle_size=0.55, collision="point", range_finder="march"),
            follower="waypoints",
            lookahead=1.5,
            speed_scale=0.9,
            speed_rule="lateral_accel",
            obstacle_rule="waypoints",
            range_noise=0.04,
            lap_rule="near_start",
            time_limit=50.0,
        ),
    )
}
"""The registered presets by name."""

DEFAULT_PRESET = "testbed"


def get_preset(name: str, changes: dict | None = None) -> Preset:
    """The registered preset called name, with `changes` to its settings by field name ("obstacle_rule",
    "sim.collision", "vehicle.lf": a rung between two presets); lists become tuples, as JSON gives them back."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    preset = PRESETS[name]
    if not changes:
        return preset
    top, nested = {}, {"sim": {}, "vehicle": {}}
    for key, value in changes.items():
        value = tuple(value) if isinstance(value, list) else value
        group, _, field = key.rpartition(".")
        known = {f.name for f in dataclasses.fields(getattr(preset, group) if group in nested else preset)}
        if group not in ("", *nested) or field not in known or field == "name":
            raise ValueError(f"unknown preset setting {key!r}; give a field of Preset, sim.<SimConfig field> or "
                             "vehicle.<VehicleParams field>")
        (nested[group] if group else top)[field] = value
    return dataclasses.replace(preset, **top, **{group: dataclasses.replace(getattr(preset, group), **fields)
                                                 for group, fields in nested.items() if fields})
