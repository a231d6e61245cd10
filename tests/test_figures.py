"""Figures read as figures for a paper: legends of what is drawn, colour bars as tall as the plot, one speed range
across a comparison, the legend off the track, agents with no lap kept in the comparison."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from f1tenth_mj.evaluation import plots  # noqa: E402
from f1tenth_mj.evaluation.benchmark import Trajectory  # noqa: E402
from f1tenth_mj.plan.raceline import Raceline  # noqa: E402
from f1tenth_mj.plots import plot_raceline  # noqa: E402
from f1tenth_mj.rl.logs import EPISODE_FIELDS, plot_training_curve  # noqa: E402
from f1tenth_mj.track import load_track  # noqa: E402


@pytest.fixture(scope="module")
def track():
    return load_track("oval_small")


def _summary(task, completion, laptime):
    return dict(task=task, completion_rate=completion, mean_laptime_s=laptime,
                std_laptime_s=None if laptime is None else 0.2)


def _legend(ax):
    return [text.get_text() for text in ax.get_legend().get_texts()]


def _box(artist):
    return artist.get_window_extent()


def test_comparison_keeps_an_agent_that_completed_no_lap_at_zero():
    summaries = [_summary("follow_the_gap", 1.0, 11.1), _summary("pure_pursuit", 0.0, None)]
    points = plots.comparison_points(summaries)
    assert [(name, completion) for name, _, _, completion in points] == [("Follow The Gap", 100.0),
                                                                       ("Reference Path Follower", 0.0)]
    ax = plots.plot_comparison(summaries)
    drawn = [line.get_xydata() for line in ax.get_lines() if len(line.get_xydata()) == 1]
    assert any(xy[0, 1] == 0.0 and xy[0, 0] > 11.1 for xy in drawn)  # beyond the slowest lap, at 0 %
    assert _legend(ax) == ["Follow The Gap", "Reference Path Follower (no lap)"]
    plots.plt.close(ax.figure)


def test_comparison_tells_apart_agents_of_one_reward_signal_by_name():
    summaries = [_summary("cth_mincurve", 0.9, 8.2), _summary("cth_mincurve", 0.92, 8.3),
                 _summary("pure_pursuit", 0.1, 7.6)]
    labels = [name for name, *_ in plots.comparison_points(summaries, ["seed_0:100000", "seed_1:100000", "pp"])]
    assert labels == ["CTH (min. curve line) (seed_0:100000)", "CTH (min. curve line) (seed_1:100000)",
                      "Reference Path Follower"]
    ax = plots.plot_comparison(summaries, names=["seed_0:100000", "seed_1:100000", "pp"])
    assert _legend(ax) == labels
    # Seeds a tenth of a second apart stay told apart: each point has its own marker or colour, and the legend
    # lies off the axes, over no point.
    points = [container.lines[0] for container in ax.containers]
    assert len({(point.get_marker(), point.get_color()) for point in points}) == len(labels)
    ax.figure.draw_without_rendering()
    assert _box(ax.get_legend()).y1 < _box(ax).y0
    plots.plt.close(ax.figure)
    with pytest.raises(ValueError, match="2 names for 3 agents"):
        plots.comparison_points(summaries, ["a", "b"])


def test_raceline_figure_legend_title_and_colour_bar(track):
    line = track.centerline
    raceline = Raceline(line, np.linspace(3.0, 6.0, len(line)), np.zeros(len(line)))
    ax = plot_raceline(track, raceline)
    assert _legend(ax) == ["center line", "width bounds", "start", "racing line (colour: planned speed)"]
    assert f"{raceline.line.length:.1f} m" in ax.get_title() and f"{raceline.lap_time:.2f} s" in ax.get_title()
    ax.figure.draw_without_rendering()
    (bar,) = ax.child_axes
    assert _box(bar).height == pytest.approx(_box(ax).height, abs=1.0)  # as tall as the track, not the figure
    assert _box(ax.get_legend()).y1 < _box(ax).y0  # the legend under the track


def test_trajectories_share_a_speed_range_and_follow_the_gap_has_no_reference(track):
    poses = np.column_stack([track.centerline.xy[:40], np.zeros(40)])
    slow = Trajectory(poses, np.linspace(0.0, 2.0, 40), np.zeros((0, 3)), "timeout")
    fast = Trajectory(poses, np.linspace(0.0, 6.0, 40), np.array([[1.0, 2.0, 0.0]]), "crashed")
    speeds = plots.shared_speed_range([slow, fast])
    assert speeds == (0.0, 6.0)
    limits = []
    for trajectory, reference in ((slow, None), (fast, track.centerline)):
        ax = plots.plot_trajectory(track, trajectory, reference, speed_range=speeds)
        limits.append(ax.collections[-1].get_clim())
        legend = _legend(ax)
        assert ("reference" in legend) == (reference is not None)
        assert ("obstacle" in legend) == (len(trajectory.obstacles) > 0)
        ax.figure.draw_without_rendering()
        assert _box(ax.get_legend()).y1 < _box(ax).y0
        plots.plt.close(ax.figure)
    assert limits == [speeds, speeds]


def test_training_curve_offers_steps_on_the_x_axis(tmp_path):
    csv = tmp_path / "episodes.csv"
    rows = [",".join(EPISODE_FIELDS)] + [f"{i},{100 * (i + 1)},{i / 3},100,nan,0,1,0,0" for i in range(5)]
    csv.write_text("\n".join(rows) + "\n")
    for x in ("episode", "step"):
        plot_training_curve(csv, tmp_path / f"{x}.png", window=2, x=x)
        assert (tmp_path / f"{x}.png").stat().st_size > 0
    with pytest.raises(ValueError, match="'time'"):
        plot_training_curve(csv, tmp_path / "time.png", x="time")
