"""Rewrites that an interruption cannot cut in half (CSV logs, config.json), and folders a failed start removes."""

import csv
import os

import pytest

from f1tenth_mj import files
from f1tenth_mj.rl.config import TrainConfig
from f1tenth_mj.rl.logs import CsvLog

FIELDS = ("episode", "return")


def _log(path, n):
    log = CsvLog(path, FIELDS)
    for i in range(n):
        log.append({"episode": i, "return": 0.5 * i})
    return log


def _interrupt_mid_write(monkeypatch):
    """Makes the next CSV writer die after one row, as a SIGKILL would."""
    real = csv.writer

    def writer(f, *args, **kwargs):
        inner = real(f, *args, **kwargs)

        class Dying:
            writerow = inner.writerow

            def writerows(self, rows):
                for row in rows:
                    inner.writerow(row)
                    raise KeyboardInterrupt

        return Dying()

    monkeypatch.setattr(csv, "writer", writer)


def test_an_interrupted_keep_only_loses_no_row(tmp_path, monkeypatch):
    log = _log(tmp_path / "episodes.csv", 5)
    before = log.path.read_text()
    _interrupt_mid_write(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        log.keep_only(lambda row: int(row["episode"]) < 4)
    assert log.path.read_text() == before
    assert not [p for p in tmp_path.iterdir() if p.name != "episodes.csv"]  # no temporary file left
    monkeypatch.undo()
    log.keep_only(lambda row: int(row["episode"]) < 4)
    assert [r["episode"] for r in log.rows()] == ["0", "1", "2", "3"]


def test_a_row_cut_by_an_interruption_is_dropped_and_appending_goes_on(tmp_path):
    path = tmp_path / "episodes.csv"
    _log(path, 3)
    with path.open("a") as f:
        f.write("3,1.2")  # the row of episode 3, cut before its end
    log = CsvLog(path, FIELDS)
    log.append({"episode": 3, "return": 1.5})
    assert [(r["episode"], r["return"]) for r in log.rows()] == [("0", "0"), ("1", "0.5"), ("2", "1"), ("3", "1.5")]


def test_a_file_cut_before_its_header_ended_gets_the_header(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_text("epis")
    CsvLog(path, FIELDS)
    assert path.read_text() == "episode,return\n"
    path.write_text("step,loss\n")
    with pytest.raises(ValueError, match="does not have the header"):
        CsvLog(path, FIELDS)


def test_exact_floats_read_back_exactly(tmp_path):
    log = CsvLog(tmp_path / "e.csv", FIELDS, float_digits=None)
    log.append({"episode": 0, "return": 0.1 + 0.2})
    assert float(log.rows()[0]["return"]) == 0.1 + 0.2


def test_an_interrupted_config_save_keeps_the_old_config(tmp_path, monkeypatch):
    path = tmp_path / "config.json"
    TrainConfig().save(path)
    before = path.read_text()
    config = TrainConfig()
    config.collector.steps = 5

    def killed(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        config.save(path)
    assert path.read_text() == before
    monkeypatch.undo()
    config.save(path)
    assert TrainConfig.load(path).collector.steps == 5
    assert [p.name for p in tmp_path.iterdir()] == ["config.json"]


def test_a_failed_start_removes_the_folders_it_made_but_never_what_holds_results(tmp_path):
    out = tmp_path / "results" / "run"
    with pytest.raises(RuntimeError), files.removed_on_failure(out, keep=lambda d: (d / "episodes.csv").exists()):
        out.mkdir(parents=True)
        (out / "config.json").write_text("{}")
        raise RuntimeError("failed before the first episode")
    assert not (tmp_path / "results").exists()
    with pytest.raises(RuntimeError), files.removed_on_failure(out, keep=lambda d: (d / "episodes.csv").exists()):
        out.mkdir(parents=True)
        (out / "episodes.csv").write_text("episode\n0\n")
        raise RuntimeError("failed after an episode")
    assert (out / "episodes.csv").is_file()
    (out / "episodes.csv").unlink()
    with pytest.raises(RuntimeError), files.removed_on_failure(out, keep=lambda d: False):
        raise RuntimeError("a folder that existed before is never removed")
    assert out.is_dir()
