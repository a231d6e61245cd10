"""Paired comparison of two evaluations: laps paired by index race the same squares, the discordant laps decide."""

import json
import runpy

import pytest
from conftest import REPO

from f1tenth_mj.evaluation.benchmark import Episode
from f1tenth_mj.evaluation.paired import paired_completion
from f1tenth_mj.evaluation.results import ResultsFolder

TRACK = "oval_small"


def _evaluate(out, agent, laps=6):
    runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["main"](
        [agent, "--track", TRACK, "--simulator", "kinematic", "--obstacles", "--laps", str(laps), "--workers", "1",
         "--out", str(out), "--no-progress"])  # fmt: skip
    return json.loads((out / "summary.json").read_text())  # one agent's summary


def _folder(path, outcomes, seed=0, finish=True):
    """A finished evaluation of one agent whose lap n ends as outcomes[n]."""
    request = {"agents": ["a"], "track": TRACK, "simulator": "kinematic", "obstacles": True, "seed": seed,
               "time_limit": None, "preset": None, "laps": len(outcomes)}
    folder = ResultsFolder(path, request)
    folder.open()
    episodes = [Episode("a", n, o, 10.0 if o == "completed" else float("nan"), 10.0, 1.0, 3, 0.0, 0.0)
                for n, o in enumerate(outcomes)]
    for episode in episodes:
        folder.append(episode)
    if finish:
        folder.finish(episodes, {})
    return path


def test_two_real_evaluations_pair_lap_by_lap_on_the_same_squares(tmp_path):
    a = _evaluate(tmp_path / "pp", "pure_pursuit")
    b = _evaluate(tmp_path / "search", "search")
    result = paired_completion(tmp_path / "pp", tmp_path / "search")
    assert result["laps"] == 6 and result["same_squares"]
    for side, summary in (("a", a), ("b", b)):
        assert result[f"completion_{side}"] == pytest.approx(summary["completion_rate"], abs=1e-4)
    assert result["only_b"] > 0  # the oracle passes squares pure pursuit hits
    assert result["only_a"] - result["only_b"] == a["completed"] - b["completed"]


def test_only_the_laps_one_agent_alone_completes_decide_by_mcnemars_exact_test(tmp_path):
    base = ["completed"] * 20 + ["crashed"] * 10
    other = ["completed"] * 20 + ["completed"] * 10  # ten laps B alone completes, none A alone
    result = paired_completion(_folder(tmp_path / "a", base), _folder(tmp_path / "b", other))
    assert (result["only_a"], result["only_b"]) == (0, 10)
    assert result["p_value"] == pytest.approx(2 * 0.5**10)
    # The same completion rates on other laps: five laps each way are no evidence of a difference.
    a = ["completed"] * 5 + ["crashed"] * 5
    result = paired_completion(_folder(tmp_path / "c", a), _folder(tmp_path / "d", a[5:] + a[:5]))
    assert (result["only_a"], result["only_b"], result["p_value"]) == (5, 5, 1.0)


def test_evaluations_of_other_laps_or_unfinished_ones_are_refused_by_name(tmp_path):
    a = _folder(tmp_path / "a", ["completed"] * 4)
    with pytest.raises(ValueError, match="seed 0 against 1"):
        paired_completion(a, _folder(tmp_path / "b", ["completed"] * 4, seed=1))
    with pytest.raises(ValueError, match="unfinished evaluation"):
        paired_completion(a, _folder(tmp_path / "c", ["completed"] * 4, finish=False))
    with pytest.raises(ValueError, match="holds no evaluation"):
        paired_completion(a, tmp_path / "missing")
