"""Evaluation: every episode accounted for, seeds reproduce, worker counts agree, one table row per agent."""

import dataclasses
import json
import math
import os
import runpy
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

import tasks

from f1tenth_mj.evaluation import benchmark, tables
from f1tenth_mj.evaluation.agents import AgentSpec, run_track
from f1tenth_mj.planners.search import FINE_CORRECTIONS, make_oracle
from f1tenth_mj.presets import get_preset
from f1tenth_mj.processes import stop_pool

TRACK = "oval_small"


def _setup(agent, obstacles=True, seed=3):
    return benchmark.Setup(agent, TRACK, "kinematic", obstacles, seed)


def _same(a, b):
    """Episodes equal field by field, NaN lap times included (repr round-trips floats exactly)."""
    return [repr(e) for e in a] == [repr(e) for e in b]


@pytest.fixture(scope="module")
def pure_pursuit_episodes():
    return benchmark.evaluate(_setup("pure_pursuit"), laps=6, workers=1)


def test_every_episode_is_accounted_for(pure_pursuit_episodes):
    ftg = benchmark.evaluate(_setup("follow_the_gap"), laps=4, workers=1)
    for episodes, n in ((pure_pursuit_episodes, 6), (ftg, 4)):
        summary = benchmark.summarize(episodes)
        assert summary["laps"] == n
        assert summary["completed"] + summary["crashed"] + summary["timeouts"] + summary["physics_failures"] == n
        assert [e.episode for e in episodes] == list(range(n))
        for e in episodes:
            assert e.outcome in benchmark.OUTCOMES
            assert math.isnan(e.lap_time) == (e.outcome != "completed")
            assert e.num_obstacles in (3, 4)
        json.dumps(summary)  # the summary must be writable as JSON


def test_pure_pursuit_laps_an_empty_track():
    summary = benchmark.summarize(benchmark.evaluate(_setup("pure_pursuit", obstacles=False), laps=1, workers=1))
    assert summary["completed"] == 1
    assert 0 < summary["mean_laptime_s"] < benchmark.Evaluator(_setup("pure_pursuit", obstacles=False)).time_limit


def test_same_seed_same_results_other_seed_other_obstacles(pure_pursuit_episodes):
    again = benchmark.evaluate(_setup("pure_pursuit"), laps=6, workers=1)
    assert _same(again, pure_pursuit_episodes)
    evaluator = benchmark.Evaluator(_setup("pure_pursuit"))
    other = benchmark.Evaluator(_setup("pure_pursuit", seed=4))
    assert not np.array_equal(evaluator.obstacles(0), other.obstacles(0))


def test_worker_count_does_not_change_results(pure_pursuit_episodes):
    assert _same(benchmark.evaluate(_setup("pure_pursuit"), laps=6, workers=2), pure_pursuit_episodes)


def test_comparison_has_one_row_per_agent(tmp_path, pure_pursuit_episodes):
    summaries = [
        benchmark.summarize(pure_pursuit_episodes, task="pure_pursuit"),
        benchmark.summarize(benchmark.evaluate(_setup("follow_the_gap"), laps=2, workers=1), task="follow_the_gap"),
    ]
    rows = tables.write_comparison(summaries, tmp_path, obstacles=True, track="/maps/porto/porto.yaml")
    assert [r["Vehicle/Reward Name"] for r in rows] == ["Reference Path Follower", "Follow The Gap"]
    assert rows[1]["Paper % Complete"] == 84.0
    markdown = (tmp_path / "comparison.md").read_text().splitlines()
    assert sum(line.startswith("| ") for line in markdown) == 1 + len(summaries)
    assert len((tmp_path / "comparison.csv").read_text().splitlines()) == 1 + len(summaries)
    assert "Paper avg. time (s)" not in tables.comparison_rows(summaries, True, paper=False)[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A training run folder holding one checkpoint of an untrained actor, in the training code's format."""
    torch = pytest.importorskip("torch")
    from f1tenth_mj.rl import checkpoint
    from f1tenth_mj.rl.config import EnvConfig, NetworkConfig, TrainConfig
    from f1tenth_mj.rl.factories import make_actor

    folder = tmp_path_factory.mktemp("run")
    TrainConfig(env=EnvConfig(task="cth_mincurve", track=TRACK, simulator="kinematic")).save(folder / "config.json")
    torch.manual_seed(0)
    network = NetworkConfig()
    obs_dim = 4 + 10  # speeds and steerings, and the default 10 beams
    meta = dict(task="cth_mincurve", track=TRACK, simulator="kinematic", obs_dim=obs_dim, action_dim=1,
                hidden_sizes=list(network.hidden_sizes), activation=network.activation)
    actor = make_actor(obs_dim, 1, network)
    (folder / checkpoint.CHECKPOINT_DIR).mkdir()
    torch.save({"meta": meta, "actor": actor.state_dict()}, checkpoint.checkpoint_path(folder, 100))
    return folder


def test_trained_agent_is_evaluated_like_the_baselines(run_dir):
    for agent in (str(run_dir), f"{run_dir}:100"):
        episodes = benchmark.evaluate(_setup(agent), laps=2, workers=1)
        summary = benchmark.summarize(episodes, task=AgentSpec.parse(agent).task)
        assert summary["completed"] + summary["crashed"] + summary["timeouts"] + summary["physics_failures"] == 2
        assert tables.row_name(summary["task"]) == "CTH (min. curve line)"
    with pytest.raises(ValueError, match="no checkpoint"):
        AgentSpec.parse(f"{run_dir}:999").checkpoint_file()


def test_benchmark_episodes_are_the_agents_own_task_episodes(run_dir, tmp_path):
    """One evaluation path: an agent trained in a preset races its run's task, obstacle rule and lap rule included."""
    import tasks
    from f1tenth_mj.envs import reseed
    from f1tenth_mj.evaluation.paper_agents import run_laps

    run = tmp_path / "paper_code_run"
    shutil.copytree(run_dir, run)
    config = json.loads((run / "config.json").read_text())
    config["env"]["preset"] = "paper_code"
    (run / "config.json").write_text(json.dumps(config))
    evaluator = benchmark.Evaluator(_setup(str(run)))
    assert evaluator.env.task.preset.name == "paper_code" and evaluator.env.task.start == "line"
    episodes = [evaluator.episode(i) for i in range(3)]

    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic", preset="paper_code", start="line")
    policy = AgentSpec.parse(str(run)).policy()
    for episode in episodes:
        reseed(env.task.random, np.random.SeedSequence([3, episode.episode]))
        (lap,) = run_laps(env, policy, 1)
        assert (lap.outcome, lap.obstacles) == (episode.outcome, episode.num_obstacles)
        assert np.isclose(lap.lap_time, episode.lap_time, equal_nan=True)


def test_a_baseline_races_in_the_preset_given_with_its_follower():
    evaluator = benchmark.Evaluator(benchmark.Setup("pure_pursuit", TRACK, "kinematic", True, 0, preset="paper_code"))
    assert evaluator.env.task.preset.name == "paper_code"
    assert evaluator.time_limit == 50.0  # the preset's, not the testbed's three planned laps
    obstacles = evaluator.obstacles(0)
    assert 1 <= len(obstacles) <= 6 and np.all(obstacles[:, 2] == 0)  # the authors' axis-aligned squares
    assert benchmark.Evaluator(_setup("pure_pursuit")).env.task.preset.name == "testbed"


def test_preset_changes_apply_to_a_baseline_and_on_top_of_a_runs_own(run_dir, tmp_path):
    slower = benchmark.Setup("pure_pursuit", TRACK, "kinematic", True, 0, preset_changes=(("speed_scale", 0.8),))
    assert benchmark.Evaluator(slower).env.task.preset == get_preset("testbed", {"speed_scale": 0.8})

    run = tmp_path / "rung_run"
    shutil.copytree(run_dir, run)
    config = json.loads((run / "config.json").read_text())
    config["env"]["preset_changes"] = {"range_noise": 0.01}
    (run / "config.json").write_text(json.dumps(config))
    both = dataclasses.replace(_setup(str(run)), preset_changes=(("speed_scale", 0.8),))
    assert benchmark.Evaluator(both).env.task.preset == get_preset("testbed", {"range_noise": 0.01, "speed_scale": 0.8})
    # A named preset replaces the run's, its changes included.
    named = dataclasses.replace(both, preset="paper_text")
    assert benchmark.Evaluator(named).env.task.preset == get_preset("paper_text", {"speed_scale": 0.8})


def test_the_search_oracle_passes_squares_pure_pursuit_hits_and_predicts_only_the_kinematic_model():
    """The oracle knows the squares and predicts exactly: where pure pursuit alone meets a square, it drives round,
    also knowing only the squares in the range finder's reach."""
    longer = (("lookahead", 1.75), ("speed_scale", 0.85))
    outcomes = {}
    for agent in ("pure_pursuit", "search", "search_in_sight", "search_fine_in_sight"):
        evaluator = benchmark.Evaluator(benchmark.Setup(agent, "oval_small", "kinematic", True, 0, preset_changes=longer))
        outcomes[agent] = [evaluator.episode(i).outcome for i in (0, 1)]
    assert outcomes == {"pure_pursuit": ["crashed", "crashed"], "search": ["completed", "completed"],
                        "search_in_sight": ["completed", "completed"], "search_fine_in_sight": ["completed", "completed"]}
    # The fine oracle chooses among nine corrections per segment; in sight, it knows the squares within 4 m.
    assert len(evaluator.policy.plans) == 81 and evaluator.policy.sight == evaluator.config.max_range
    assert set(evaluator.policy.plans[:, 0]) == set(FINE_CORRECTIONS)
    with pytest.raises(ValueError, match="race it with --simulator kinematic, not 'mujoco'"):
        benchmark.Setup("search", "oval_small", "mujoco", True, 0)


def test_an_oracle_with_a_margin_swerves_earlier_and_finds_no_plan_clear_for_longer():
    """Planning for a body grown on every side, the oracle meets a square on pure pursuit's path sooner: it corrects
    earlier, and no plan keeps the grown car clear longer than it keeps the car itself."""
    env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", obstacles=True, seed=0,
                     lookahead=1.75)
    env.reset()
    plain, wide = make_oracle("search_fine_in_sight", env), make_oracle("search_fine_in_sight", env, margin=0.15)
    first = {}
    for decision in range(300):  # pure pursuit alone, lap after lap, until the plain oracle would correct it
        for name, oracle in (("plain", plain), ("wide", wide)):
            if name not in first and oracle(None)[0] != 0:
                first[name] = decision
        if "plain" in first:
            break
        if env.step(np.zeros(1)).last():
            env.reset()
            first.clear()
    assert first["wide"] < first["plain"], first
    clear, clear_wide = plain._clear(plain.cars, plain.plans), wide._clear(wide.cars, wide.plans)
    assert (clear_wide <= clear).all() and (clear_wide < clear).any()
    with pytest.raises(ValueError, match=r"margin must be in \[0, 1\) m, got -0.1"):
        make_oracle("search", env, margin=-0.1)


def test_bad_agent_name_is_refused():
    with pytest.raises(ValueError, match="no_such_agent"):
        AgentSpec.parse("no_such_agent")


def test_script_writes_tables_figures_and_prints_the_summary(tmp_path, capsys, run_dir):
    script = runpy.run_path(str(REPO / "scripts" / "evaluate.py"))
    run = tmp_path / "runs" / "cth_seed0"  # a run's figures are named after its folder, not its path
    shutil.copytree(run_dir, run)
    (run / "episodes.csv").write_text("episode,step,return,length,lap_time,completed,crashed,physics_failure,"
                                      "truncated\n0,100,1.5,100,nan,0,1,0,0\n1,250,2.5,150,nan,0,1,0,0\n")
    out = tmp_path / "b2"
    argv = ["pure_pursuit", "follow_the_gap", str(run), "--track", TRACK, "--simulator", "kinematic", "--obstacles",
            "--laps", "2", "--workers", "1", "--out", str(out)]
    script["main"](argv)
    output = capsys.readouterr()
    printed = json.loads(output.out.strip().splitlines()[-1])
    assert [s["agent"] for s in printed] == ["pure_pursuit", "follow_the_gap", str(run)]
    assert json.loads((out / "summary.json").read_text()) == printed
    assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 3 * 2
    for name in ("comparison.md", "comparison.csv", "comparison.png", "trajectory_pure_pursuit.png",
                 "trajectory_follow_the_gap.png", "trajectory_cth_seed0.png", "training_cth_seed0.png"):
        assert (out / name).stat().st_size > 0, name
    assert len(list(out.glob("*.png"))) == 5
    # The bar on stderr shows the completion so far of each agent, as its episodes end; stdout is the JSON only.
    for summary in printed:
        completed = summary["completed"]
        assert f"completed {completed}/2 ({100 * completed / 2:.0f}%)" in output.err
    assert "completed 0/1" in output.err or "completed 1/1" in output.err
    assert len(output.out.strip().splitlines()) == 1


def test_figure_names_are_run_folders_told_apart_by_their_parents(tmp_path, run_dir):
    run_names = runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["run_names"]
    for parent in ("kinematic", "mujoco"):
        shutil.copytree(run_dir, tmp_path / parent / "cth")
    specs = [AgentSpec.parse(text) for text in (
        "follow_the_gap", str(tmp_path / "kinematic" / "cth"), f"{tmp_path / 'mujoco' / 'cth'}:100")]
    assert run_names(specs) == ["follow_the_gap", "kinematic_cth", "mujoco_cth:100"]
    assert run_names(specs[1:2]) == ["cth"]
    ensemble = AgentSpec.parse(f"{tmp_path / 'kinematic' / 'cth'}:100+{tmp_path / 'mujoco' / 'cth'}:100")
    assert run_names([ensemble]) == ["kinematic_cth:100+1"]


def test_finished_episodes_are_kept_and_only_the_others_run(pure_pursuit_episodes):
    seen = []
    episodes = benchmark.evaluate(_setup("pure_pursuit"), laps=6, workers=2, finished=pure_pursuit_episodes[:4],
                                  on_episode=seen.append)
    assert _same(episodes, pure_pursuit_episodes)
    assert sorted(e.episode for e in seen) == [4, 5]
    with pytest.raises(ValueError, match="not one of the 2 episodes"):
        benchmark.evaluate(_setup("pure_pursuit"), laps=2, workers=1, finished=pure_pursuit_episodes[:4])


def _evaluate_script(out, *agents, laps=3, force=False):
    argv = [*agents, "--track", TRACK, "--simulator", "kinematic", "--obstacles", "--seed", "3", "--laps", str(laps),
            "--workers", "1", "--out", str(out), "--no-progress"] + (["--force"] if force else [])
    return runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["main"](argv)


def test_an_interrupted_evaluation_keeps_its_episodes_and_the_rerun_finishes_it(tmp_path, monkeypatch,
                                                                                 pure_pursuit_episodes):
    real = benchmark.Evaluator.episode

    def interrupted_at_4(self, index, on_step=None):
        if index == 4:
            raise KeyboardInterrupt
        return real(self, index, on_step)

    monkeypatch.setattr(benchmark.Evaluator, "episode", interrupted_at_4)
    with pytest.raises(KeyboardInterrupt, match="4 finished episodes kept"):
        _evaluate_script(tmp_path, "pure_pursuit", laps=6)
    assert len((tmp_path / "episodes.csv").read_text().splitlines()) == 1 + 4
    assert not (tmp_path / "summary.json").exists()
    monkeypatch.undo()
    ran = []
    monkeypatch.setattr(benchmark.Evaluator, "episode", lambda self, i, on_step=None: ran.append(i) or real(self, i, on_step))
    summary = _evaluate_script(tmp_path, "pure_pursuit", laps=6)
    assert ran == [4, 5, 0]  # the missing episodes, then episode 0 again for the trajectory figure
    assert summary == benchmark.summarize(pure_pursuit_episodes, **{k: summary[k] for k in (
        "task", "track", "simulator", "obstacles", "seed", "wall_s")})
    rows = (tmp_path / "episodes.csv").read_text().splitlines()[1:]
    assert [r.split(",")[1] for r in rows] == [str(i) for i in range(6)]
    assert float(rows[2].split(",")[4]) == pure_pursuit_episodes[2].time  # exact: what a resume reads back


def test_a_finished_evaluation_is_replaced_only_with_force_and_leaves_no_stale_figure(tmp_path):
    _evaluate_script(tmp_path, "pure_pursuit", "follow_the_gap", laps=1)
    assert (tmp_path / "trajectory_follow_the_gap.png").is_file()
    with pytest.raises(SystemExit):  # argparse: usage error
        _evaluate_script(tmp_path, "pure_pursuit", laps=1)
    summary = _evaluate_script(tmp_path, "pure_pursuit", laps=2, force=True)
    assert summary["laps"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "episodes.csv", "evaluation.json", "summary.json", "trajectory_pure_pursuit.png"]


def test_an_unfinished_evaluation_of_another_request_is_refused(tmp_path, capsys):
    (tmp_path / "evaluation.json").write_text(json.dumps({"agents": ["follow_the_gap"]}))
    with pytest.raises(SystemExit):
        _evaluate_script(tmp_path, "pure_pursuit", laps=1)
    assert "holds an unfinished evaluation of another request: agents ['follow_the_gap']" in capsys.readouterr().err



def _living_descendants(pid: int) -> set[int]:
    """The processes below `pid` that still run (zombies excluded), read from /proc."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, parent = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except OSError:
            continue
        if state != "Z":
            children.setdefault(int(parent), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGKILL])
def test_a_stopped_evaluation_keeps_its_episodes_and_leaves_no_worker_running(tmp_path, stop):
    argv = [sys.executable, str(REPO / "scripts" / "evaluate.py"), "pure_pursuit", "--track", TRACK, "--simulator",
            "kinematic", "--obstacles", "--laps", "100000", "--workers", "2", "--out", str(tmp_path), "--no-progress"]
    # A session of its own: Ctrl-C reaches the whole process group, as in a terminal. SIGINT as a terminal leaves
    # it: a suite started in the background of a shell without job control inherits it ignored.
    process = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, cwd=REPO, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _stop_and_check(process, tmp_path / "episodes.csv", stop)
    finally:
        if process.poll() is None:  # a failed check leaves no evaluation of 100000 laps running
            os.killpg(process.pid, signal.SIGKILL)
        process.stderr.close()


def _stop_and_check(process, episodes, stop):
    """Stops the evaluation with `stop` once it has kept a few episodes, and checks what it leaves."""
    deadline = time.monotonic() + 120
    while not (episodes.is_file() and len(episodes.read_text().splitlines()) > 5) and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = _living_descendants(process.pid)
    assert len(workers) >= 3  # the forkserver and two workers at least
    if stop == signal.SIGINT:
        os.killpg(process.pid, signal.SIGINT)
    else:
        process.kill()
    process.wait(timeout=60)
    deadline = time.monotonic() + 10
    while workers & _living_descendants(1) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not workers & _living_descendants(1), "workers outlived their parent"
    kept = len(episodes.read_text().splitlines()) - 1
    assert kept >= 5  # as many as there were when it was stopped
    if stop == signal.SIGINT:
        assert process.returncode == 130
        err = process.stderr.read()
        assert err == (f"evaluate.py: interrupted: {kept} finished episodes kept in {episodes}; the same command "
                       "(without --force) continues from them\n")


def test_stopping_a_pool_ends_its_workers_mid_episode():
    import concurrent.futures
    import multiprocessing
    import multiprocessing.connection

    pool = concurrent.futures.ProcessPoolExecutor(2, multiprocessing.get_context("spawn"))
    futures = [pool.submit(time.sleep, 600) for _ in range(4)]
    deadline = time.monotonic() + 60
    while not all(f.running() for f in futures[:2]) and time.monotonic() < deadline:
        time.sleep(0.05)
    processes = list(pool._processes.values())
    stop_pool(pool)
    # A worker's sentinel is ready once it has ended (is_alive can race the pool's own thread reaping it).
    assert all(multiprocessing.connection.wait([p.sentinel], timeout=10) for p in processes)


def test_a_protocol_runs_map_resolves_from_its_results_folder_and_other_runs_keep_theirs(tmp_path):
    run = tmp_path / "results" / "runs" / "kinematic" / "cth_mincurve" / "seed0"
    run.mkdir(parents=True)
    assert run_track(run, "../maps/porto.yaml") == "../maps/porto.yaml"  # a train.py run: as it was given
    (tmp_path / "results" / "protocol.json").write_text("{}")
    found = run_track(run, "../maps/porto.yaml")
    assert not os.path.isabs(found)  # results name no absolute paths
    assert os.path.abspath(found) == str((tmp_path / "maps" / "porto.yaml").resolve())
    assert run_track(run, "oval_small") == "oval_small"


def test_an_ensemble_drives_by_the_median_of_its_members_actions_and_refuses_other_tasks(run_dir, tmp_path):
    torch = pytest.importorskip("torch")
    import tasks
    from f1tenth_mj.rl import checkpoint

    members = []
    for k in range(3):
        member = tmp_path / f"seed_{k}"
        shutil.copytree(run_dir, member)
        path = checkpoint.checkpoint_path(member, 100)
        saved = torch.load(path)
        saved["actor"] = {name: value + 0.1 * k * torch.randn_like(value) for name, value in saved["actor"].items()}
        torch.save(saved, path)
        members.append(f"{member}:100")
    name = "+".join(members)
    ensemble = AgentSpec.parse(name)
    assert ensemble.task == "cth_mincurve" and len(ensemble.others) == 2
    env = tasks.load("cth_mincurve", track=TRACK, simulator="kinematic")
    observation = env.reset().observation
    actions = [AgentSpec.parse(member).policy()(observation) for member in members]
    assert len({float(a[0]) for a in actions}) == 3  # three different actors
    assert np.allclose(ensemble.policy()(observation), np.median(actions, axis=0))
    episodes = benchmark.evaluate(_setup(name), laps=2, workers=1)
    assert len(episodes) == 2 and all(e.agent == name for e in episodes)

    other = tmp_path / "other_task"
    shutil.copytree(run_dir, other)
    config = json.loads((other / "config.json").read_text())
    config["env"]["task"] = "cth_centerline"
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="has task 'cth_centerline'"):
        AgentSpec.parse(f"{members[0]}+{other}")
    with pytest.raises(ValueError, match="every member must be a training run"):
        AgentSpec.parse(f"{members[0]}+pure_pursuit")
