"""Crash sites of finished evaluations: crashes binned along the lap, the laps every agent fails and their squares."""

import json
import runpy

import numpy as np
import pytest
from conftest import REPO

from f1tenth_mj.evaluation.benchmark import Episode, Evaluator, Setup
from f1tenth_mj.evaluation.crash_sites import crash_sites
from f1tenth_mj.evaluation.results import ResultsFolder

TRACK = "oval_small"


def _folder(path, ends, seed=0, obstacles=True):
    """A finished evaluation of pure pursuit whose lap n ends as ends[n]: an outcome and the progress it reached."""
    request = {"agents": ["pure_pursuit"], "track": TRACK, "simulator": "kinematic", "obstacles": obstacles,
               "seed": seed, "time_limit": None, "preset": None, "laps": len(ends)}
    folder = ResultsFolder(path, request)
    folder.open()
    episodes = [Episode("pure_pursuit", n, outcome, 10.0 if outcome == "completed" else float("nan"), 10.0, progress,
                        3, 0.0, 0.0) for n, (outcome, progress) in enumerate(ends)]  # fmt: skip
    for episode in episodes:
        folder.append(episode)
    folder.finish(episodes, {})
    return path


def test_crashes_are_binned_along_the_lap_and_only_laps_every_agent_fails_are_listed(tmp_path):
    a = _folder(tmp_path / "a", [("crashed", 0.12), ("crashed", 0.81), ("completed", 1.0), ("crashed", 0.83)])
    b = _folder(tmp_path / "b", [("completed", 1.0), ("crashed", 0.82), ("crashed", 0.4), ("timeout", 0.84)])
    result = crash_sites([a, b], bins=10)
    assert (result["agents"], result["laps"], result["crashes"]) == (2, 4, 6)
    assert [row["crashes"] for row in result["bins"]] == [0, 1, 0, 0, 1, 0, 0, 0, 4, 0]
    assert result["bins"][8] == {"from": 0.8, "to": 0.9, "crashes": 4, "share": round(4 / 6, 4)}
    assert [lap["episode"] for lap in result["failed_by_all"]] == [1, 3]
    assert result["failed_by_all"][1]["outcomes"] == ["crashed", "timeout"]


def test_a_failed_laps_square_is_one_of_its_squares_with_the_tracks_width_either_side_of_it(tmp_path):
    out = tmp_path / "pp"
    runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["main"](
        ["pure_pursuit", "--track", TRACK, "--simulator", "kinematic", "--obstacles", "--laps", "6", "--workers", "1",
         "--out", str(out), "--no-progress"])  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    result = crash_sites([out])
    assert len(result["failed_by_all"]) == summary["laps"] - summary["completed"] > 0
    evaluator = Evaluator(Setup("pure_pursuit", TRACK, "kinematic", True, 0))
    track, size = evaluator.course.track, evaluator.config.obstacle_size
    start = track.centerline.project(np.asarray(evaluator.env.task.start_pose[:2])).s
    for lap in result["failed_by_all"]:
        square = lap["square"]
        squares = np.asarray(evaluator.obstacles(lap["episode"])).reshape(-1, 3)
        off = np.abs((track.centerline.project(squares[:, :2]).s - start) % track.length / track.length - square["progress"])
        assert off.min() < 1e-3
        centre = track.centerline.project(squares[np.argmin(off), :2])
        width = sum(float(w) for w in track.width_at(float(centre.s)))
        assert square["gap_taken"] + square["gap_other"] + size == pytest.approx(width, abs=2e-3)
        # Pure pursuit drives its line into the square: its crash lies no farther from it than the car's reach.
        assert abs(square["progress"] - lap["progress"]) * track.length < size + evaluator.params.length


def test_evaluations_of_other_laps_without_squares_or_a_bad_bin_count_are_refused_by_name(tmp_path):
    a = _folder(tmp_path / "a", [("crashed", 0.5)])
    with pytest.raises(ValueError, match="seed 0 against 1"):
        crash_sites([a, _folder(tmp_path / "b", [("crashed", 0.5)], seed=1)])
    with pytest.raises(ValueError, match="raced without obstacles"):
        crash_sites([_folder(tmp_path / "c", [("crashed", 0.5)], obstacles=False)])
    with pytest.raises(ValueError, match="bins must be at least 1, got 0"):
        crash_sites([a], bins=0)
