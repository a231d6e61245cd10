"""The README's speed table holds every figure of the saved benchmark summaries, each with its machine load."""

import pytest

from f1tenth_mj.speed_table import ROWS, load_summaries, save_summary, speed_table


def _summary(**figures) -> dict:
    keys = [row.key for row in ROWS["simulators"]]
    return {"benchmark": "simulators", "track": "hairpins", "cars": 256, "cpus": 2, "date": "2026-12-15 01:00 UTC",
            "command": "python scripts/bench.py --seconds 20", "loads": {key: 0.25 * i for i, key in enumerate(keys)},
            **figures}


def test_every_figure_is_a_row_with_its_cpu_twin_and_load():
    summary = _summary(mujoco_rtf_10=212.34, mujoco_rtf_10_cpu=220.0, kinematic_batched_rtf_10=12345,
                       kinematic_batched_rtf_10_cpu=13001)
    table = speed_table([summary])
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert len(rows) == len(ROWS["simulators"])
    assert "| MuJoCo car | the paper's 10 beams at 10 Hz | 212 | 220 | simulated s | 0.00 |" in rows
    assert "| kinematic model, batched | 256 cars, 10 beams at 10 Hz | 12,345 | 13,001 | car-seconds | 1.00 |" in rows
    # A figure the run did not measure reads "-", not a number.
    assert any(row.startswith("| MuJoCo car | 1080-beam") and "| - | - |" in row for row in rows)
    assert "`python scripts/bench.py --seconds 20` on `hairpins`" in table


def test_summaries_are_saved_per_benchmark_and_read_back(tmp_path):
    first = save_summary(_summary(mujoco_rtf_10=100.0), tmp_path)
    save_summary(_summary(mujoco_rtf_10=250.0), tmp_path)
    assert first.name == "simulators.json"
    assert [s["mujoco_rtf_10"] for s in load_summaries(tmp_path)] == [250.0]
    assert load_summaries(tmp_path / "none") == []


def test_an_unknown_benchmark_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown benchmark 'gym'"):
        save_summary({"benchmark": "gym"}, tmp_path)
    with pytest.raises(ValueError, match="unknown benchmark None"):
        speed_table([{}])
