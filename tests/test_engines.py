"""The engines: a unit run elsewhere sees copies of its inputs, and only what it changed in its outputs comes back."""

from pathlib import Path

import pytest

from f1tenth_mj.engines import LocalEngine, Unit, make_engine, pack, run_elsewhere, unpack


def _work():
    """A unit: reads a map beside the results folder, rewrites, removes and adds files of its run folder."""
    track = Path("../maps/track.yaml").read_text()
    Path("runs/a/log.csv").write_text("rows\nmore rows\n")
    Path("runs/a/replay_1.pt").unlink()
    Path("runs/a/checkpoints").mkdir()
    Path("runs/a/checkpoints/step_2.pt").write_bytes(b"weights")
    return track, Path.cwd().name


@pytest.fixture
def results(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "track.yaml").write_text("image: track.png\n")
    run = tmp_path / "results" / "runs" / "a"
    run.mkdir(parents=True)
    (run / "log.csv").write_text("rows\n")
    (run / "replay_1.pt").write_bytes(b"buffer")
    (run / "config.json").write_text("{}")
    (run / "half.pt.tmp").write_bytes(b"half")
    return tmp_path / "results"


def test_unit_elsewhere_gets_its_inputs_and_brings_back_only_its_changes(results):
    files = pack(results, ("../maps/track.yaml", "runs/a"))
    assert set(files) == {"../maps/track.yaml", "runs/a/log.csv", "runs/a/replay_1.pt", "runs/a/config.json"}
    (track, folder), changed, deleted = run_elsewhere(_work, (), files, ("runs/a",))
    assert track == "image: track.png\n" and folder == "results"
    assert changed == {"runs/a/log.csv": b"rows\nmore rows\n", "runs/a/checkpoints/step_2.pt": b"weights"}
    assert deleted == ["runs/a/replay_1.pt"]
    config = (results / "runs/a/config.json").stat().st_mtime_ns
    unpack(results, changed, deleted, ("runs/a",))
    assert (results / "runs/a/log.csv").read_text() == "rows\nmore rows\n"
    assert (results / "runs/a/checkpoints/step_2.pt").read_bytes() == b"weights"
    assert not (results / "runs/a/replay_1.pt").exists()
    assert (results / "runs/a/config.json").stat().st_mtime_ns == config  # unchanged: not written again
    assert not list(results.rglob("*.tmp.tmp"))


@pytest.mark.parametrize("path", ["../maps/track.yaml", "runs/b/x", "/etc/x"])
def test_nothing_is_written_outside_the_units_outputs(results, path):
    with pytest.raises(ValueError, match="outside its output folders"):
        unpack(results, {path: b"x"}, [], ("runs/a",))


def test_local_engine_runs_units_in_the_results_folder(results):
    engine = LocalEngine(results, workers=1)
    engine.submit(Unit(_work, name="a"))
    (unit, (track, folder)), = engine.finished()
    assert unit.name == "a" and folder == "results" and track == "image: track.png\n"
    assert (results / "runs/a/checkpoints/step_2.pt").is_file()  # written in place
    assert Path.cwd() != results  # the driver's working directory is given back


def test_engine_choice_is_checked(tmp_path):
    with pytest.raises(ValueError, match="unknown engine 'slurm'"):
        make_engine("slurm", tmp_path)
    with pytest.raises(ValueError, match="needs --engine ray"):
        make_engine("local", tmp_path, address="auto")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        make_engine("local", tmp_path, workers=0)


def test_closing_the_local_engine_ends_its_running_units_at_once(tmp_path):
    import multiprocessing.connection
    import time

    engine = LocalEngine(tmp_path, workers=2)
    for _ in range(3):
        engine.submit(Unit(time.sleep, (600,), name="a long training segment"))
    deadline = time.monotonic() + 60
    while not all(f.running() for f in list(engine._running)[:2]) and time.monotonic() < deadline:
        time.sleep(0.05)
    processes = list(engine._pool._processes.values())
    started = time.monotonic()
    engine.close()  # as an interrupted driver does: the run continues from its last checkpoint next time
    assert time.monotonic() - started < 15
    # A worker's sentinel is ready once it has ended (is_alive can race the pool's own thread reaping it).
    assert all(multiprocessing.connection.wait([p.sentinel], timeout=5) for p in processes)
