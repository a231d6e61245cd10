"""Checkpoints: pairs written whole, the previous pair kept, a damaged newest pair skipped on resume, a run
folder without checkpoints accepted again, a foreign checkpoint refused."""

import json
import logging

import pytest

torch = pytest.importorskip("torch")

from f1tenth_mj.evaluation.agents import AgentSpec  # noqa: E402
from f1tenth_mj.rl import checkpoint  # noqa: E402
from f1tenth_mj.rl.config import TrainConfig  # noqa: E402
from f1tenth_mj.rl.train import train  # noqa: E402

TRACK = "oval_small"


def _save(run_dir, step):
    state = {"meta": {"task": "cth_mincurve"}, "counters": {"steps": step}}
    return checkpoint.save_checkpoint(run_dir, step, state, {"transitions": torch.arange(step)})


def _cut(path):
    """What an interrupted copy or a full disk leaves: the first half of the file."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_the_previous_pair_stays_and_no_temporary_file_is_left(tmp_path):
    for step in (100, 200, 300):
        _save(tmp_path, step)
    folder = tmp_path / checkpoint.CHECKPOINT_DIR
    assert sorted(p.name for p in folder.iterdir()) == [
        "replay_0000200.pt", "replay_0000300.pt", "step_0000100.pt", "step_0000200.pt", "step_0000300.pt"]
    assert checkpoint.latest_resumable(tmp_path) == 300


def test_an_interrupted_save_leaves_the_previous_pair_as_it_was(tmp_path, monkeypatch):
    _save(tmp_path, 100)
    before = {p.name: p.read_bytes() for p in (tmp_path / checkpoint.CHECKPOINT_DIR).iterdir()}

    def killed(obj, path):
        path.write_bytes(b"half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", killed)
    with pytest.raises(KeyboardInterrupt):
        _save(tmp_path, 200)
    after = {p.name: p.read_bytes() for p in (tmp_path / checkpoint.CHECKPOINT_DIR).iterdir()}
    assert after == before


@pytest.mark.parametrize("damaged", ["step", "replay"])
def test_resume_skips_a_damaged_newest_pair_and_says_so(tmp_path, damaged, caplog):
    for step in (100, 200):
        _save(tmp_path, step)
    newest = getattr(checkpoint, f"{'checkpoint' if damaged == 'step' else 'replay'}_path")(tmp_path, 200)
    _cut(newest)
    with caplog.at_level(logging.WARNING):
        assert checkpoint.latest_resumable(tmp_path) == 100
    assert "step 200 is damaged" in caplog.text and "resuming from the intact checkpoint of step 100" in caplog.text
    # Kept aside, not deleted, and out of the way of the run's next checkpoints.
    assert newest.with_name(newest.name + checkpoint.DAMAGED).is_file()
    assert checkpoint.checkpoint_steps(tmp_path) == [100]
    with pytest.raises(ValueError, match="cannot be read"):
        checkpoint.load_checkpoint(newest.with_name(newest.name + checkpoint.DAMAGED))


def test_no_intact_pair_is_an_error_naming_the_folder(tmp_path):
    _cut(_save(tmp_path, 100))
    with pytest.raises(ValueError, match="no intact checkpoint"):
        checkpoint.latest_resumable(tmp_path)


def test_a_run_folder_without_checkpoints_is_started_afresh_by_out_and_resume(tmp_path, caplog):
    (tmp_path / "episodes.csv").write_text("episode\n0\n")
    with caplog.at_level(logging.WARNING):
        assert checkpoint.prepare_run_dir(tmp_path, resume=False) is None
        assert checkpoint.prepare_run_dir(tmp_path, resume=True) is None
    assert "stopped before its first checkpoint: starting afresh" in caplog.text
    assert "no checkpoint yet" in caplog.text
    _save(tmp_path, 100)
    with pytest.raises(ValueError, match="already holds a run"):
        checkpoint.prepare_run_dir(tmp_path, resume=False)
    with pytest.raises(ValueError, match="no such folder"):
        checkpoint.prepare_run_dir(tmp_path / "missing", resume=True)


def _config(steps: int) -> TrainConfig:
    config = TrainConfig()
    config.env.track, config.env.simulator = TRACK, "kinematic"
    config.collector.steps, config.collector.warmup_steps = steps, 60
    config.optim.batch_size = 32
    config.network.hidden_sizes = (16, 16)
    config.logging.checkpoint_every, config.logging.log_every = 60, 60
    config.logging.progress_bar = False
    return config


def _final_actor(run_dir):
    step = checkpoint.checkpoint_steps(run_dir)[-1]
    return step, checkpoint.load_checkpoint(checkpoint.checkpoint_path(run_dir, step))["actor"]


def test_training_resumed_from_the_previous_pair_ends_as_the_uninterrupted_run(tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    train(_config(120), whole)
    train(_config(120), cut)
    _cut(checkpoint.replay_path(cut, checkpoint.checkpoint_steps(cut)[-1]))  # the newest pair is lost
    train(_config(120), cut, resume=True)  # from the previous pair, to the end again
    (step_a, actor_a), (step_b, actor_b) = _final_actor(whole), _final_actor(cut)
    assert step_a == step_b
    assert all(torch.equal(actor_a[k], actor_b[k]) for k in actor_a)
    assert (whole / "episodes.csv").read_text() == (cut / "episodes.csv").read_text()


def test_a_checkpoint_of_another_run_is_refused_for_evaluation(tmp_path):
    run = tmp_path / "run"
    train(_config(60), run)
    config = json.loads((run / "config.json").read_text())
    config["env"]["task"] = "distance_centerline"  # the folder now claims another task than its checkpoint
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="task='cth_mincurve' but this run has task='distance_centerline'"):
        AgentSpec.parse(str(run)).check()


def _random_observation(rng, obs_dim: int):
    """A task observation of uniform values in [-1, 1] with obs_dim - 4 ranges, and its network input vector."""
    import numpy as np

    from f1tenth_mj.planners.modification import POLICY_KEYS, policy_vector

    sizes = {"speed": 1, "steering": 1, "pp_speed": 1, "pp_steering": 1, "ranges": obs_dim - 4}
    observation = {key: rng.uniform(-1, 1, sizes[key]).astype(np.float32) for key in POLICY_KEYS}
    return observation, policy_vector(observation)


def test_a_critic_policy_acts_by_the_larger_of_the_twin_critics_minimum(tmp_path):
    import numpy as np

    torch.manual_seed(0)
    obs_dim, hidden = 14, (8, 8)
    meta = {"obs_dim": obs_dim, "action_dim": 1, "hidden_sizes": list(hidden), "activation": "relu"}
    layers = [(obs_dim + 1, 8), (8, 8), (8, 1)]
    loss = {}
    for i, (a, b) in zip((0, 2, 4), layers):
        loss[f"qvalue_network_params.module.net.{i}.weight"] = torch.randn(2, a, b)
        loss[f"qvalue_network_params.module.net.{i}.bias"] = torch.randn(2, 1, b)
    loss["actor_network_params.module.0.module.0.weight"] = torch.zeros(1)  # the rest of a loss state: ignored
    path = tmp_path / "step_0000100.pt"
    torch.save({"meta": meta, "loss": loss}, path)
    policy = checkpoint.load_critic_policy(path, candidates=21)

    def q_min(vector, actions):  # the twin critics by hand: concat(action, observation) -> relu MLP
        x = np.concatenate([actions[:, None], np.repeat(vector[None], len(actions), 0)], 1)[None]
        w = [loss[f"qvalue_network_params.module.net.{i}.{p}"].numpy() for i in (0, 2, 4) for p in ("weight", "bias")]
        h = np.maximum(x @ w[0] + w[1], 0)
        h = np.maximum(h @ w[2] + w[3], 0)
        return (h @ w[4] + w[5])[..., 0].min(axis=0)

    grid = np.linspace(-1, 1, 21)
    rng = np.random.default_rng(0)
    chosen = []
    for _ in range(20):
        observation, vector = _random_observation(rng, obs_dim)
        action = policy(observation)
        assert action.shape == (1,) and action[0] == pytest.approx(grid[np.argmax(q_min(vector, grid))])
        chosen.append(action[0])
    assert len(set(chosen)) > 1  # it reads the observation
    with pytest.raises(ValueError, match="at least 2 candidate actions"):
        checkpoint.load_critic_policy(path, candidates=1)


def test_a_target_policy_drives_by_the_target_actor_stored_as_the_population_stacks_it(tmp_path):
    import numpy as np

    torch.manual_seed(0)
    obs_dim, hidden = 14, (8, 8)
    meta = {"obs_dim": obs_dim, "action_dim": 1, "hidden_sizes": list(hidden), "activation": "relu"}
    loss = {}
    for i, (a, b) in zip((0, 2, 4), [(obs_dim, 8), (8, 8), (8, 1)]):
        loss[f"target_actor_network_params.module.0.module.{i}.weight"] = torch.randn(a, b)
        loss[f"target_actor_network_params.module.0.module.{i}.bias"] = torch.randn(1, b)
    loss["qvalue_network_params.module.net.0.weight"] = torch.zeros(1)  # the rest of a loss state: ignored
    path = tmp_path / "step_0000100.pt"
    torch.save({"meta": meta, "loss": loss}, path)
    policy = checkpoint.load_target_policy(path)

    w = [loss[f"target_actor_network_params.module.0.module.{i}.{p}"].numpy() for i in (0, 2, 4) for p in ("weight", "bias")]
    rng = np.random.default_rng(0)
    actions = []
    for _ in range(10):
        observation, x = _random_observation(rng, obs_dim)
        by_hand = np.tanh(np.maximum(np.maximum(x @ w[0] + w[1], 0) @ w[2] + w[3], 0) @ w[4] + w[5])[0]
        actions.append(policy(observation))
        np.testing.assert_allclose(actions[-1], by_hand, rtol=1e-5, atol=1e-6)
    assert len({float(a[0]) for a in actions}) > 1  # it reads the observation
