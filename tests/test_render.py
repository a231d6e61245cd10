"""Offscreen rendering: a short episode gives a valid H.264 MP4 whose frames show something and change."""

import imageio.v3 as iio
import numpy as np
import pytest

from f1tenth_mj import render
from f1tenth_mj.evaluation import benchmark

FPS = 10


@pytest.mark.parametrize("simulator, camera", [("kinematic", "both"), ("mujoco", "chase")])
def test_short_episode_renders_to_a_valid_video(tmp_path, simulator, camera):
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", "oval_small", simulator, True, 0, time_limit=1.5))
    path = tmp_path / "lap.mp4"
    frames, outcome = render.render_episode(evaluator, path, camera=camera, width=96, height=64, fps=FPS,
                                            rays=True, raceline=True)
    assert outcome == "timeout"
    assert frames == pytest.approx(1.5 * FPS, abs=1)

    video = iio.imread(path, plugin="FFMPEG")
    width = 2 * 96 if camera == "both" else 96
    assert video.shape == (frames, 64, width, 3)
    assert all(frame.std() > 5 for frame in video)  # not blank
    assert np.abs(video[-1].astype(float) - video[0]).mean() > 2  # the car moved


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        render.video_writer(tmp_path / "x.mp4", 0)
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", "oval_small", "kinematic", False, 0))
    with pytest.raises(ValueError, match="camera"):
        render.render_episode(evaluator, tmp_path / "x.mp4", camera="side")
    with pytest.raises(ValueError, match="even"):
        render.render_episode(evaluator, tmp_path / "x.mp4", width=101)
