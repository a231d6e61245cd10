"""scripts/build_track.py end to end: the three files and the JSON summary; clear errors for bad input."""

import importlib.util
import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from PIL import Image

from conftest import REPO
from f1tenth_mj.track import read_centerline_csv

SCRIPT = REPO / "scripts" / "build_track.py"



def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def build_track():
    """The script as a module, so the error cases run in this process (fast)."""
    spec = importlib.util.spec_from_file_location("build_track", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_builds_a_builtin_track(tmp_path):
    result = _run("oval_small", "--out", str(tmp_path), "--direction", "cw", "--start", "0,0")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert 25.0 < summary["centerline_length_m"] < 35.0
    assert 1.2 < summary["min_width_m"] <= summary["max_width_m"] < 1.8
    xy, w_right, w_left = read_centerline_csv(tmp_path / "centerline.csv")
    length = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1).sum()
    assert length == pytest.approx(summary["centerline_length_m"], rel=0.01)
    assert np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]) < 0  # clockwise
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "track.xml"))
    assert model.geom("wall_0").group[0] == 1 and model.nmocap == 4
    with Image.open(tmp_path / "track.png") as image:
        assert min(image.size) > 300


def test_writes_the_racing_line_and_its_summary(tmp_path):
    result = _run("oval_small", "--out", str(tmp_path), "--v-max", "6", "--a-max", "9", "--vehicle-width", "0.5")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    rows = np.loadtxt(tmp_path / "raceline.csv", delimiter=";")
    assert (tmp_path / "raceline.csv").read_text().startswith("# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2")
    assert rows[:, 5].max() <= 6.0 + 1e-6
    assert rows[-1, 0] == pytest.approx(summary["raceline_length_m"], abs=1e-3)
    assert summary["min_clearance_m"] >= 0.25
    assert 0 < summary["raceline_laptime_s"] < summary["centerline_laptime_s"]
    assert summary["max_abs_curvature"] == pytest.approx(np.abs(rows[:, 4]).max(), abs=1e-3)
    assert 0 < summary["plan_seconds"] < 60
    assert summary["objective"] == "min_curvature"
    assert all(summary[key] is None for key in ("database_raceline_laptime_s", "database_min_clearance_m",
                                                 "database_min_clearance_at_s_m",
                                                 "database_raceline_laptime_at_clearance_s"))
    with Image.open(tmp_path / "raceline.png") as image:
        assert min(image.size) > 300


def test_a_database_map_by_name_with_the_lap_time_line_beats_the_databases_line(shared_maps, tmp_path):
    result = _run("Spielberg", "--maps-dir", str(shared_maps), "--objective", "lap_time", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["track"] == "Spielberg" and summary["objective"] == "lap_time"
    assert summary["raceline_laptime_s"] < summary["database_raceline_laptime_s"]
    assert summary["min_clearance_m"] >= 0.255
    # The database's line comes closer to the edges than ours may; held as far from them, it is slower still.
    assert summary["database_min_clearance_m"] < 0.255 and 0 <= summary["database_min_clearance_at_s_m"] < 344
    assert summary["database_raceline_laptime_s"] < summary["database_raceline_laptime_at_clearance_s"]


@pytest.mark.parametrize("args, message", [
    (["oval_small", "--vehicle-width", "3"], "vehicle_width=3.0 does not fit"),
    (["oval_small", "--v-max", "-1"], "v_max must be positive"),
    (["no_such_track"], "unknown track 'no_such_track'"),
    (["missing/map.yaml"], "map file not found"),
    (["oval_small", "--centerline", "missing.csv"], "center-line file not found"),
    (["oval_small", "--start", "1;2"], "expected X,Y"),
    (["oval_small", "--direction", "up"], "invalid choice"),
    (["oval_small", "--max-gap", "-1"], "max_gap must be a non-negative number"),
    (["oval_small", "--objective", "fastest"], "invalid choice"),
    (["oval_small", "--maps-dir", "no/such/folder"], "no such folder"),
])
def test_bad_input_gives_a_clear_error(build_track, monkeypatch, capsys, tmp_path, args, message):
    monkeypatch.setattr(sys, "argv", ["build_track.py", *args, "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit) as exit_info:
        build_track.main()
    assert exit_info.value.code != 0
    assert message in capsys.readouterr().err + str(exit_info.value.code)
    assert not (tmp_path / "out").exists()


def test_a_noisy_slam_map_builds_and_the_summary_says_what_was_cleaned(tmp_path):
    from slam_noise import slam_image, write_map
    from f1tenth_mj import trackgen

    spec = trackgen.BUILTIN["narrow"]
    free, origin = trackgen.rasterise(spec)
    image = slam_image(free, np.random.default_rng(1), spec.resolution, beyond="free")
    path = write_map(tmp_path / "slam" / "lab.yaml", image, spec.resolution, origin,
                     negate=None, occupied_thresh=None, free_thresh=None)
    result = _run(str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["track"] == "lab" and summary["direction"] == "ccw" and summary["direction_from"] == "default"
    assert summary["map_defaults"] == ["negate", "occupied_thresh", "free_thresh"]
    assert "using the ROS map_server defaults" in result.stderr
    assert summary["cleaning"]["gaps_closed"] == 4 and summary["cleaning"]["specks_removed"] > 30
    assert summary["cleaning"]["limits"]["max_gap"] == 0.3
    assert summary["centerline_length_m"] == pytest.approx(spec.centerline().length, rel=0.01)
    # Taken as it is, the map fails with one line naming the problem, no traceback.
    raw = _run(str(path), "--out", str(tmp_path / "raw"), "--no-clean")
    assert raw.returncode != 0 and raw.stderr.strip().count("\n") <= 1 and "Traceback" not in raw.stderr
    assert raw.stderr.strip().splitlines()[-1].startswith("build_track: ")

