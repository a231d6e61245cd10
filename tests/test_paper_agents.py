"""The adapter of the paper's published agents: loading, sign conventions, and laps in the paper_code preset."""

import numpy as np
import pytest

from conftest import REPO
from f1tenth_mj.evaluation import paper_agents

AGENTS_DIR = REPO.parent / "shared" / "paper_agents"
PORTO = REPO.parent / "shared" / "maps" / "porto" / "porto.yaml"
pytestmark = pytest.mark.skipif(not (AGENTS_DIR.is_dir() and PORTO.is_file()),
                                reason="the paper's agents and maps are not beside the checkout (../shared)")


def _observation(ranges, steering=0.0, pp_steering=0.0):
    return dict(speed=np.array([0.7], np.float32), steering=np.array([steering], np.float32),
                pp_speed=np.array([0.8], np.float32), pp_steering=np.array([pp_steering], np.float32),
                ranges=np.asarray(ranges, np.float32))


def _mirror(observation):
    return dict(observation, steering=-observation["steering"], pp_steering=-observation["pp_steering"],
                ranges=observation["ranges"][::-1].copy())


def test_inputs_are_mirrored_into_the_authors_layout():
    ours = _observation(np.arange(10) / 20, steering=0.1, pp_steering=-0.2)
    inputs = paper_agents.authors_inputs(ours)
    # Their positive steering turns right; their beam 0 is the car's left, our beam 0 its right.
    np.testing.assert_allclose(inputs[:4], [0.7, -0.1, 0.8, 0.2], atol=1e-6)
    np.testing.assert_allclose(inputs[4:], np.arange(10)[::-1] / 20, atol=1e-6)
    np.testing.assert_allclose(paper_agents.authors_inputs(_mirror(ours))[4:], np.arange(10) / 20, atol=1e-6)


@pytest.mark.parametrize("name", list(paper_agents.AGENTS))
def test_every_published_agent_loads_and_gives_a_finite_action(name):
    agent = paper_agents.load_agent(name, AGENTS_DIR)
    observation = _observation(np.r_[np.full(6, 0.95), 0.4, 0.15, 0.1, 0.05], steering=0.1, pp_steering=0.05)
    action = agent(observation)
    assert action.shape == (1,) and action.dtype == np.float32 and np.isfinite(action).all() and abs(action[0]) <= 1
    # Our action is the mirror of theirs: their network on their inputs, negated.
    assert action[0] == pytest.approx(-agent.actor(paper_agents.authors_inputs(observation)), abs=1e-6)


def test_the_authors_files_are_read():
    results = paper_agents.authors_results(AGENTS_DIR)
    assert set(paper_agents.AGENTS) <= set(results)
    assert results["ModRefCth"]["completion"] == pytest.approx(96.2)
    assert (results["ModRefCth"]["paper_completion"], results["ModRefCth"]["paper_lap_time"]) == (94.3, 8.8)
    assert "paper_completion" not in results["pure pursuit alone"]  # the paper's table has no such row
    reference = paper_agents.authors_reference(AGENTS_DIR, PORTO)
    # Their origin is 0.425 m above ours: their start (0, 0) is ours (0, -0.425).
    assert reference.start == pytest.approx((0.0, -0.425, 0.0), abs=1e-5)
    assert len(reference.waypoints.xy) == 38 and not reference.waypoints.closed
    with pytest.raises(ValueError, match="unknown paper agent 'ModFast'"):
        paper_agents.load_agent("ModFast", AGENTS_DIR)


def test_a_published_agent_laps_porto_in_paper_code_and_only_with_the_right_conventions():
    setup = paper_agents.Setup(track=str(PORTO), agents_dir=str(AGENTS_DIR))
    agent = paper_agents.load_agent("ModRefCth", AGENTS_DIR)
    result = paper_agents.summary(paper_agents.run_laps(paper_agents.make_env(setup, "ModRefCth", True), agent, 10))
    # The authors' simulator: 96.2% at 8.70 s, with 1-6 obstacles per lap.
    assert result["completion"] >= 80 and 8.0 < result["lap_time"] < 9.4
    assert 1 <= result["mean_obstacles"] <= 6
    # Our own conventions (beam 0 on the right, left turns positive) in their network: no lap at all.
    for wrong in (lambda o: agent(dict(o, ranges=o["ranges"][::-1].copy())), lambda o: -agent(o)):
        laps = paper_agents.run_laps(paper_agents.make_env(setup, "ModRefCth", True), wrong, 5)
        assert paper_agents.summary(laps)["completion"] == 0.0


def test_the_script_prints_a_table_and_strict_json_last_and_refuses_bad_flags(tmp_path, capsys):
    import json
    import runpy

    script = runpy.run_path(str(REPO / "scripts" / "paper_agents.py"))
    flags = ["--agents", "ModRefCth", "--laps", "2", "--free-laps", "0", "--track", str(PORTO),
             "--agents-dir", str(AGENTS_DIR), "--out", str(tmp_path)]
    rows = script["main"](flags)
    lines = capsys.readouterr().out.strip().splitlines()
    assert json.loads(lines[-1]) == rows and rows[0]["obstacles"]["laps"] == 2 and "free" not in rows[0]
    assert any(line.startswith("| ModRefCth | paper_code | kinematic |") for line in lines)
    assert len((tmp_path / "episodes.csv").read_text().splitlines()) == 1 + 2  # header and every lap
    figure = tmp_path / "fidelity.png"
    assert script["main"](["--from-rows", str(tmp_path / "rows.json"), "--agents-dir", str(AGENTS_DIR),
                           "--figure", str(figure)]) == rows
    assert figure.stat().st_size > 0
    with pytest.raises(SystemExit):
        script["main"](["--laps", "-1", "--agents-dir", str(AGENTS_DIR)])
    assert "--laps must be non-negative, got -1" in capsys.readouterr().err
