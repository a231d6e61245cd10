"""Bad input to the scripts: a usage error (exit 2) or one line (exit 1) naming the bad value, never a traceback,
and nothing written."""

import runpy
import subprocess
import sys

import pytest
from conftest import REPO

from f1tenth_mj import cli_errors

TRACK = "oval_small"


def _main(script: str):
    return runpy.run_path(str(REPO / "scripts" / f"{script}.py"))["main"]


def _fails(script: str, argv: list[str], capsys, monkeypatch) -> tuple[int, str]:
    """Runs the script's main as its __main__ does: the exit status and what it printed to stderr."""
    monkeypatch.setattr(sys, "argv", [f"{script}.py"])  # argparse's name for the script
    with pytest.raises(SystemExit) as exit_:
        cli_errors.run(_main(script), argv)
    return exit_.value.code, capsys.readouterr().err


@pytest.fixture
def garbage_track(tmp_path):
    path = tmp_path / "garbage.yaml"
    path.write_text("image: [\n")
    return path


@pytest.fixture
def empty_run(tmp_path):
    """A run folder that has its config but no checkpoint yet."""
    from f1tenth_mj.rl.config import EnvConfig, TrainConfig

    folder = tmp_path / "empty_run"
    folder.mkdir()
    TrainConfig(env=EnvConfig(track=TRACK, simulator="kinematic")).save(folder / "config.json")
    return folder


SETUP = ["--track", TRACK, "--simulator", "kinematic"]
# (script, argv with {tmp}, {garbage} (a YAML that is not a map) and {empty_run} (a run without checkpoints),
# the text the error must name)
CASES = [
    ("train", ["--out", "{tmp}/out", "--track", "no_such_track"], "'no_such_track'"),
    ("train", ["--out", "{tmp}/out", "--track", "{garbage}"], "garbage.yaml"),
    ("train", ["--out", "{tmp}/out", "--steps", "0"], "collector.steps must be >= 1, got 0"),
    ("train", ["--out", "{tmp}/out", "--priority-alpha", "1.5"], "optim.priority_alpha must be in [0, 1], got 1.5"),
    ("train", ["--out", "{tmp}/out", "--init-from", "{tmp}/none:10"], "no checkpoint {tmp}/none/checkpoints/step_0000010.pt"),
    ("train", ["--out", "{tmp}/out", "--task", "no_such_task"], "'no_such_task'"),
    ("train", ["--out", "{tmp}/out", "--simulator", "no_such_sim"], "'no_such_sim'"),
    ("train", ["--resume", "{tmp}/missing"], "cannot resume {tmp}/missing"),
    ("evaluate", ["pure_pursuit", "--track", "no_such_track", "--out", "{tmp}/out"], "'no_such_track'"),
    ("evaluate", ["pure_pursuit", *SETUP, "--laps", "0", "--out", "{tmp}/out"], "--laps: must be >= 1, got '0'"),
    ("evaluate", ["pure_pursuit", *SETUP, "--workers", "0", "--out", "{tmp}/out"], "--workers: must be >= 1"),
    ("evaluate", ["no_such_agent", *SETUP, "--out", "{tmp}/out"], "'no_such_agent'"),
    ("evaluate", ["pure_pursuit", *SETUP, "--preset-changes", '{{"speed_scal": 0.8}}', "--out", "{tmp}/out"],
     "unknown preset setting 'speed_scal'"),
    ("evaluate", ["pure_pursuit", *SETUP, "--preset-changes", "0.8", "--out", "{tmp}/out"],
     "--preset-changes: not a JSON object: '0.8'"),
    ("evaluate", ["pure_pursuit", *SETUP, "--act-by", "critic", "--out", "{tmp}/out"],
     "--act-by critic needs trained runs; a baseline has no trained networks"),
    ("evaluate", ["{empty_run}", *SETUP, "--out", "{tmp}/out"], "{empty_run} has no checkpoints yet"),
    ("evaluate", ["pure_pursuit", "--track", "{garbage}", "--out", "{tmp}/out"], "garbage.yaml: not valid YAML"),
    ("render", ["pure_pursuit", *SETUP, "--out", "{garbage}/lap.mp4"], "garbage.yaml is a file"),
    ("render", ["pure_pursuit", *SETUP, "--out", "{garbage}"], "must end in .mp4"),
    ("sim2real", ["--track", "no_such_track", "--out", "{tmp}/out"], "'no_such_track'"),
    ("sim2real", ["--track", TRACK, "--agents", "{empty_run}", "--out", "{tmp}/out"], "has no checkpoints yet"),
    ("sim2real", ["--track", TRACK, "--laps", "0", "--out", "{tmp}/out"], "--laps: must be >= 1"),
    ("compare", ["{tmp}/missing", "{tmp}/other"], "{tmp}/missing holds no evaluation (evaluation.json)"),
    ("crash_sites", ["{tmp}/missing"], "{tmp}/missing holds no evaluation (evaluation.json)"),
    ("avoidability", ["--teacher", "search"], "--teacher search labels an agent's laps: give --agent RUN_DIR[:STEP]"),
    ("reproduce", ["--track", "{tmp}/missing.yaml", "--out", "{tmp}/out"], "missing.yaml: map file not found"),
    ("reproduce", ["--quick", "--tasks", "no_such_task", "--out", "{tmp}/out"], "'no_such_task'"),
    ("reproduce", ["--quick", "--workers", "0", "--out", "{tmp}/out"], "--workers: must be >= 1"),
    ("reproduce", ["--quick", "--readme", "{garbage}", "--out", "{tmp}/out"], "no '<!-- results:begin -->'"),
    ("reproduce", ["--quick", "--readme", "{garbage}", "--block", "testbed", "--out", "{tmp}/out"],
     "no '<!-- testbed:begin -->'"),
]


@pytest.mark.parametrize("script, argv, named", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_bad_input_is_a_usage_error_that_names_it_and_writes_nothing(script, argv, named, tmp_path, garbage_track,
                                                                      empty_run, capsys, monkeypatch):
    places = dict(tmp=tmp_path, garbage=garbage_track, empty_run=empty_run)
    before = sorted(tmp_path.rglob("*"))
    code, err = _fails(script, [a.format(**places) for a in argv], capsys, monkeypatch)
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"{script}.py: error: ") and named.format(**places) in last, err
    assert "Traceback" not in err
    assert sorted(tmp_path.rglob("*")) == before  # no --out folder, no file


def test_an_error_met_while_working_is_one_line_with_exit_status_1(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "step_0000100.pt").write_bytes(b"")
    code, err = _fails("train", ["--out", str(run), "--track", TRACK, "--simulator", "kinematic"], capsys, monkeypatch)
    # sys.exit with a message: Python prints it to stderr and exits with status 1.
    assert code == (f"train.py: {run} already holds a run ({run / 'checkpoints'} holds step_0000100.pt); "
                    f"pass --resume {run} to continue it")


def test_interrupt_and_multi_line_messages_end_in_one_line(capsys):
    def interrupted(argv):
        raise KeyboardInterrupt("3 episodes kept")

    def yaml_error(argv):
        raise ValueError("map.yaml: not valid YAML (while parsing\n  in line 2\n    ^)")

    with pytest.raises(SystemExit) as exit_:
        cli_errors.run(interrupted)
    assert exit_.value.code == cli_errors.INTERRUPTED
    assert capsys.readouterr().err == "test_script_errors.py: interrupted: 3 episodes kept\n"

    def clean_up_fails(argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("Converting a tensordict to boolean value is not permitted")

    with pytest.raises(SystemExit) as exit_:
        cli_errors.run(clean_up_fails)  # a library's clean-up failing on Ctrl-C is still Ctrl-C
    assert exit_.value.code == cli_errors.INTERRUPTED
    assert capsys.readouterr().err == "test_script_errors.py: interrupted\n"
    with pytest.raises(SystemExit) as exit_:
        cli_errors.run(yaml_error)
    assert exit_.value.code == "test_script_errors.py: map.yaml: not valid YAML (while parsing in line 2 ^)"


def test_a_script_run_from_the_shell_prints_no_traceback(tmp_path):
    argv = [sys.executable, str(REPO / "scripts" / "evaluate.py"), str(tmp_path / "gone"), "--track", TRACK,
            "--out", str(tmp_path / "out")]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(f"evaluate.py: error: unknown agent '{tmp_path / 'gone'}'")
    assert not (tmp_path / "out").exists()


def test_resume_with_tasks_and_seeds_continues_only_those_members_of_a_population(tmp_path, capsys):
    """A population whose members stopped at different steps resumes in parts; a choice that matches none is refused."""
    from f1tenth_mj.rl.config import EnvConfig, TrainConfig

    population = tmp_path / "population"
    for task in ("no_racing", "cth_mincurve"):
        for seed in (0, 1):
            folder = population / task / f"seed_{seed}"
            folder.mkdir(parents=True)
            TrainConfig(env=EnvConfig(task=task, seed=seed, track=TRACK, simulator="kinematic")).save(
                folder / "config.json")
    parse_args = runpy.run_path(str(REPO / "scripts" / "train.py"))["parse_args"]
    _, pairs = parse_args(["--resume", str(population), "--tasks", "no_racing", "--seeds", "1", "--steps", "500"])
    assert [(c.env.task, c.env.seed, c.collector.steps) for c, _ in pairs] == [("no_racing", 1, 500)]
    assert [d for _, d in pairs] == [population / "no_racing" / "seed_1"]
    _, pairs = parse_args(["--resume", str(population), "--seeds", "0"])
    assert sorted((c.env.task, c.env.seed) for c, _ in pairs) == [("cth_mincurve", 0), ("no_racing", 0)]
    with pytest.raises(SystemExit):
        parse_args(["--resume", str(population), "--tasks", "no_racing", "--seeds", "7"])
    assert f"cannot resume {population}: none of its members is of --tasks no_racing and --seeds 7" in (
        capsys.readouterr().err)
