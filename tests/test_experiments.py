"""The reproduction protocol: runs end to end in small, writes its tables, and resumes without losing or redoing work."""

import dataclasses
import json
import re
import shutil

import pytest

from f1tenth_mj.assets import TRACKS_DIR
from f1tenth_mj.evaluation.benchmark import Episode
from f1tenth_mj.experiments import (Protocol, best_task, evaluations, fastest_task, readme_tables, reproduce, run_config,
                                  runs, transfer_table)
from f1tenth_mj.readme import replace_block
from f1tenth_mj.rl import checkpoint

RUN = "runs/kinematic/cth_mincurve/seed0"


def tiny_protocol(**changes) -> Protocol:
    protocol = Protocol(track="oval_small", tasks=("cth_mincurve",), seeds=(0,), simulators=("kinematic",),
                        steps=100, warmup_steps=50, laps_no_obstacles=1, laps_obstacles=3, workers=1)
    return dataclasses.replace(protocol, **changes)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    protocol, out = tiny_protocol(), tmp_path_factory.mktemp("protocol")
    return protocol, out, reproduce(protocol, out, log=lambda _: None)


def rerun(protocol, out, **kw) -> list[str]:
    """Reproduces again into `out`; returns the progress lines."""
    lines = []
    reproduce(protocol, out, log=lines.append, **kw)
    return lines


def mtimes(folder) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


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
    for run in runs(protocol):
        episodes = json.loads((out / "eval" / "kinematic" / "benchmark2" / run.task / "seed0" / "episodes.json").read_text())
        assert len(episodes) == protocol.laps_obstacles
        assert {e["agent"] for e in episodes} == {run.key}
        assert {e["outcome"] for e in episodes} <= {"completed", "crashed", "timeout", "physics_failure"}


def test_rerun_skips_finished_work(tiny):
    protocol, out, summary = tiny
    before = mtimes(out / "eval") | mtimes(out / "runs")
    lines = rerun(protocol, out)
    assert "[train] 1 of 1 runs finished, 0 to train" in lines
    assert any(line.endswith(" 0 episodes to run in 0 units") for line in lines)
    assert json.loads((out / "summary.json").read_text())["tables"] == summary["tables"]
    assert mtimes(out / "eval") | mtimes(out / "runs") == before


def test_an_evaluation_recorded_before_newer_setup_fields_keeps_its_episodes(tiny):
    """Setup fields added since (preset changes, acting by the critic) are recorded only when set, so the records
    of committed evaluations still match and a rerun runs nothing."""
    protocol, out, _ = tiny
    for record in (out / "eval").rglob("evaluation.json"):
        stored = json.loads(record.read_text())
        assert "preset_changes" not in stored["setup"] and "act_by" not in stored["setup"]
    before = mtimes(out / "eval")
    lines = rerun(protocol, out)
    assert any(line.endswith(" 0 episodes to run in 0 units") for line in lines)
    assert mtimes(out / "eval") == before


def test_no_absolute_path_is_written(tiny):
    _, out, _ = tiny
    for path in out.rglob("*"):
        if path.suffix in (".json", ".csv", ".md"):
            assert str(out) not in path.read_text(), path


def test_finished_run_without_replay_is_neither_deleted_nor_retrained(tiny, tmp_path):
    """As results/porto is committed: final checkpoints only, evaluations from before they recorded their checkpoint."""
    protocol, out, summary = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    for replay in (copy / RUN / "checkpoints").glob("replay_*.pt"):
        replay.unlink()
    for record in (copy / "eval").rglob("evaluation.json"):
        record.unlink()
    for rows in (copy / "eval").rglob("episodes.json"):  # as written with a --out relative to the working directory
        rows.write_text(rows.read_text().replace(f'"{RUN}"', f'"results/porto/{RUN}"'))
    before = mtimes(copy / "runs") | mtimes(copy / "eval")
    lines = rerun(protocol, copy)
    assert "[train] 1 of 1 runs finished, 0 to train" in lines
    assert any(line.endswith(" 0 episodes to run in 0 units") for line in lines)
    after = mtimes(copy / "runs") | mtimes(copy / "eval")
    assert {p: after.get(p) for p in before} == before  # nothing deleted or rewritten; only records added
    assert json.loads((copy / "summary.json").read_text())["tables"] == summary["tables"]
    record = json.loads((copy / "eval" / "kinematic" / "benchmark2" / "cth_mincurve" / "seed0" / "evaluation.json").read_text())
    assert record["checkpoint"]["step"] == checkpoint.checkpoint_steps(copy / RUN)[-1]


def test_longer_training_resumes_and_redoes_only_its_evaluations(tiny, tmp_path):
    protocol, out, _ = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    first = checkpoint.checkpoint_steps(copy / RUN)
    baseline = copy / "eval" / "kinematic" / "benchmark2" / "follow_the_gap" / "episodes.json"
    baseline_mtime = baseline.stat().st_mtime_ns
    lines = rerun(dataclasses.replace(protocol, steps=250), copy)
    assert "[train] 0 of 1 runs finished, 1 to train" in lines
    steps = checkpoint.checkpoint_steps(copy / RUN)
    assert steps[: len(first)] == first and steps[-1] >= 250  # resumed: the old checkpoints are still there
    assert baseline.stat().st_mtime_ns == baseline_mtime
    # The trained agent's three evaluations start again for its new checkpoint, the baselines' do not.
    assert any(line.endswith(f" {1 + 3} episodes to run in 2 units") for line in lines)
    record = json.loads((copy / "eval" / "kinematic" / "benchmark2" / "cth_mincurve" / "seed0" / "evaluation.json").read_text())
    assert record["checkpoint"]["step"] == steps[-1]


def test_more_laps_run_only_the_new_episodes(tiny, tmp_path):
    protocol, out, _ = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    rows = copy / "eval" / "kinematic" / "benchmark2" / "follow_the_gap" / "episodes.json"
    kept = json.loads(rows.read_text())
    lines = rerun(dataclasses.replace(protocol, laps_obstacles=5), copy)
    # Two new episodes for each of the two Benchmark 2 evaluations (the baseline, the agent).
    assert any(line.endswith(" 4 episodes to run in 2 units") for line in lines)
    assert json.loads(rows.read_text())[:3] == kept and len(json.loads(rows.read_text())) == 5
    assert "Benchmark 2 5 laps per agent" in (copy / "README.md").read_text()


def test_run_short_of_its_steps_without_replay_is_refused_unless_fresh(tiny, tmp_path):
    protocol, out, _ = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    for replay in (copy / RUN / "checkpoints").glob("replay_*.pt"):
        replay.unlink()
    with pytest.raises(ValueError, match=f"cannot continue.*{RUN}.*--fresh"):
        reproduce(dataclasses.replace(protocol, steps=250), copy, log=lambda _: None)
    assert (copy / RUN / "checkpoints").is_dir()  # refused: nothing touched
    lines = rerun(dataclasses.replace(protocol, steps=250), copy, fresh=True)
    assert "[train] 0 of 1 runs finished, 1 to train" in lines
    assert checkpoint.checkpoint_steps(copy / RUN)[0] >= 250  # trained anew: one final checkpoint


def test_run_stopped_before_its_first_checkpoint_starts_again(tiny, tmp_path):
    protocol, out, _ = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / RUN / "checkpoints")
    lines = rerun(protocol, copy)
    assert "[train] 0 of 1 runs finished, 1 to train" in lines
    assert (copy / RUN / "episodes.csv").read_text() == (out / RUN / "episodes.csv").read_text()


def test_another_track_in_the_same_folder_is_refused(tiny):
    protocol, out, _ = tiny
    with pytest.raises(ValueError, match="holds results on track 'oval_small', not 'hairpins'"):
        reproduce(dataclasses.replace(protocol, track="hairpins"), out, log=lambda _: None)


def test_map_path_resolves_the_same_from_any_working_directory(tmp_path, monkeypatch):
    """A map is stored relative to the results folder; an absolute --out leaves no absolute path behind."""
    out = tmp_path / "results"
    protocol = tiny_protocol(track=str(TRACKS_DIR / "oval_small" / "map.yaml"), laps_obstacles=1)
    summary = reproduce(protocol, out, log=lambda _: None)
    stored = json.loads((out / "protocol.json").read_text())["track"]
    assert not stored.startswith("/") and (out / stored).resolve() == (TRACKS_DIR / "oval_small" / "map.yaml")
    assert summary["track"] == stored
    monkeypatch.chdir(TRACKS_DIR)
    lines = rerun(dataclasses.replace(protocol, track="oval_small/map.yaml"), out)
    assert "[train] 1 of 1 runs finished, 0 to train" in lines
    for path in out.rglob("*"):
        if path.suffix in (".json", ".csv", ".md"):
            text = path.read_text()  # the relative reference holds the path after its ../
            assert str(tmp_path) not in text and not re.search(rf"(?<!\.\.){re.escape(str(TRACKS_DIR))}", text), path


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


def test_readme_tables_name_the_results_relative_to_the_readme(tiny):
    _, out, summary = tiny
    text = readme_tables(summary, out, out.parent / "README.md")
    assert f"({out.name}/README.md says how" in text and str(out) not in text
    assert "transfer" not in text  # one simulator: nothing to transfer to
    rows = [{"Vehicle/Reward Name": "CTH (min. curve line)", "Trained in": "kinematic", "% Complete in kinematic": 86.5}]
    text = readme_tables({**summary, "transfer_by_reward": rows}, out, out.parent / "README.md")
    assert "Sim-to-sim transfer by reward signal" in text and "| CTH (min. curve line) | kinematic | 86.5 |" in text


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


def test_training_in_segments_equals_training_straight(tiny, tmp_path):
    """Each segment is a work unit continuing from the last checkpoint; the run is the same as in one go."""
    protocol, out, _ = tiny
    lines = rerun(dataclasses.replace(protocol, segment_steps=40), tmp_path / "results")
    segments = [line for line in lines if line.startswith(f"[train] {RUN} at step")]
    assert len(segments) >= 2 and "0 of 1 runs finished" in segments[0] and "ETA" in segments[0]
    assert "1 of 1 runs finished" in segments[-1] and segments[-1].endswith("done")
    assert (tmp_path / "results" / RUN / "episodes.csv").read_text() == (out / RUN / "episodes.csv").read_text()


def test_interrupted_evaluation_keeps_its_finished_episodes(tiny, tmp_path):
    protocol, out, _ = tiny
    copy = tmp_path / "results"
    shutil.copytree(out, copy)
    rows = copy / "eval" / "kinematic" / "benchmark2" / "cth_mincurve" / "seed0" / "episodes.json"
    full = json.loads(rows.read_text())
    rows.write_text(json.dumps(full[:2]))  # as left by a driver stopped after its first chunk
    lines = rerun(protocol, copy)
    assert any(line.endswith(" 1 episodes to run in 1 units") for line in lines)
    assert json.loads(rows.read_text()) == full


def test_agents_transfer_to_the_protocols_other_simulators_only():
    def transfers(simulators):
        return sorted(e.folder for e in evaluations(tiny_protocol(simulators=simulators)) if "/transfer/" in e.folder)

    assert transfers(("kinematic",)) == []  # a preset may be for one simulator (paper_code's car is a point)
    assert transfers(("kinematic", "mujoco")) == ["eval/transfer/kinematic_to_mujoco/cth_mincurve/seed0",
                                                  "eval/transfer/mujoco_to_kinematic/cth_mincurve/seed0"]


def test_baselines_race_in_the_protocols_preset_and_agents_in_their_own():
    protocol = tiny_protocol(training={"env.preset": "paper_code", "optim.exploration_kind": "ou"})
    presets = {e.folder: e.setup.preset for e in evaluations(protocol)}
    assert presets["eval/kinematic/benchmark2/follow_the_gap"] == "paper_code"
    assert presets["eval/kinematic/benchmark2/cth_mincurve/seed0"] is None  # its run's config.json says


def test_training_settings_are_checked_and_kept_to_the_protocols_own():
    with pytest.raises(ValueError, match="optim.no_such_setting"):
        tiny_protocol(training={"optim.no_such_setting": 1})
    with pytest.raises(ValueError, match="env.seed"):
        tiny_protocol(training={"env.seed": 3})


def test_every_run_trains_with_the_protocols_settings_and_another_setting_is_refused(tiny):
    protocol, out, _ = tiny
    changed = dataclasses.replace(protocol, training={"env.preset": "paper_code", "optim.exploration_kind": "ou"})
    config = run_config(changed, runs(changed)[0], changed.steps)
    assert (config.env.preset, config.optim.exploration_kind, config.env.task) == ("paper_code", "ou", "cth_mincurve")
    with pytest.raises(ValueError, match="trained with the settings"):
        reproduce(changed, out, log=lambda _: None)


def test_a_simulators_preset_changes_reach_its_runs_and_baselines_and_transfers_keep_the_agents_own():
    protocol = tiny_protocol(simulators=("kinematic", "mujoco"), training={"env.preset_changes": {"lookahead": 1.5}},
                             simulator_preset_changes={"mujoco": {"speed_scale": 0.7}})
    trained = {run.simulator: run_config(protocol, run, protocol.steps).env.preset_changes for run in runs(protocol)}
    assert trained == {"kinematic": {"lookahead": 1.5}, "mujoco": {"lookahead": 1.5, "speed_scale": 0.7}}
    setups = {e.folder: e.setup for e in evaluations(protocol)}
    for simulator in ("kinematic", "mujoco"):
        for baseline in ("benchmark1/pure_pursuit", "benchmark2/follow_the_gap"):
            setup = setups[f"eval/{simulator}/{baseline}"]
            assert (setup.preset, dict(setup.preset_changes)) == ("testbed", trained[simulator])
    for folder in ("eval/mujoco/benchmark2/cth_mincurve/seed0", "eval/transfer/kinematic_to_mujoco/cth_mincurve/seed0"):
        assert (setups[folder].preset, setups[folder].preset_changes) == (None, ())  # its run's config.json says


def test_bad_simulator_preset_changes_are_refused_naming_them(tiny):
    with pytest.raises(ValueError, match="simulator 'mujoco', which the protocol does not run"):
        tiny_protocol(simulator_preset_changes={"mujoco": {"speed_scale": 0.7}})
    with pytest.raises(ValueError, match="must be a JSON object, got 0.7"):
        tiny_protocol(simulator_preset_changes={"kinematic": 0.7})
    with pytest.raises(ValueError, match="speed_scale must be positive, got 0"):
        tiny_protocol(simulator_preset_changes={"kinematic": {"speed_scale": 0}})
    protocol, out, _ = tiny
    changed = dataclasses.replace(protocol, simulator_preset_changes={"kinematic": {"speed_scale": 0.7}})
    with pytest.raises(ValueError, match="simulators' preset changes"):
        reproduce(changed, out, log=lambda _: None)


def test_transfer_by_reward_signal_averages_each_reward_signals_seeds_in_every_simulator():
    def laps(completed: int, crashed: int, lap_time: float) -> list[Episode]:
        outcomes = ["completed"] * completed + ["crashed"] * crashed
        return [Episode("agent", i, outcome, lap_time if outcome == "completed" else float("nan"), 10.0, 0.5, 3, 0, 0)
                for i, outcome in enumerate(outcomes)]

    protocol = tiny_protocol(tasks=("no_racing", "cth_mincurve"), seeds=(0, 1), simulators=("kinematic", "mujoco"))
    per_seed = {  # (task, trained in, raced in): episodes of seed 0, of seed 1
        ("no_racing", "kinematic", "kinematic"): [laps(4, 0, 9.0), laps(2, 2, 11.0)],
        ("no_racing", "kinematic", "mujoco"): [laps(0, 4, 0.0), laps(0, 4, 0.0)],
        ("cth_mincurve", "kinematic", "kinematic"): [laps(3, 1, 8.0), laps(3, 1, 8.0)],
        ("cth_mincurve", "kinematic", "mujoco"): [laps(1, 3, 10.0), laps(3, 1, 12.0)],
    }
    for task in protocol.tasks:
        per_seed[(task, "mujoco", "mujoco")] = [laps(2, 2, 10.0), laps(2, 2, 10.0)]
        per_seed[(task, "mujoco", "kinematic")] = [laps(4, 0, 9.5), laps(4, 0, 9.5)]
    transfer = {(run.key, raced): per_seed[(run.task, run.simulator, raced)][run.seed]
                for run in runs(protocol) for raced in protocol.simulators}
    rows = transfer_table(protocol, transfer)
    assert [(r["Vehicle/Reward Name"], r["Trained in"]) for r in rows] == [
        ("No Racing Reward", "kinematic"), ("CTH (min. curve line)", "kinematic"),
        ("No Racing Reward", "mujoco"), ("CTH (min. curve line)", "mujoco")]
    no_racing, cth = rows[0], rows[1]
    assert (no_racing["% Complete in kinematic"], no_racing["Completion spread in kinematic (%)"]) == (75.0, 25.0)
    assert no_racing["Avg. time in kinematic (s)"] == 10.0
    # No lap completed in MuJoCo: no lap time to average, not a time of zero.
    assert (no_racing["% Complete in mujoco"], no_racing["Avg. time in mujoco (s)"]) == (0.0, None)
    assert (cth["% Complete in mujoco"], cth["Avg. time in mujoco (s)"], cth["Seeds"]) == (50.0, 11.0, 2)
    assert rows[2]["% Complete in kinematic"] == 100.0 and rows[2]["% Complete in mujoco"] == 50.0
