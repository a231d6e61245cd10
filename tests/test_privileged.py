"""The privileged observation: the task tells the critics (asymmetric actor-critic) where the next squares lie and
how much room each leaves, the actors read it only with privileged_actor, a privileged run trains, resumes and
evaluates by its actor, and a privileged actor teaches an actor that reads the beams alone (collector.teacher)."""

import dataclasses
import runpy
import sys

import numpy as np
import pytest
import torch
from conftest import REPO
from tensordict import TensorDict

import tasks
from f1tenth_mj import cli_errors
from f1tenth_mj.envs import PRIVILEGED_DIM, PRIVILEGED_SQUARES, PRIVILEGED_WINDOW
from f1tenth_mj.planners.modification import policy_vector
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, NetworkConfig, OptimConfig, TrainConfig
from f1tenth_mj.rl.ensemble import PrivilegedHead, member_actor_state, stack_loss_states
from f1tenth_mj.rl.factories import make_actor, make_population_env, make_population_loss
from f1tenth_mj.evaluation.benchmark import Evaluator, Setup
from f1tenth_mj.rl.train import train_population
from f1tenth_mj.sim.laps import arc_step

OBS, ACT = 14, 1
NET = NetworkConfig(hidden_sizes=(32, 32), privileged_critic=True)
TEACHER_NET = NetworkConfig(hidden_sizes=(32, 32), privileged_actor=True)


def test_the_privileged_observation_tells_the_nearest_squares_ahead_and_the_room_beside_each():
    env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", obstacles=True, seed=2)
    env.reset()
    track, size = env.task.course.track, env.physics.sim.config.obstacle_size
    squares = np.asarray(env.task.obstacle_positions)[:, :2]
    at = track.centerline.project(squares)
    w_left, w_right = track.width_at(at.s)
    told_any = False
    for _ in range(60):  # pure pursuit alone, past the first squares
        seen = env.task.privileged_observation(env.physics)
        car = track.centerline.project(env.physics.state.pose[:2])
        assert seen.shape == (PRIVILEGED_DIM,) and seen.dtype == np.float32
        np.testing.assert_allclose(seen[0], car.offset, atol=1e-5)
        ahead = arc_step(float(car.s), at.s, track.length)
        inside = np.flatnonzero((ahead >= PRIVILEGED_WINDOW[0]) & (ahead <= PRIVILEGED_WINDOW[1]))
        nearest = inside[np.argsort(ahead[inside])][:PRIVILEGED_SQUARES]
        rows = seen[2:].reshape(PRIVILEGED_SQUARES, 5)
        for row, k in zip(rows, nearest):
            np.testing.assert_allclose(row, [ahead[k] / env.physics.sim.config.max_range, at.offset[k] - car.offset,
                                             w_left[k] - at.offset[k] - size / 2, w_right[k] + at.offset[k] - size / 2, 1],
                                       atol=1e-4)
            # The two sides and the square fill the track's width there.
            np.testing.assert_allclose(row[2] + row[3] + size, w_left[k] + w_right[k], atol=1e-4)
        assert not rows[len(nearest):].any()  # no square there: zeros, flag included
        told_any |= len(nearest) > 0
        if env.step(np.zeros(1)).last():
            break
    assert told_any

    clear = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", obstacles=False, seed=2)
    clear.reset()
    assert not clear.task.privileged_observation(clear.physics)[2:].any()


def test_the_critics_read_the_privileged_entries_and_the_actors_do_not():
    loss, _ = make_population_loss(OptimConfig(), NET, [3, 5], OBS, ACT)
    g = torch.Generator().manual_seed(0)
    observation = torch.rand(2, 8, OBS + PRIVILEGED_DIM, generator=g)
    moved = observation.clone()
    moved[..., OBS:] = torch.rand(2, 8, PRIVILEGED_DIM, generator=g)
    action = torch.rand(2, 8, ACT, generator=g) * 2 - 1
    with torch.no_grad():
        acted = loss.actor_network(TensorDict(observation=observation, batch_size=[2, 8]))["action"]
        torch.testing.assert_close(loss.actor_network(TensorDict(observation=moved, batch_size=[2, 8]))["action"], acted,
                                   rtol=0, atol=0)
        with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
            q = [loss.qvalue_network(TensorDict(observation=o, action=action, batch_size=[2, 8]))["state_action_value"]
                 for o in (observation, moved)]
    assert not torch.allclose(*q)
    # A member's saved actor, the network every evaluation loads, reads the policy vector alone and acts the same.
    single = make_actor(OBS, ACT, NET)
    single.load_state_dict(member_actor_state(loss, 1, single))
    with torch.no_grad():
        alone = single(TensorDict(observation=observation[1, :, :OBS], batch_size=[8]))["action"]
    torch.testing.assert_close(alone, acted[1], rtol=1e-5, atol=1e-6)


def _config(steps: int, network: NetworkConfig = NET) -> TrainConfig:
    return TrainConfig(env=EnvConfig(track="oval_small", simulator="kinematic", num_beams=20, obstacles=True),
                       collector=CollectorConfig(steps=steps, warmup_steps=60, warmup_policy="actor"),
                       network=network, optim=OptimConfig(batch_size=32, n_step=3, exploration_kind="ou"),
                       logging=LoggingConfig(checkpoint_every=100, progress_bar=False))


def test_a_privileged_run_stores_what_its_critics_read_resumes_exactly_and_evaluates_by_its_actor(tmp_path, capsys,
                                                                                                  monkeypatch):
    run, cut = tmp_path / "run", tmp_path / "cut"
    train_population([_config(200)], [run])
    replay = torch.load(checkpoint.replay_path(run, 200), weights_only=True)["transitions"]
    stored = replay["observation"]
    assert stored.shape[-1] == 24 + PRIVILEGED_DIM  # the policy vector (4 scalars, 20 beams), then the privileged
    env = make_population_env([_config(200).env], first_episodes=[0], privileged=True)
    torch.testing.assert_close(stored[0], env.reset()["observation"][0], rtol=0, atol=0)
    assert stored[:, 24 + 2 + 4].any()  # a square was told of on the way

    whole = checkpoint.load_checkpoint(checkpoint.checkpoint_path(run, 200))
    assert whole["meta"]["obs_dim"] == 24 and whole["meta"]["privileged_critic"]
    train_population([_config(150)], [cut])
    train_population([_config(200)], [cut], resume=True)
    resumed = checkpoint.load_checkpoint(checkpoint.checkpoint_path(cut, 200))
    for key, value in whole["loss"].items():
        torch.testing.assert_close(resumed["loss"][key], value, rtol=0, atol=0)

    observation = env.envs[0].reset().observation
    for load in (checkpoint.load_policy, checkpoint.load_target_policy):  # both read the policy vector alone
        assert load(checkpoint.checkpoint_path(run, 200))(observation).shape == (1,)
    with pytest.raises(ValueError, match="privileged critics, which read what no evaluation gives them"):
        checkpoint.load_critic_policy(checkpoint.checkpoint_path(run, 200))
    monkeypatch.setattr(sys, "argv", ["evaluate.py"])
    with pytest.raises(SystemExit) as exit_:
        cli_errors.run(runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["main"],
                       [str(run), "--act-by", "critic", "--laps", "1", "--out", str(tmp_path / "eval")])
    assert exit_.value.code == 2 and "has privileged critics" in capsys.readouterr().err

    # Critics start only from critics that read the same inputs; mirrored batches have no privileged mirror image.
    plain = dataclasses.replace(_config(100), network=dataclasses.replace(NET, privileged_critic=False))
    train_population([plain], [tmp_path / "plain"])
    with pytest.raises(SystemExit) as exit_:  # an ensemble is refused for any privileged member, not only its first
        cli_errors.run(runpy.run_path(str(REPO / "scripts" / "evaluate.py"))["main"],
                       [f"{tmp_path / 'plain'}:100+{run}:200", "--act-by", "critic", "--laps", "1",
                        "--out", str(tmp_path / "eval_ensemble")])
    assert exit_.value.code == 2 and f"{run} has privileged critics" in capsys.readouterr().err
    starting = dataclasses.replace(NET, init_from=f"{tmp_path / 'plain'}:100")
    with pytest.raises(ValueError, match="has privileged_critic=False but this run has privileged_critic=True"):
        train_population([_config(100, starting)], [tmp_path / "start"])
    with pytest.raises(ValueError, match="no mirror image"):
        TrainConfig(network=NET, optim=OptimConfig(mirror_share=0.5))


def test_a_privileged_actor_reads_the_privileged_entries_and_races_bound_to_its_task(tmp_path):
    loss, _ = make_population_loss(OptimConfig(), TEACHER_NET, [3, 5], OBS, ACT)
    g = torch.Generator().manual_seed(1)
    observation = torch.rand(2, 8, OBS + PRIVILEGED_DIM, generator=g)
    moved = observation.clone()
    moved[..., OBS:] = torch.rand(2, 8, PRIVILEGED_DIM, generator=g)
    with torch.no_grad():
        acted, acted_moved = (loss.actor_network(TensorDict(observation=o, batch_size=[2, 8]))["action"]
                              for o in (observation, moved))
    assert not torch.allclose(acted, acted_moved)
    single = make_actor(OBS, ACT, TEACHER_NET)
    single.load_state_dict(member_actor_state(loss, 0, single))
    with torch.no_grad():
        torch.testing.assert_close(single(TensorDict(observation=observation[0], batch_size=[8]))["action"], acted[0],
                                   rtol=1e-5, atol=1e-6)

    run = tmp_path / "teacher"
    train_population([_config(100, TEACHER_NET)], [run])
    policy = checkpoint.load_policy(checkpoint.checkpoint_path(run, 100))
    env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", obstacles=True, num_beams=20, seed=4)
    observation = env.reset().observation
    with pytest.raises(ValueError, match="reads the task's privileged observation: bind it"):
        policy(observation)
    policy.bind(env)
    for _ in range(30):  # its every action is its actor's on the policy vector and the task's privileged observation
        vector = np.concatenate([policy_vector(observation), env.task.privileged_observation(env.physics)])
        with torch.no_grad():
            expected = policy.actor(TensorDict(observation=torch.from_numpy(vector)))["action"].numpy()
        np.testing.assert_array_equal(policy(observation), expected)
        observation = env.step(policy(observation)).observation
    # An evaluation binds it to the task it races in, in either simulator.
    for simulator in ("kinematic", "mujoco"):
        episode = Evaluator(Setup(agent=str(run), track="oval_small", simulator=simulator, obstacles=True, seed=0)).episode(0)
        assert episode.outcome in ("completed", "crashed", "timeout") and episode.time > 0


def test_a_privileged_head_learns_the_squares_from_the_actors_features_and_resumes_exactly(tmp_path):
    head_net = NetworkConfig(hidden_sizes=(32, 32), privileged_head=1.0)
    run, cut = tmp_path / "run", tmp_path / "cut"
    train_population([_config(300, head_net)], [run])
    replay = torch.load(checkpoint.replay_path(run, 300), weights_only=True)["transitions"]
    stored = replay["observation"]
    assert stored.shape[-1] == 24 + PRIVILEGED_DIM  # stored for the head, though no network of the run acts on it
    whole = checkpoint.load_checkpoint(checkpoint.checkpoint_path(run, 300))
    assert whole["meta"]["privileged_head"] and not whole["meta"]["privileged_critic"]
    # The head trained: on the stored states its error is below that of the head the run drew.
    loss, _ = make_population_loss(OptimConfig(), head_net, [0], 24, ACT)
    loss.load_state_dict(stack_loss_states([whole["loss"]]))
    trained, drawn = PrivilegedHead([0], head_net), PrivilegedHead([0], head_net)
    trained.load_state_dict(stack_loss_states([whole["privileged_head"]]))
    with torch.no_grad():
        errors = [h.loss(loss.actor_network, stored.unsqueeze(0)).item() for h in (trained, drawn)]
    assert errors[0] < 0.5 * errors[1]
    train_population([_config(150, head_net)], [cut])
    train_population([_config(300, head_net)], [cut], resume=True)
    resumed = checkpoint.load_checkpoint(checkpoint.checkpoint_path(cut, 300))
    for part in ("loss", "privileged_head"):
        for key, value in whole[part].items():
            torch.testing.assert_close(resumed[part][key], value, rtol=0, atol=0)
    # A run started from it starts from its head too (50 steps: all warm-up, nothing trained yet).
    train_population([_config(50, dataclasses.replace(head_net, init_from=f"{run}:300"))], [tmp_path / "start"])
    started = checkpoint.load_checkpoint(checkpoint.checkpoint_path(tmp_path / "start", 50))
    for key, value in whole["privileged_head"].items():
        torch.testing.assert_close(started["privileged_head"][key], value, rtol=0, atol=0)
    # Actor and critics read the policy vector alone: the run races by either, as a run without a head does.
    observation = make_population_env([_config(300).env], first_episodes=[0]).envs[0].reset().observation
    for load in (checkpoint.load_policy, checkpoint.load_critic_policy):
        assert load(checkpoint.checkpoint_path(run, 300))(observation).shape == (1,)
    with pytest.raises(ValueError, match="privileged_head 1.0 teaches actors .* use one or the other"):
        TrainConfig(network=dataclasses.replace(head_net, privileged_actor=True))
    with pytest.raises(ValueError, match="network.privileged_head must be >= 0, got -1.0"):
        TrainConfig(network=dataclasses.replace(head_net, privileged_head=-1.0))
    with pytest.raises(ValueError, match="network.privileged_head's inputs have no mirror image"):
        TrainConfig(network=head_net, optim=OptimConfig(mirror_share=0.5))


def _pupil(steps: int, teacher: str, network: NetworkConfig = NET) -> TrainConfig:
    config = _config(steps, network)
    return dataclasses.replace(config, collector=dataclasses.replace(config.collector, label_every=1, teacher=teacher),
                               optim=dataclasses.replace(config.optim, bc_weight=2.0))


def test_a_teacher_labels_every_state_its_pupil_drives_into_with_its_own_action(tmp_path):
    teacher = tmp_path / "teacher"
    train_population([_config(100, TEACHER_NET)], [teacher])
    # The pupil's critics are privileged, so its stored observations hold what the teacher read beside the beams.
    pupil = tmp_path / "pupil"
    train_population([_pupil(150, f"{teacher}:100")], [pupil])
    demonstrations = torch.load(checkpoint.replay_path(pupil, 150), weights_only=True)["demonstrations"]
    assert len(demonstrations["observation"]) == 150 - 60  # one label a step after the warm-up
    taught = checkpoint.load_policy(checkpoint.checkpoint_path(teacher, 100)).actor
    with torch.no_grad():
        labels = taught(TensorDict(observation=demonstrations["observation"], batch_size=[90]))["action"]
    torch.testing.assert_close(demonstrations["action"], labels, rtol=1e-5, atol=1e-6)
    assert demonstrations["action"].std() > 0
    # It resumes with its labels: the same networks as the uninterrupted run.
    cut = tmp_path / "cut"
    train_population([_pupil(120, f"{teacher}:100")], [cut])
    train_population([_pupil(150, f"{teacher}:100")], [cut], resume=True)
    whole, resumed = (checkpoint.load_checkpoint(checkpoint.checkpoint_path(d, 150)) for d in (pupil, cut))
    for key, value in whole["loss"].items():
        torch.testing.assert_close(resumed["loss"][key], value, rtol=0, atol=0)

    # A teacher reads the pupil's policy vector; a network teacher needs labels to give and no search warm-up.
    wide = dataclasses.replace(_pupil(100, f"{teacher}:100"), env=dataclasses.replace(_config(100).env, num_beams=10))
    with pytest.raises(ValueError, match="reads 24 policy entries and acts with 1; this run's actor reads 14"):
        train_population([wide], [tmp_path / "wide"])
    with pytest.raises(ValueError, match="collector.teacher must be one of search, search_fine, RUN_DIR:STEP or RUN_DIR:STEP\\+RUN_DIR:STEP\\+..., got 'runs/a'"):
        TrainConfig(collector=CollectorConfig(label_every=1, teacher="runs/a"), optim=OptimConfig(bc_weight=1.0))
    with pytest.raises(ValueError, match="needs collector.label_every > 0"):
        TrainConfig(collector=CollectorConfig(teacher="runs/a:10"))
    with pytest.raises(ValueError, match="warm up with 'actor' or 'uniform'"):
        TrainConfig(env=EnvConfig(simulator="kinematic"), optim=OptimConfig(bc_weight=1.0),
                    collector=CollectorConfig(label_every=1, teacher="runs/a:10", warmup_policy="search"))
    # Unlike the search oracle, a trained teacher labels in MuJoCo too.
    TrainConfig(env=EnvConfig(simulator="mujoco"), collector=CollectorConfig(label_every=1, teacher="runs/a:10"),
                optim=OptimConfig(bc_weight=1.0))


def test_an_ensemble_of_privileged_teachers_labels_with_the_median_of_their_actions_and_races(tmp_path):
    teachers = [tmp_path / f"teacher_{seed}" for seed in range(3)]
    configs = [_config(100, TEACHER_NET) for _ in teachers]
    train_population([dataclasses.replace(c, env=dataclasses.replace(c.env, seed=seed)) for seed, c in enumerate(configs)],
                     teachers)
    source = "+".join(f"{teacher}:100" for teacher in teachers)
    pupil = tmp_path / "pupil"
    train_population([_pupil(100, source)], [pupil])
    demonstrations = torch.load(checkpoint.replay_path(pupil, 100), weights_only=True)["demonstrations"]
    observations = demonstrations["observation"]
    with torch.no_grad():
        actions = torch.stack([checkpoint.load_policy(checkpoint.checkpoint_path(t, 100)).actor(
            TensorDict(observation=observations, batch_size=[len(observations)]))["action"] for t in teachers])
    assert (actions[0] != actions[1]).any()  # three different teachers
    torch.testing.assert_close(demonstrations["action"], actions.median(dim=0).values, rtol=1e-5, atol=1e-6)
    # The same ensemble races as one agent, each member bound to the task it drives.
    name = "+".join(f"{teacher}:100" for teacher in teachers)
    episode = Evaluator(Setup(agent=name, track="oval_small", simulator="kinematic", obstacles=True, seed=0)).episode(0)
    assert episode.outcome in ("completed", "crashed", "timeout") and episode.time > 0
