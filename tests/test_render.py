"""Offscreen rendering: a short episode gives a valid H.264 MP4 whose frames show something and change, with its
time, speed and outcome written in; the top view's drivable area is a visual only."""

from types import SimpleNamespace

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest

from f1tenth_mj import render, scene
from f1tenth_mj.evaluation import benchmark
from f1tenth_mj.sim import make_simulator
from f1tenth_mj.track import load_track

FPS = 10


@pytest.mark.parametrize("simulator, camera", [("kinematic", "both"), ("mujoco", "chase")])
def test_short_episode_renders_to_a_valid_video(tmp_path, simulator, camera):
    # Seed 1: episode 0's squares leave pure pursuit's first 1.5 s clear.
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", "oval_small", simulator, True, 1, time_limit=1.5))
    path = tmp_path / "lap.mp4"
    frames, outcome = render.render_episode(evaluator, path, camera=camera, width=96, height=64, fps=FPS,
                                            rays=True, raceline=True)
    assert outcome == "timeout"
    assert frames == pytest.approx(1.5 * FPS + FPS, abs=1)  # the episode, then its last state held for a second

    video = iio.imread(path, plugin="FFMPEG")
    width = 2 * 96 if camera == "both" else 96
    assert video.shape == (frames, 64, width, 3)
    assert all(frame.std() > 5 for frame in video)  # not blank
    assert np.abs(video[-1].astype(float) - video[0]).mean() > 2  # the car moved
    assert np.abs(video[-1].astype(float) - video[-2]).mean() < 1  # the held last frame


def test_overlay_writes_time_speed_and_outcome_in_the_corner_only():
    frame = np.full((120, 160, 3), 90, np.uint8)
    state = SimpleNamespace(speed=3.25, time=4.5)  # of a SimState, the overlay reads these
    assert render.state_lines(state) == ["t   4.50 s", "v  3.25 m/s"]
    assert render.state_lines(state, "physics_failure")[-1] == "physics failure"
    driving = render.overlay(frame, render.state_lines(state))
    crashed = render.overlay(frame, render.state_lines(state, "crashed"))
    changed = np.any(driving != frame, axis=2)
    assert changed[:30, :60].mean() > 0.2  # the dark box and its white text
    assert not changed[60:].any() and not changed[:, 100:].any()  # nothing of the scene beyond the corner
    assert np.any(crashed != driving)  # the outcome line is written
    assert driving.max() > 200 and frame.max() == 90  # white text; the input frame is left as it was


def test_drivable_area_is_drawn_and_never_touched():
    track = load_track("oval_small")
    sim = make_simulator("mujoco", track)
    model = sim.model
    geom = model.geom("drivable_visual")
    assert geom.group[0] == 2 and geom.contype[0] == 0 and geom.conaffinity[0] == 0
    sim.reset()
    for _ in range(50):  # over a second of driving on it: no contact with the slab
        sim.step(3.0, 0.0)
        contacts = sim.data.contact.geom[:sim.data.ncon]
        assert not np.any(contacts == geom.id)
    # The slab lies between the width bounds: a top view shows it lighter than the floor beside the track.
    spec = scene.track_spec(track)
    bare = scene.track_spec(track)
    bare.delete(bare.geom("drivable_visual"))
    shades = []
    for built in (spec, bare):
        compiled = built.compile()
        data = mujoco.MjData(compiled)
        mujoco.mj_forward(compiled, data)
        renderer = render.FrameRenderer(compiled, "top", 96, 64)
        shades.append(renderer.frame(data).astype(float))
        renderer.close()
    assert shades[0].mean() > shades[1].mean() + 3


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        render.video_writer(tmp_path / "x.mp4", 0)
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", "oval_small", "kinematic", False, 0))
    with pytest.raises(ValueError, match="camera"):
        render.render_episode(evaluator, tmp_path / "x.mp4", camera="side")
    with pytest.raises(ValueError, match="even"):
        render.render_episode(evaluator, tmp_path / "x.mp4", width=101)
