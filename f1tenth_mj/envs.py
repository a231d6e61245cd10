"""The machinery every racing task shares: a dm_control Physics over a simulator, and one Task class.

A task differs from another only by its reward signal and the reference line that signal measures against
(`tasks/` declares them). One environment step is one planner decision: `SimConfig.planner_every` control
steps of `SimConfig.control_dt` (0.1 s with the defaults, as the paper's code).
"""

from __future__ import annotations

import dataclasses
import functools
from collections import OrderedDict
from typing import Callable

import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from f1tenth_mj import rewards
from f1tenth_mj.plan.raceline import Raceline, centerline_plan, plan_raceline
from f1tenth_mj.plan.speed import SpeedLimits
from f1tenth_mj.planners.modification import POLICY_KEYS, ModificationPlanner, finite32
from f1tenth_mj.planners.pure_pursuit import PurePursuit
from f1tenth_mj.planners.waypoint_follower import WaypointFollower, Waypoints
from f1tenth_mj.presets import DEFAULT_PRESET, Preset, get_preset
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.sim.base import SimConfig, SimState, Simulator
from f1tenth_mj.sim.laps import arc_step
from f1tenth_mj.sim.obstacles import check_capacity, sample_obstacles, sample_waypoint_obstacles
from f1tenth_mj.track import Track, load_track
from f1tenth_mj.vehicle import VehicleParams

STATUS_KEYS = ("crashed", "lap_complete", "physics_failure", "lap_time", "progress")
"""Observation entries that report the episode's outcome; they are not network inputs."""

REFERENCES = ("centerline", "mincurve")
"""The reference lines a reward signal can measure against."""

OUTCOMES = ("completed", "crashed", "timeout", "physics_failure")
"""How an episode ends; exactly one per episode."""

PRIVILEGED_SQUARES = 2
"""Squares ahead a privileged critic is told of (`RacingTask.privileged_observation`)."""
PRIVILEGED_WINDOW = (-0.5, 6.0)
"""Where (m along the center line, ahead of the car's centre) a square must lie to be told of: from the one the
car is passing to those about a second ahead at the line's speed."""
PRIVILEGED_DIM = 2 + 5 * PRIVILEGED_SQUARES
"""Entries of a privileged observation."""


def episode_outcome(observation) -> str:
    """How the episode whose last observation this is ended (a crash on the finish line is a crash, as its
    reward says)."""
    if observation["physics_failure"][0]:
        return "physics_failure"
    if observation["crashed"][0]:
        return "crashed"
    return "completed" if observation["lap_complete"][0] else "timeout"


def reseed(rng: np.random.RandomState | np.random.Generator, seed_sequence: np.random.SeedSequence) -> None:
    """Resets a task's numpy RandomState or Generator in place (others hold it) from a SeedSequence: how training
    and evaluation seed episode n of seed S with SeedSequence([S, n]), whatever ran before it."""
    if isinstance(rng, np.random.Generator):
        rng.bit_generator.state = type(rng.bit_generator)(seed_sequence).state
    elif isinstance(rng, np.random.RandomState):
        rng.seed(seed_sequence.generate_state(4))
    else:
        raise ValueError(f"task randomness must be a numpy RandomState or Generator, got {type(rng).__name__}")


STARTS = ("line", "random")
"""Where an episode starts: at rest on the start line, or at rest at a uniformly random arc length of the center
line (a task also accepts a fixed (x, y, yaw) pose)."""


@dataclasses.dataclass(frozen=True)
class Course:
    """A track with its two reference lines: the center line and the minimum-curvature racing line."""

    track: Track
    centerline: Raceline
    mincurve: Raceline


@functools.lru_cache(maxsize=8)
def load_course(track: str, params: VehicleParams = VehicleParams()) -> Course:
    """Loads a track by name or map path and plans its lines (at the car's plan_grip), once per process."""
    loaded = load_track(track)
    limits = SpeedLimits.from_params(params, a_max=params.plan_grip * params.max_lateral_accel)
    return Course(loaded, centerline_plan(loaded, params, limits=limits), plan_raceline(loaded, params, limits=limits))


class RacingPhysics(control.Physics):
    """dm_control's view of a simulator: one physics step is one control step."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.on_step: Callable[[Simulator, SimState], None] | None = None
        """When set, sees every control step (a decision's steps are then taken one at a time, to the same end)."""
        self._references = (0.0, 0.0)
        self._replay = None  # the kinematic car's stand-in in the MuJoCo scene, made on the first render
        self._renderer = None  # ((camera, width, height), render.FrameRenderer)

    def set_control(self, control):
        """Sets the (speed, steering) references held until the next decision."""
        self._references = control

    def step(self, n_sub_steps=1):
        if self.on_step is None:
            self.sim.step(*self._references, n_steps=n_sub_steps)
            return
        for _ in range(n_sub_steps):
            state = self.sim.step(*self._references)
            self.on_step(self.sim, state)
            if state.crashed or state.physics_failure:
                break

    def time(self):
        return self.sim.state.time

    def timestep(self):
        return self.sim.config.control_dt

    def reset(self):
        self._references = (0.0, 0.0)

    def after_reset(self):
        pass

    @property
    def state(self) -> SimState:
        """The simulator's state."""
        return self.sim.state

    def scene(self):
        """(model, data) of the MuJoCo scene showing the car now: the MuJoCo car's own, or the kinematic car
        posed in it (render.PoseReplay) with the obstacles where the simulator placed them."""
        if hasattr(self.sim, "data"):
            return self.sim.model, self.sim.data
        import mujoco  # noqa: PLC0415

        from f1tenth_mj import render  # noqa: PLC0415  (its GL set-up is only for physics that render)

        if self._replay is None:
            self._replay = render.PoseReplay(self.sim.track, self.sim.params, self.sim.config)
        model, data = self._replay.model, self._replay.show(self.state, np.zeros((0, 3)))
        # The kinematic model keeps its obstacles in the same slots of its own copy of the track scene.
        placed = self.sim.batch.data
        data.mocap_pos[:], data.mocap_quat[:] = placed.mocap_pos, placed.mocap_quat
        mujoco.mj_kinematics(model, data)
        return model, data

    def render(self, height: int = 240, width: int = 320, camera_id: str = "chase") -> np.ndarray:
        """An (height, width, 3) uint8 image, as dm_control's Physics.render, from the car's "chase" camera, the
        track's "top" camera, or "both" side by side (width doubled)."""
        from f1tenth_mj import render  # noqa: PLC0415

        model, data = self.scene()
        key = (camera_id, width, height)
        if self._renderer is None or self._renderer[0] != key:
            self.free()
            self._renderer = key, render.FrameRenderer(model, camera_id, width, height)
        return self._renderer[1].frame(data)

    def free(self) -> None:
        """Frees the GL context of render (the next render makes a new one)."""
        if self._renderer is not None:
            self._renderer[1].close()
            self._renderer = None


class RacingTask(base.Task):
    """One lap from a pose at rest (`start`): crash -1, lap complete +1, otherwise the reward signal.

    start="line" starts on the start line; start="random" on the center line at a uniformly random arc length,
    heading along it (a lap is then one length of driving from there), with the obstacles clear of that start;
    an (x, y, yaw) start is that pose. The preset chooses the obstacle rule, the lap rule and the range noise;
    waypoints are the reference path of the "waypoints" obstacle rule.
    """

    def __init__(
        self,
        course: Course,
        reward_fn: Callable[[rewards.RewardStep], float],
        reference: str,
        planner: ModificationPlanner,
        obstacles: bool,
        time_limit: float,
        random=None,
        start="line",
        preset: Preset = Preset(DEFAULT_PRESET),
        waypoints: Waypoints | None = None,
    ):
        if reference not in REFERENCES:
            raise ValueError(f"unknown reference line {reference!r}; choose one of {REFERENCES}")
        fixed = not isinstance(start, str)
        if fixed and not (np.shape(start) == (3,) and np.all(np.isfinite(start))):
            raise ValueError(f"a start pose must be finite (x, y, yaw), got {start!r}")
        if not fixed and start not in STARTS:
            raise ValueError(f"unknown start {start!r}; choose one of {', '.join(STARTS)} or an (x, y, yaw) pose")
        if preset.obstacle_rule == "waypoints" and waypoints is None:
            raise ValueError('the "waypoints" obstacle rule needs the waypoints of the reference path')
        super().__init__(random=random)
        self.course = course
        self.reward_fn = reward_fn
        self.reference = getattr(course, reference).line
        self.planner = planner
        self.obstacles = obstacles
        self.time_limit = time_limit
        self.start = start
        self.start_pose = tuple(float(v) for v in start) if fixed else course.track.start_pose
        self.preset = preset
        self.waypoints = waypoints
        self.obstacle_positions = np.zeros((0, 3))
        self._squares_across = np.zeros((0, 4))
        self._noise = None
        self._follower_refs = (0.0, 0.0)
        self._steering_ref = 0.0
        self._s_before = 0.0
        self._xy_before = np.zeros(2)

    def draw_episode(self, physics: RacingPhysics) -> tuple[tuple[float, float, float], np.ndarray]:
        """The next episode's start pose and (K, 3) obstacles, drawn from the task's randomness."""
        config = physics.sim.config
        track = self.course.track
        start_s, start_pose = 0.0, self.start_pose
        if self.start == "random":
            start_s = float(self.random.uniform(0.0, track.length))
            x, y = track.centerline.point_at(start_s)
            start_pose = (float(x), float(y), float(track.centerline.heading_at(start_s)))
        elif not isinstance(self.start, str):
            start_s = float(track.centerline.project(start_pose[:2]).s)
        if not self.obstacles:
            return start_pose, np.zeros((0, 3))
        rng = np.random.default_rng(self.random.randint(0, 2**31 - 1))
        if self.preset.obstacle_rule == "waypoints":
            xy = self.waypoints.xy
            first = int(np.argmin(np.hypot(*(xy - start_pose[:2]).T)))
            return start_pose, sample_waypoint_obstacles(xy, rng, size=config.obstacle_size, first=first, grid=track.map)
        count = int(rng.integers(config.num_obstacles[0], config.num_obstacles[1] + 1))
        return start_pose, sample_obstacles(track, rng, count, size=config.obstacle_size, start_s=start_s,
                                            min_gap=self.preset.obstacle_min_gap)

    def initialize_episode(self, physics: RacingPhysics):
        self.start_pose, self.obstacle_positions = self.draw_episode(physics)
        if self.preset.range_noise > 0:
            # Its own generator, so that an episode's length does not shift the next episodes' draws.
            self._noise = np.random.default_rng(self.random.randint(0, 2**31 - 1))
        state = physics.sim.reset(pose=self.start_pose, obstacles=self.obstacle_positions)
        self._squares_across = self._across(self.obstacle_positions, physics.sim.config.obstacle_size)
        self._follower_refs = self.planner.follow(state)
        self._steering_ref = 0.0
        self._s_before = self._reference_s(state)
        self._xy_before = np.array(state.pose[:2], dtype=np.float64)

    def before_step(self, action, physics: RacingPhysics):
        self._s_before = self._reference_s(physics.state)
        self._xy_before = np.array(physics.state.pose[:2], dtype=np.float64)
        speed_ref, self._steering_ref = self.planner.references(self._follower_refs, action, physics.state)
        physics.set_control((speed_ref, self._steering_ref))

    def after_step(self, physics: RacingPhysics):
        if not physics.state.physics_failure:
            self._follower_refs = self.planner.follow(physics.state)

    def action_spec(self, physics):
        return specs.BoundedArray((1,), np.float32, -1.0, 1.0, name="steering_correction")

    def observation_spec(self, physics):
        num_beams = physics.sim.config.num_beams
        spec = OrderedDict((key, specs.Array((1,), np.float32, name=key)) for key in POLICY_KEYS[:-1])
        spec["ranges"] = specs.Array((num_beams,), np.float32, name="ranges")
        spec.update((key, specs.Array((1,), np.float32, name=key)) for key in STATUS_KEYS)
        return spec

    def get_observation(self, physics: RacingPhysics) -> OrderedDict:
        state = physics.state
        observation = self.planner.observe(state, self._follower_refs)
        if self._noise is not None:
            scale = self.preset.range_noise / physics.sim.config.max_range
            observation["ranges"] += self._noise.normal(0.0, scale, observation["ranges"].shape).astype(np.float32)
        lap_complete = self._lap_complete(state)
        status = dict(
            crashed=state.crashed,
            lap_complete=lap_complete,
            physics_failure=state.physics_failure,
            lap_time=self._lap_time(state) if lap_complete else 0.0,
            progress=state.progress / self.course.track.length,
        )
        for key in STATUS_KEYS:
            observation[key] = finite32([status[key]])
        return observation

    def privileged_observation(self, physics: RacingPhysics) -> np.ndarray:
        """What a privileged critic reads beside the policy vector, in training only (no policy is given it): the
        car's offset from the center line (m, left positive) and its heading off the line (rad), then for each of
        the PRIVILEGED_SQUARES nearest squares within PRIVILEGED_WINDOW ahead along the center line, nearest
        first, (metres ahead / max_range, its offset less the car's (m), the free width on its left and on its
        right (m), 1); zeros for a square not there. float32 (PRIVILEGED_DIM,)."""
        state, track = physics.state, self.course.track
        car = track.centerline.project(state.pose[:2])
        out = np.zeros(PRIVILEGED_DIM, np.float32)
        out[:2] = car.offset, np.angle(np.exp(1j * (state.pose[2] - car.heading)))
        if len(self._squares_across):
            s, offset, gaps = self._squares_across[:, 0], self._squares_across[:, 1], self._squares_across[:, 2:]
            ahead = arc_step(float(car.s), s, track.length)
            told = np.flatnonzero((ahead >= PRIVILEGED_WINDOW[0]) & (ahead <= PRIVILEGED_WINDOW[1]))
            told = told[np.argsort(ahead[told])][:PRIVILEGED_SQUARES]
            rows = np.column_stack([ahead[told] / physics.sim.config.max_range, offset[told] - car.offset,
                                    gaps[told], np.ones(len(told))])
            out[2 : 2 + rows.size] = rows.ravel()
        return out

    def _across(self, squares: np.ndarray, size: float) -> np.ndarray:
        """(K, 4) of squares (K, 3): each one's arc length and offset on the center line, and the free width
        beside it on its left and on its right (m)."""
        if len(squares) == 0:
            return np.zeros((0, 4))
        track = self.course.track
        at = track.centerline.project(np.asarray(squares, np.float64)[:, :2])
        w_left, w_right = track.width_at(at.s)
        return np.column_stack([at.s, at.offset, w_left - (at.offset + size / 2), w_right + (at.offset - size / 2)])

    def get_reward(self, physics: RacingPhysics) -> float:
        state = physics.state
        if state.crashed or state.physics_failure:
            return self.preset.crash_reward
        if self._lap_complete(state):
            return rewards.LAP_REWARD
        return float(self.reward_fn(self._reward_step(state)))

    def get_termination(self, physics: RacingPhysics):
        state = physics.state
        if state.crashed or state.physics_failure or self._lap_complete(state):
            return 0.0
        if state.time >= self.time_limit - 1e-9:
            return 1.0  # a truncation: the value of the state still counts
        return None

    def _lap_complete(self, state: SimState) -> bool:
        if self.preset.lap_rule == "near_start":
            # The authors check at every control step; the chord of this step's travel stands in for its steps.
            start, end = self._xy_before, np.asarray(state.pose[:2], dtype=np.float64)
            chord, to_start = end - start, np.asarray(self.start_pose[:2]) - start
            t = np.clip(to_start @ chord / max(chord @ chord, 1e-12), 0.0, 1.0)
            near = np.hypot(*(to_start - t * chord))
            return bool(state.time > self.preset.lap_min_time + 1e-9 and near < self.preset.lap_radius)
        return state.laps >= 1

    def _lap_time(self, state: SimState) -> float:
        return state.time if self.preset.lap_rule == "near_start" else state.lap_times[-1]

    def _reference_s(self, state: SimState) -> float:
        return float(self.reference.project(state.pose[:2]).s)

    def _reward_step(self, state: SimState) -> rewards.RewardStep:
        projection = self.reference.project(state.pose[:2])
        w_left, w_right = self.course.track.width_at(state.s)
        params = self.planner.params
        return rewards.RewardStep(
            s_before=self._s_before,
            s_after=float(projection.s),
            line_length=self.reference.length,
            cross_track=float(projection.offset),
            heading_error=float(np.angle(np.exp(1j * (state.pose[2] - projection.heading)))),
            speed=state.speed,
            track_width=float(w_left + w_right),
            steering_ref=self._steering_ref,
            max_speed=params.max_speed,
            max_steering=params.max_steering,
        )


def make_planner(
    course: Course,
    preset: Preset,
    params: VehicleParams,
    config: SimConfig,
    lookahead: float | None = None,
    speed_rule: str | None = None,
    waypoints: Waypoints | None = None,
) -> ModificationPlanner:
    """The modification planner of a preset on a course: its path follower and speed rule (None: the preset's)."""
    lookahead = preset.lookahead if lookahead is None else lookahead
    if preset.follower == "waypoints":
        waypoints = waypoints or Waypoints.from_raceline(course.mincurve, preset.waypoint_spacing)
        follower = WaypointFollower(waypoints, params.wheelbase, lookahead=lookahead, speed_scale=preset.speed_scale,
                                    grip=params.plan_grip * params.friction, max_steering=params.max_steering)
    else:
        follower = PurePursuit(course.mincurve, params.wheelbase, lookahead=lookahead, speed_scale=preset.speed_scale,
                               max_steering=params.max_steering, lookahead_time=preset.lookahead_time)
    return ModificationPlanner(follower, params, config, speed_rule=speed_rule or preset.speed_rule,
                               v_max_planner=preset.v_max_planner, f_s=preset.f_s, range_proximity=preset.range_proximity)


def make_environment(
    reward_fn: Callable[[rewards.RewardStep], float],
    reference: str,
    track: str = "oval_small",
    simulator: str = "mujoco",
    obstacles: bool = True,
    seed=None,
    time_limit: float | None = None,
    num_beams: int | None = None,
    params: VehicleParams | None = None,
    config: SimConfig | None = None,
    lookahead: float | None = None,
    speed_rule: str | None = None,
    start=None,
    preset: str | Preset = DEFAULT_PRESET,
    waypoints: Waypoints | None = None,
    crash_margin: float | None = None,
) -> control.Environment:
    """A dm_env environment of one reward signal on one track and simulator, under a preset (presets.PRESETS).

    Every other keyword left None takes the preset's value: num_beams (replaces the preset's SimConfig beams),
    params, config, lookahead, speed_rule (planners.modification.SPEED_RULES), start (STARTS or an (x, y, yaw)
    pose), time_limit, crash_margin (SimConfig.crash_margin). waypoints: the reference path of the "waypoints"
    follower and obstacle rule (default the racing line resampled every preset.waypoint_spacing).
    """
    preset = get_preset(preset) if isinstance(preset, str) else preset
    params = params or preset.vehicle
    config = config or preset.sim
    if num_beams is not None:
        config = dataclasses.replace(config, num_beams=num_beams)
    if crash_margin is not None:
        config = dataclasses.replace(config, crash_margin=crash_margin)
    lookahead = preset.lookahead if lookahead is None else lookahead
    course = load_course(str(track), params)
    if obstacles and preset.obstacle_rule != "waypoints":
        check_capacity(course.track, config.num_obstacles[1], size=config.obstacle_size, min_gap=preset.obstacle_min_gap)
    sim = make_simulator(simulator, course.track, params, config)
    if preset.follower == "waypoints" or preset.obstacle_rule == "waypoints":
        waypoints = waypoints or Waypoints.from_raceline(course.mincurve, preset.waypoint_spacing)
    planner = make_planner(course, preset, params, config, lookahead, speed_rule, waypoints)
    time_limit = time_limit if time_limit is not None else preset.time_limit
    if time_limit is None:
        time_limit = 3.0 * course.mincurve.lap_time + 5.0
    if not time_limit > 0:
        raise ValueError(f"time_limit must be positive, got {time_limit!r}")
    random = np.random.RandomState(seed) if seed is not None else None
    task = RacingTask(course, reward_fn, reference, planner, obstacles, time_limit, random=random,
                      start=preset.start if start is None else start, preset=preset, waypoints=waypoints)
    return control.Environment(RacingPhysics(sim), task, n_sub_steps=config.planner_every)
