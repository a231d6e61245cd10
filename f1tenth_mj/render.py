"""Offscreen videos of one episode through MuJoCo's renderer: chase and top-down cameras, rays, racing line.

A MuJoCo episode is drawn from the simulator's own model and data; a kinematic episode is replayed in the
same scene by placing the car's free joint at each pose. Each frame carries the time and speed in its corner, the
last one (held for a second) the outcome too. Frames go to an H.264 MP4 through imageio-ffmpeg.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys


def _egl_starts() -> bool:
    """Whether a headless EGL context can be made here (asked in a child process: a failed EGL start
    leaves PyOpenGL bound to EGL, and OSMesa could no longer be used in this one)."""
    probe = "from mujoco.egl import GLContext; GLContext(16, 16).free()"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120).returncode == 0


# MuJoCo picks its OpenGL back end from MUJOCO_GL when first imported: headless EGL (Mesa on CPU
# machines) unless the user chose one, OSMesa where EGL cannot start.
if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl" if _egl_starts() else "osmesa"

from pathlib import Path  # noqa: E402

import imageio  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from f1tenth_mj import scene  # noqa: E402
from f1tenth_mj.sim import car_model  # noqa: E402
from f1tenth_mj.sim.base import SimConfig, SimState  # noqa: E402
from f1tenth_mj.sim.rays import RAY_HEIGHT  # noqa: E402

CAMERAS = ("chase", "top", "both")
"""Views of a video: the car's chase camera, the scene's top-down camera, or both side by side."""

# Beams that hit a wall or an obstacle red, beams that see nothing within range green.
_RAY_RGBA = (0.1, 0.9, 0.2, 1.0)
_RAY_HIT_RGBA = (1.0, 0.2, 0.1, 1.0)
_LINE_RGBA = (0.2, 0.6, 1.0, 1.0)
_LINE_HEIGHT = 0.01
_LINE_SPACING = 0.25
_LINE_SEGMENTS = 600
"""Vertex spacing (m) and most segments of the drawn racing line: one geom per segment keeps it cheap to draw."""
_ZERO3 = np.zeros(3)
_IDENTITY = np.eye(3).ravel()


def make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """An offscreen renderer on the MUJOCO_GL back end (egl or osmesa), even if mujoco was imported first."""
    backend = os.environ["MUJOCO_GL"].lower()
    if backend in ("egl", "osmesa"):
        from mujoco.rendering.classic import gl_context  # noqa: PLC0415

        # mujoco.Renderer makes its context from this attribute, chosen when mujoco was imported.
        gl_context.GLContext = importlib.import_module(f"mujoco.{backend}").GLContext
    return mujoco.Renderer(model, height=height, width=width)


def camera_id(model: mujoco.MjModel, name: str) -> int:
    """The camera of that name, or of that name under an attachment prefix (the car's `chase`)."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) or "" for i in range(model.ncam)]
    if name in names:
        return names.index(name)
    for i, full in enumerate(names):
        if full.endswith(name) and not full[-len(name) - 1].isalnum():
            return i
    raise ValueError(f"no camera {name!r} in the model; cameras: {', '.join(names)}")


def add_line(scene_: mujoco.MjvScene, start, end, rgba, width: float = 2.0) -> None:
    """Appends a line segment to a scene, ignored once the scene is full."""
    if scene_.ngeom >= scene_.maxgeom:
        return
    geom = scene_.geoms[scene_.ngeom]
    mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, _ZERO3, _ZERO3, _IDENTITY, np.asarray(rgba, np.float32))
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, np.asarray(start, float), np.asarray(end, float))
    scene_.ngeom += 1


def ray_segments(state: SimState, config: SimConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start (3,), ends (B, 3) and hit flags (B,) of the range-finder beams at this state."""
    x, y, yaw = state.pose
    angles = yaw + config.beam_angles
    ranges = np.nan_to_num(np.asarray(state.ranges, float), nan=config.max_range)
    ends = np.stack([x + ranges * np.cos(angles), y + ranges * np.sin(angles), np.full_like(ranges, RAY_HEIGHT)], 1)
    return np.array([x, y, RAY_HEIGHT]), ends, ranges < config.max_range - 1e-6


class FrameRenderer:
    """Draws frames of a model's data from one or two cameras, with optional rays and racing line."""

    def __init__(self, model, camera: str = "chase", width: int = 640, height: int = 480,
                 raceline_xy=None, config: SimConfig | None = None):
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
        if width < 16 or height < 16 or width % 2 or height % 2:
            raise ValueError(f"width and height must be even and >= 16 (H.264), got {width}x{height}")
        names = ("chase", "top") if camera == "both" else (camera,)
        self.cameras = [camera_id(model, name) for name in names]
        self.renderer = make_renderer(model, width, height)
        # The visual wall mesh, the car's visuals and the obstacles (group 4, hidden by MuJoCo's default): the
        # collision boxes would draw every wall twice.
        self.option = mujoco.MjvOption()
        self.option.geomgroup[1] = self.option.geomgroup[3] = 0
        self.option.geomgroup[4] = 1
        self.config = config
        self.line = None
        if raceline_xy is not None:
            xy = np.asarray(raceline_xy, float)
            length = np.linalg.norm(xy - np.roll(xy, 1, axis=0), axis=1).sum()
            count = int(np.clip(length / _LINE_SPACING, 3, min(_LINE_SEGMENTS, len(xy))))
            xy = xy[np.linspace(0, len(xy), count, endpoint=False).astype(int)]
            points = np.column_stack([xy, np.full(len(xy), _LINE_HEIGHT)])
            self.line = list(zip(points, np.roll(points, -1, axis=0)))

    def frame(self, data: mujoco.MjData, state: SimState | None = None) -> np.ndarray:
        """One (H, W or 2W, 3) uint8 image; rays drawn when a state and a config are given."""
        images = []
        for camera in self.cameras:
            self.renderer.update_scene(data, camera=camera, scene_option=self.option)
            self._decorate(self.renderer.scene, state)
            images.append(self.renderer.render())
        return np.concatenate(images, axis=1)

    def _decorate(self, scene_: mujoco.MjvScene, state: SimState | None) -> None:
        if self.line is not None:
            for a, b in self.line:
                add_line(scene_, a, b, _LINE_RGBA, width=3.0)
        if state is not None and self.config is not None:
            start, ends, hits = ray_segments(state, self.config)
            for end, hit in zip(ends, hits):
                add_line(scene_, start, end, _RAY_HIT_RGBA if hit else _RAY_RGBA)

    def close(self) -> None:
        """Frees the GL context."""
        self.renderer.close()


class PoseReplay:
    """The track scene with the MuJoCo car, posed from kinematic states: a kinematic episode's stand-in."""

    def __init__(self, track, params, config: SimConfig, prefix: str = "car/"):
        spec = scene.track_spec(track, num_obstacle_slots=config.num_obstacles[1], obstacle_size=config.obstacle_size)
        car_model.attach_car(spec, params, prefix=prefix)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.params = params
        self._chassis = self.model.joint(f"{prefix}chassis").qposadr[0]
        self._steer = [self.model.joint(f"{prefix}{wheel}_steer").qposadr[0] for wheel in car_model.FRONT_WHEELS]

    def show(self, state: SimState, obstacles) -> mujoco.MjData:
        """Poses the car (chassis at its ride height, front wheels at their Ackermann angles) and the obstacles."""
        x, y, yaw = state.pose
        chassis = (x, y, self.params.cg_height, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        self.data.qpos[self._chassis:self._chassis + 7] = chassis
        self.data.qpos[self._steer] = car_model.ackermann_angles(state.steering, self.params)
        scene.set_obstacles(self.model, self.data, obstacles)
        # Positions and cameras only: nothing of the dynamics is needed to draw a pose.
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.data


def overlay(image: np.ndarray, lines: list[str]) -> np.ndarray:
    """The (H, W, 3) uint8 image with text lines on a dark box in its top-left corner, sized to the image."""
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture, "RGBA")
    font = ImageFont.load_default(size=max(8, image.shape[0] // 24))
    text = "\n".join(lines)
    margin = max(2, image.shape[0] // 120)
    left, top, right, bottom = draw.multiline_textbbox((2 * margin, 2 * margin), text, font=font)
    draw.rectangle((left - margin, top - margin, right + margin, bottom + margin), fill=(0, 0, 0, 150))
    draw.multiline_text((2 * margin, 2 * margin), text, font=font, fill=(255, 255, 255, 255))
    return np.asarray(picture)


def state_lines(state: SimState, outcome: str | None = None) -> list[str]:
    """What a frame's overlay says: time and speed, and the outcome once the episode has ended."""
    lines = [f"t {state.time:6.2f} s", f"v {state.speed:5.2f} m/s"]
    return lines + [outcome.replace("_", " ")] if outcome else lines


def video_writer(path, fps: int):
    """An imageio writer that encodes (H, W, 3) uint8 frames as an H.264 MP4 (close it, or use it in a with)."""
    if fps < 1:
        raise ValueError(f"fps must be >= 1, got {fps!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # veryfast: several times quicker than x264's default preset, at a size that hardly matters here.
    return imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p",
                              macro_block_size=2, ffmpeg_log_level="error", output_params=["-preset", "veryfast"])


def render_episode(evaluator, path, episode: int = 0, camera: str = "chase", width: int = 640, height: int = 480,
                   fps: int = 30, rays: bool = False, raceline: bool = False) -> tuple[int, str]:
    """Renders one episode of an evaluation (`benchmark.Evaluator`) to an MP4, its final state held for a second
    with the outcome; returns the frame count and outcome."""
    sim, config = evaluator.sim, evaluator.config
    obstacles = evaluator.obstacles(episode)
    replay = None if hasattr(sim, "data") else PoseReplay(evaluator.course.track, evaluator.params, config)
    model = sim.model if replay is None else replay.model
    line = evaluator.course.mincurve.line.xy if raceline else None
    renderer = FrameRenderer(model, camera, width, height, line, config if rays else None)
    frames, last = 0, None

    def image(sim_, state, outcome=None):
        data = sim_.data if replay is None else replay.show(state, obstacles)
        return overlay(renderer.frame(data, state), state_lines(state, outcome))

    with video_writer(path, fps) as writer:

        def capture(sim_, state):
            nonlocal frames, last
            last = sim_, state
            # Frames fall on the first control step at or after each frame time.
            if state.time + 1e-9 < frames / fps:
                return
            writer.append_data(image(sim_, state))
            frames += 1

        try:
            outcome = evaluator.episode(episode, on_step=capture).outcome
            if last is not None:
                final = image(*last, outcome)
                for _ in range(fps):
                    writer.append_data(final)
                frames += fps
        finally:
            renderer.close()
    return frames, outcome
