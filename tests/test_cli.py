"""The f1tenth-mj command, the scripts' help, evaluate.py's defaults from a run, and a clean stdout and stderr."""

import json
import os
import subprocess
import sys
import tomllib

import pytest
from conftest import REPO
from test_evaluation import run_dir  # noqa: F401  (the fixture: a run folder of an untrained actor)

from f1tenth_mj import cli


def test_the_console_entry_point_is_the_dispatcher_of_every_script():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"f1tenth-mj": "f1tenth_mj.cli:main"}
    assert {path.name for path in (REPO / "scripts").glob("*.py")} == set(cli.COMMANDS.values())


def test_top_level_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert f"  {name} " in out


def test_an_unknown_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["fly"])
    assert exit_.value.code == 2
    assert "'fly'" in capsys.readouterr().err


@pytest.mark.parametrize("command, flag, default", [
    ("train", "--steps", "100000"), ("evaluate", "--laps", "1000"), ("render", "--fps", "30"),
    ("sim2real", "--laps", "10"), ("bench", "--seconds", "20.0"), ("build-track", "--v-max", "7.0"),
])  # fmt: skip
def test_help_shows_the_defaults(capsys, command, flag, default):
    with pytest.raises(SystemExit) as exit_:
        cli.main([command, "--help"])
    assert exit_.value.code == 0
    options = " ".join(capsys.readouterr().out.split("options:", 1)[1].split())
    assert f"(default: {default})" in options.split(f"{flag} ", 1)[1].split(" --", 1)[0], options


def test_evaluate_takes_track_and_simulator_from_the_run(run_dir, tmp_path, capsys):  # noqa: F811
    out = tmp_path / "eval"
    cli.main(["evaluate", str(run_dir), "--laps", "1", "--workers", "1", "--no-progress", "--out", str(out)])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (summary["track"], summary["simulator"]) == ("oval_small", "kinematic")


def test_evaluate_refuses_runs_of_different_tracks(run_dir, tmp_path, capsys):  # noqa: F811
    other = tmp_path / "other"
    other.mkdir()
    config = json.loads((run_dir / "config.json").read_text())
    config["env"]["track"] = "hairpins"
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", str(run_dir), str(other), "--out", str(tmp_path / "eval")])
    assert exit_.value.code == 2
    assert "hairpins, oval_small" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "pure_pursuit", "--out", str(tmp_path / "eval")])
    assert "give --track" in capsys.readouterr().err


def test_no_glfw_error_and_no_coloured_log_line_in_stdout_without_a_display():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(REPO)
    # What a script does: the library first, then mujoco through dm_control, then a TorchRL log line.
    code = ("import tasks, json; from torchrl._utils import logger; logger.info('collector ready'); "
            "print(json.dumps({'ok': 1}))")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout == '{"ok": 1}\n'
    assert "collector ready" in result.stderr and "GLFWError" not in result.stderr
