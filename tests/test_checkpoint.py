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
