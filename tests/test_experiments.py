"""The reproduction protocol: runs end to end in small, writes its tables, and resumes without redoing work."""

import json

import pytest

from f1tenth_mj.experiments import Protocol, best_task, fastest_task, reproduce, runs
from f1tenth_mj.readme import replace_block


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    protocol = Protocol(track="oval_small", tasks=("cth_mincurve",), seeds=(0,), simulators=("kinematic",),
                        steps=100, warmup_steps=50, laps_no_obstacles=1, laps_obstacles=3, workers=1)
    out = tmp_path_factory.mktemp("protocol")
    return protocol, out, reproduce(protocol, out, log=lambda _: None)


def test_protocol_writes_both_tables_with_every_agent(tiny):
    protocol, out, summary = tiny
    assert set(summary["tables"]) == {"kinematic_benchmark1", "kinematic_benchmark2"}
    names = [row["Vehicle/Reward Name"] for row in summary["tables"]["kinematic_benchmark2"]]
    assert names == ["Follow The Gap", "CTH (min. curve line)"]
    for name in summary["tables"]:
        assert (out / f"{name}.md").is_file() and (out / f"{name}.csv").is_file()
    assert "What the numbers say" in (out / "README.md").read_text()
    assert json.loads((out / "summary.json").read_text())["track"] == "oval_small"


def test_every_episode_is_kept(tiny):
    protocol, out, _ = tiny
    for run in runs(protocol, out):
        episodes = json.loads((out / "eval" / "kinematic" / "benchmark2" / run.task / "seed0" / "episodes.json").read_text())
        assert len(episodes) == protocol.laps_obstacles
        assert {e["outcome"] for e in episodes} <= {"completed", "crashed", "timeout", "physics_failure"}


def test_rerun_skips_finished_work(tiny):
    protocol, out, summary = tiny
    evaluations = {p: p.stat().st_mtime_ns for p in (out / "eval").rglob("episodes.json")}
    steps = json.loads((out / "runs" / "kinematic" / "cth_mincurve" / "seed0" / "config.json").read_text())
    again = reproduce(protocol, out, log=lambda _: None)
    assert again["tables"] == summary["tables"]
    assert {p: p.stat().st_mtime_ns for p in (out / "eval").rglob("episodes.json")} == evaluations
    assert json.loads((out / "runs" / "kinematic" / "cth_mincurve" / "seed0" / "config.json").read_text()) == steps


def test_fastest_task_needs_half_the_laps():
    rows = [
        {"Vehicle/Reward Name": "CTH (min. curve line)", "Avg. time (s)": 8.0, "% Complete": 40.0},
        {"Vehicle/Reward Name": "No Racing Reward", "Avg. time (s)": 11.0, "% Complete": 90.0},
    ]
    assert fastest_task(rows, ("cth_mincurve", "no_racing")) == "no_racing"
    assert fastest_task(rows[:1], ("cth_mincurve",)) is None


def test_unknown_task_is_refused():
    with pytest.raises(ValueError, match="unknown tasks"):
        Protocol(track="oval_small", tasks=("fastest",))


def test_readme_block_is_replaced_and_a_missing_block_is_an_error(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- results:begin -->\nold\n<!-- results:end -->\nbottom\n")
    replace_block(readme, "results", "new table")
    assert readme.read_text() == "top\n<!-- results:begin -->\nnew table\n<!-- results:end -->\nbottom\n"
    with pytest.raises(ValueError, match="no '<!-- bench:begin -->'"):
        replace_block(readme, "bench", "x")


def test_best_task_completes_the_most_laps():
    rows = [
        {"Vehicle/Reward Name": "CTH (min. curve line)", "Avg. time (s)": 8.0, "% Complete": 16.0},
        {"Vehicle/Reward Name": "No Racing Reward", "Avg. time (s)": 11.0, "% Complete": 10.0},
        {"Vehicle/Reward Name": "Minimum steering", "Avg. time (s)": 7.0, "% Complete": 16.0},
    ]
    assert best_task(rows, ("cth_mincurve", "no_racing", "min_steering")) == "min_steering"
