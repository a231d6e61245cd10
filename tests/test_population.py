"""Training as a population: the stacked update is the single agent's TorchRL update, members start and
train as their seeds alone, a population resumes exactly, and a member's checkpoint evaluates like a run's."""

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import tasks
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl import train as train_module
from f1tenth_mj.rl.config import (
    CollectorConfig,
    EnvConfig,
    LoggingConfig,
    NetworkConfig,
    OptimConfig,
    ReplayBufferConfig,
    TrainConfig,
)
from f1tenth_mj.rl.exploration import ExplorationNoise
from f1tenth_mj.rl.factories import (
    make_actor,
    make_critic,
    make_loss_module,
    make_optimizers,
    make_population_env,
    make_population_loss,
)
from f1tenth_mj.planners import search
from f1tenth_mj.planners.modification import mirror_layout, policy_vector
from f1tenth_mj.envs import reseed
from f1tenth_mj.rl.replay import PRIORITY_EPS, Demonstrations, PopulationReplay, mirror_transitions
from f1tenth_mj.rl.train import check_population, td3_update, train_population

OBS, ACT = 14, 1
NET = NetworkConfig(hidden_sizes=(32, 32))


def _batch(members: int, n: int = 16, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    done = torch.rand(members, n, 1, generator=g) < 0.2
    return TensorDict(
        {
            "observation": torch.rand(members, n, OBS, generator=g),
            "action": torch.rand(members, n, ACT, generator=g) * 2 - 1,
            "next": {
                "observation": torch.rand(members, n, OBS, generator=g),
                "reward": torch.randn(members, n, 1, generator=g),
                "done": done,
                "terminated": done,
                "truncated": torch.zeros_like(done),
            },
        },
        batch_size=[members, n],
    )


def _single_agent(optim: OptimConfig, seed: int, net: NetworkConfig = NET):
    """A single agent as the TorchRL reference builds it: make_actor/make_critic into TD3Loss."""
    torch.manual_seed(seed)
    actor = make_actor(OBS, ACT, net)
    critics = [make_critic(OBS, ACT, net) for _ in range(2)]
    loss, updater = make_loss_module(optim, actor, critics[0])
    with torch.no_grad():  # TD3Loss draws its second critic afresh; use the one the population drew
        for name, value in loss.qvalue_network_params.flatten_keys(".").items():
            for copy, critic in enumerate(critics):
                value[copy] = dict(critic.named_parameters())[name]
        loss.target_qvalue_network_params.update_(loss.qvalue_network_params.detach())
    return loss, updater


@pytest.mark.parametrize("net", [NET, dataclasses.replace(NET, critic_layer_norm=True)], ids=["plain", "critic_layer_norm"])
def test_population_update_is_the_single_agent_update(net):
    """Member 1 of a population of three updates exactly as the TorchRL single agent of its seed."""
    optim = OptimConfig(policy_noise=0.0)  # target smoothing noise is drawn per call: switch it off to compare
    population, pop_updater = make_population_loss(optim, net, [4, 7, 9], OBS, ACT)
    single, single_updater = _single_agent(optim, 7, net)
    batch = _batch(3)
    torch.testing.assert_close(population.value_loss(batch)[0][1].mean(), single.value_loss(batch[1])[0])
    torch.testing.assert_close(population.actor_loss(batch)[0][1].mean(), single.actor_loss(batch[1])[0])

    pop_actor, pop_critic = make_optimizers(optim, population)
    one_actor, one_critic = make_optimizers(optim, single)
    for i in range(4):
        batch = _batch(3, seed=i)
        critic_losses, _, _ = td3_update(batch, population, pop_critic, pop_actor, pop_updater, update_actor=i % 2 == 1)
        critic_loss = single.value_loss(batch[1])[0]
        one_critic.zero_grad()
        critic_loss.backward()
        one_critic.step()
        if i % 2 == 1:
            actor_loss = single.actor_loss(batch[1])[0]
            one_actor.zero_grad()
            actor_loss.backward()
            one_actor.step()
            single_updater.step()
        torch.testing.assert_close(critic_losses[1], critic_loss.detach(), rtol=1e-4, atol=1e-6)
    observation = TensorDict(observation=torch.rand(3, 5, OBS), batch_size=[3, 5])
    with torch.no_grad():
        together = population.actor_network(observation)["action"][1]
        alone = single.actor_network(observation[1])["action"]
    torch.testing.assert_close(together, alone, rtol=1e-4, atol=1e-5)


def test_ctrl_c_in_a_critic_update_stays_a_keyboard_interrupt_and_leaves_the_critics_as_they_were(monkeypatch):
    population, _ = make_population_loss(OptimConfig(policy_noise=0.0), NET, [4, 7], OBS, ACT)
    batch = _batch(2)
    loss_before = population.value_loss(batch)[0]
    critic = population.qvalue_network.module

    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(type(critic), "forward", interrupted)
    with pytest.raises(KeyboardInterrupt):
        population.value_loss(batch)
    monkeypatch.undo()
    torch.testing.assert_close(population.value_loss(batch)[0], loss_before)


def test_critic_layer_norm_normalises_the_critics_hidden_layers_and_leaves_the_actor():
    plain, _ = make_population_loss(OptimConfig(), NET, [3], OBS, ACT)
    normed, _ = make_population_loss(OptimConfig(), dataclasses.replace(NET, critic_layer_norm=True), [3], OBS, ACT)
    batch = _batch(1)
    with torch.no_grad():  # the same seed draws the same weights: the norm is all that differs
        torch.testing.assert_close(normed.actor_network(batch.clone())["action"], plain.actor_network(batch.clone())["action"])
        first, norm = normed.qvalue_network.module.net[0], normed.qvalue_network.module.net[1]
        with normed.qvalue_network_params[0].to_module(normed.qvalue_network):  # the first of the twin critics
            features = norm(first(torch.cat([batch["action"], batch["observation"]], dim=-1)))
    torch.testing.assert_close(features.mean(-1), torch.zeros(1, 16), atol=1e-5, rtol=0)
    torch.testing.assert_close(features.var(-1, unbiased=False), torch.ones(1, 16), atol=1e-3, rtol=0)
    q_plain, q_normed = plain.value_loss(batch)[0], normed.value_loss(batch)[0]
    assert not torch.allclose(q_plain, q_normed)


def test_members_start_as_their_seeds_alone():
    alone, _ = make_population_loss(OptimConfig(), NET, [5], OBS, ACT)
    together, _ = make_population_loss(OptimConfig(), NET, [3, 5], OBS, ACT)
    for a, b in zip(alone.state_dict().values(), together.state_dict().values()):
        if a.dim() >= 3:  # member-stacked weights (members first, or after the twin critics' axis)
            axis = 0 if a.shape[0] == 1 else 1
            torch.testing.assert_close(a.select(axis, 0), b.select(axis, 1))
    # and different seeds start differently
    assert not torch.equal(together.actor_network_params.flatten_keys(".")["module.0.module.0.weight"][0],
                           together.actor_network_params.flatten_keys(".")["module.0.module.0.weight"][1])  # fmt: skip


def test_population_members_must_share_the_algorithm():
    a = TrainConfig(env=EnvConfig(seed=0))
    b = TrainConfig(env=EnvConfig(seed=1, task="no_racing"))
    check_population([a, b])  # environments may differ
    c = TrainConfig(optim=OptimConfig(batch_size=64))
    with pytest.raises(ValueError, match="member 0 has optim.batch_size=100, member 1 has 64"):
        check_population([a, c])


def test_population_env_gives_the_tasks_transitions():
    """Member 1's steps are those of its dm_control task alone, episode seeded as the population seeds it."""
    cfgs = [EnvConfig(task="cth_mincurve", simulator="kinematic", seed=s) for s in (2, 5)]
    env = make_population_env(cfgs, first_episodes=[0, 3])
    reference = tasks.load("cth_mincurve", simulator="kinematic", seed=5)
    td = env.reset()
    reseed(reference.task.random, np.random.SeedSequence([5, 3]))
    expected = policy_vector(reference.reset().observation)
    np.testing.assert_array_equal(td["observation"][1].numpy(), expected)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (25, 2, 1)).astype(np.float32)
    for action in actions:
        td["action"] = torch.from_numpy(action)
        td = env.step(td)
        step = reference.step(action[1])
        np.testing.assert_array_equal(td["next", "observation"][1].numpy(), policy_vector(step.observation))
        assert td["next", "reward"][1].item() == pytest.approx(step.reward)
        if step.last():
            break
        td = td["next"].exclude("reward", "done", "terminated", "truncated")
    check_env_specs(env)


def test_exploration_noise_kinds():
    white = ExplorationNoise("gaussian", 0.3, seeds=[0])
    ou = ExplorationNoise("ou", 0.3, seeds=[0], theta=0.15)
    held = ExplorationNoise("held", 0.3, seeds=[0], hold=4)
    for noise in (white, ou, held):
        noise.reset([0])
    draws = {name: np.array([n.sample()[0, 0] for _ in range(4000)]) for name, n in [("w", white), ("o", ou), ("h", held)]}
    for values in draws.values():  # one per-step scale for every kind
        assert values.std() == pytest.approx(0.3, rel=0.15)
    lag1 = {k: np.corrcoef(v[:-1], v[1:])[0, 1] for k, v in draws.items()}
    assert abs(lag1["w"]) < 0.1 and lag1["o"] > 0.75 and lag1["h"] > 0.6
    assert np.all(draws["h"][:4] == draws["h"][0]) and draws["h"][4] != draws["h"][3]
    again = ExplorationNoise("ou", 0.3, seeds=[0], theta=0.15)
    again.reset([0])
    assert [again.sample()[0, 0] for _ in range(5)] == pytest.approx(draws["o"][:5].tolist())


def test_a_spread_of_noise_scales_gives_each_episode_its_own_std_and_resumes_it():
    noise = ExplorationNoise("ou", 0.3, seeds=[0, 1], spread=True)
    stds = []
    for _ in range(200):
        noise.reset([0, 1])
        stds.append(noise.episode_std.copy())
    stds = np.array(stds)
    assert stds.min() >= 0 and stds.max() <= 0.3 and stds.std(axis=0) == pytest.approx([0.3 / 12 ** 0.5] * 2, rel=0.2)
    assert not np.allclose(stds[:, 0], stds[:, 1])  # each member draws its own
    calm = np.argmin(stds[-1])
    draws = np.array([noise.sample()[calm, 0] for _ in range(3000)])
    assert draws.std() == pytest.approx(stds[-1, calm], rel=0.2)  # the episode's std, not the largest
    resumed = ExplorationNoise("ou", 0.3, seeds=[0, 1], spread=True)
    resumed.load_member_state(calm, noise.member_state(calm))
    assert resumed.episode_std[calm] == noise.episode_std[calm]
    assert resumed.sample()[calm] == pytest.approx(noise.sample()[calm])
    # A checkpoint from before episode stds resumes at the fixed std.
    old = {key: value for key, value in noise.member_state(calm).items() if key != "std"}
    resumed.load_member_state(calm, old)
    assert resumed.episode_std[calm] == 0.3


def test_a_decaying_noise_shrinks_linearly_to_its_final_share_and_stays_there():
    noise = ExplorationNoise("ou", 0.3, seeds=[0], final=0.1, steps=1000)
    for step, std in ((0, 0.3), (500, 0.165), (1000, 0.03), (5000, 0.03)):
        noise.reset([0], step)
        assert noise.episode_std[0] == pytest.approx(std)
    draws = np.array([noise.sample()[0, 0] for _ in range(3000)])
    assert draws.std() == pytest.approx(0.03, rel=0.2)
    spread = ExplorationNoise("ou", 0.3, seeds=[0], spread=True, final=0.5, steps=100)
    tops = []
    for _ in range(100):
        spread.reset([0], 100)
        tops.append(spread.episode_std[0])
    assert 0.14 < max(tops) <= 0.15  # the spread draws below the decayed std


def test_replay_keeps_members_apart_and_round_trips():
    buffer = PopulationReplay(members=2, capacity=5, seed=0)
    for i in range(8):  # member 0 wraps its ring, member 1 keeps every other step
        step = TensorDict({"x": torch.tensor([[float(i)], [100.0 + i]])}, batch_size=[2])
        buffer.extend(step, keep=torch.tensor([True, i % 2 == 0]))
    assert buffer.sizes.tolist() == [5, 4]
    batch = buffer.sample(200)
    assert set(batch["x"][0].reshape(-1).tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}
    assert set(batch["x"][1].reshape(-1).tolist()) == {100.0, 102.0, 104.0, 106.0}
    copy = PopulationReplay(members=2, capacity=5, seed=0)
    for k in range(2):
        copy.load_member_state(k, buffer.member_state(k))
    copy.set_generator_state(buffer.generator_state())
    torch.testing.assert_close(copy.sample(50)["x"], buffer.sample(50)["x"])
    with pytest.raises(ValueError, match="every member needs a stored transition"):
        PopulationReplay(2, 5, 0).sample(3)


def test_mirrored_transitions_swap_sides_and_keep_their_rewards():
    order, signs = mirror_layout(6)  # speed, steering, pp_speed, pp_steering, two ranges
    observation = torch.tensor([0.5, 0.2, 0.6, -0.1, 0.3, 0.9]).expand(2, 400, 6)
    batch = TensorDict({"observation": observation.clone(), "action": torch.full((2, 400, 1), 0.25),
                        "next": {"observation": (observation + 0.01).clone(), "reward": torch.ones(2, 400, 1)}},
                       batch_size=[2, 400])
    mirrored = mirror_transitions(batch.clone(), 0.5, order, signs, torch.Generator().manual_seed(0))
    flipped = mirrored["action"][..., 0] < 0
    assert 0.4 < flipped.float().mean() < 0.6
    count = int(flipped.sum())
    torch.testing.assert_close(mirrored["observation"][flipped],
                               torch.tensor([0.5, -0.2, 0.6, 0.1, 0.9, 0.3]).expand(count, 6))
    torch.testing.assert_close(mirrored["next", "observation"][flipped][:, [1, 4]],
                               torch.tensor([-0.21, 0.91]).expand(count, 2))
    torch.testing.assert_close(mirrored["observation"][~flipped], observation[~flipped])
    torch.testing.assert_close(mirrored["next", "reward"], batch["next", "reward"])
    assert mirror_transitions(batch.clone(), 0.0, order, signs, torch.Generator())["action"].eq(0.25).all()
    with pytest.raises(ValueError, match="share must be in"):
        mirror_transitions(batch, 1.5, order, signs, torch.Generator())
    with pytest.raises(ValueError, match="mirror_share must be in"):
        TrainConfig(optim=OptimConfig(mirror_share=-0.1))


def _assert_resumes_exactly(config, folder, whole):
    """config(150) trained into folder and resumed to config(200) ends with whole's counters and losses, to the bit."""
    train_population([config(150)], [folder])
    train_population([config(200)], [folder], resume=True)
    resumed = checkpoint.load_checkpoint(checkpoint.checkpoint_path(folder, 200))
    assert resumed["counters"] == whole["counters"]
    for key, value in whole["loss"].items():
        torch.testing.assert_close(resumed["loss"][key], value, rtol=0, atol=0)


def test_the_search_warm_up_fills_the_replay_with_the_oracles_laps_in_the_kinematic_model_only(tmp_path):
    def config(steps):
        return TrainConfig(env=EnvConfig(track="oval_small", simulator="kinematic", num_beams=20,
                                         preset_changes={"lookahead": 1.75, "speed_scale": 0.85}),
                           collector=CollectorConfig(steps=steps, warmup_steps=80, warmup_policy="search"),
                           optim=OptimConfig(bc_weight=1.0, batch_size=32), logging=LoggingConfig(checkpoint_every=100))

    train_population([config(200)], [tmp_path / "run"])
    first = (tmp_path / "run" / "episodes.csv").read_text().splitlines()[1].split(",")
    assert first[5] == "1"  # its first episode, with obstacles, is a completed lap
    # The demonstrations the behaviour-cloning term clones are the warm-up's; a checkpoint keeps their count, so
    # a run cut after the warm-up resumes cloning the same ones, exactly.
    whole = checkpoint.load_checkpoint(checkpoint.checkpoint_path(tmp_path / "run", 200))
    assert whole["counters"]["demonstrations"] == 80
    _assert_resumes_exactly(config, tmp_path / "cut", whole)
    with pytest.raises(ValueError, match="not 'kinematic'"):
        TrainConfig(collector=CollectorConfig(warmup_policy="search"))


def test_the_behaviour_cloning_term_pulls_each_actor_to_its_demonstrations_actions():
    """With bc_weight the actors move to the demonstrations' actions on their observations; without, they do not."""
    demonstrations = _batch(2, n=64, seed=5)
    demonstrations["action"] = torch.tensor([0.6, -0.4]).reshape(2, 1, 1).expand(2, 64, ACT).clone()
    errors = {}
    for weight in (0.0, 10.0):
        loss, updater = make_population_loss(OptimConfig(), NET, [0, 1], OBS, ACT)
        actor_optim, critic_optim = make_optimizers(OptimConfig(), loss)
        for i in range(300):
            td3_update(_batch(2, seed=i), loss, critic_optim, actor_optim, updater, update_actor=True,
                       demonstrations=demonstrations, bc_weight=weight)
        with torch.no_grad():
            action = loss.actor_network(demonstrations.select("observation"))["action"]
        errors[weight] = (action - demonstrations["action"]).abs().amax((1, 2))
    assert bool((errors[10.0] < 0.1).all()), errors
    assert bool((errors[0.0] > 0.3).all()), errors


def test_demonstrations_keep_every_members_pairs_and_round_trip():
    demonstrations = Demonstrations(members=2)
    with pytest.raises(ValueError, match="no demonstrations"):
        demonstrations.sample(4, torch.Generator())
    for i in range(1500):  # past the first allocation, which doubles
        demonstrations.add(torch.tensor([[float(i)], [10_000.0 + i]]), torch.tensor([[i / 1500], [-i / 1500]]))
    batch = demonstrations.sample(3000, torch.Generator().manual_seed(0))
    assert batch.batch_size == torch.Size([2, 3000])
    observation = batch["observation"][..., 0]
    assert 0 <= observation[0].min() and observation[0].max() < 1500 and observation[1].min() >= 10_000
    torch.testing.assert_close(batch["action"][0, :, 0], observation[0] / 1500)  # each pair stays together
    restored = Demonstrations(members=2)
    restored.load_members([demonstrations.member_state(0), demonstrations.member_state(1)])
    assert len(restored) == 1500
    again = restored.sample(3000, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again["observation"], batch["observation"], rtol=0, atol=0)
    with pytest.raises(ValueError, match="same count"):
        restored.load_members([demonstrations.member_state(0), None])


def test_behaviour_cloning_needs_demonstrations_and_labels_need_the_kinematic_model():
    with pytest.raises(ValueError, match="warmup_policy 'search' with warmup_steps > 0"):
        TrainConfig(optim=OptimConfig(bc_weight=1.0))
    with pytest.raises(ValueError, match="label_every 10 labels demonstrations"):
        TrainConfig(env=EnvConfig(simulator="kinematic"), collector=CollectorConfig(label_every=10))
    with pytest.raises(ValueError, match="label_every 10 predicts with the kinematic model"):
        TrainConfig(collector=CollectorConfig(label_every=10), optim=OptimConfig(bc_weight=1.0))
    with pytest.raises(ValueError, match="label_every must be >= 0"):
        TrainConfig(collector=CollectorConfig(label_every=-1))
    with pytest.raises(ValueError, match="oracle_in_sight limits the search oracle's knowledge"):
        TrainConfig(collector=CollectorConfig(oracle_in_sight=True))
    with pytest.raises(ValueError, match="oracle_margin 0.1 is the search oracle's"):
        TrainConfig(collector=CollectorConfig(oracle_margin=0.1))
    with pytest.raises(ValueError, match=r"oracle_margin must be in \[0, 1\) m, got 1.5"):
        TrainConfig(collector=CollectorConfig(oracle_margin=1.5))


def test_the_oracle_labels_the_actors_own_states_and_a_cut_run_resumes_them_exactly(tmp_path):
    def config(steps):
        return TrainConfig(env=EnvConfig(track="oval_small", simulator="kinematic", num_beams=20, obstacles=True,
                                         preset_changes={"lookahead": 1.75, "speed_scale": 0.85}),
                           collector=CollectorConfig(steps=steps, warmup_steps=80, warmup_policy="actor",
                                                     label_every=20),
                           optim=OptimConfig(bc_weight=1.0, batch_size=32), logging=LoggingConfig(checkpoint_every=100))

    train_population([config(200)], [tmp_path / "run"])
    # Labels at steps 80, 100, ..., 180 of the actor's own driving: the run's states, the oracle's actions.
    replay = torch.load(checkpoint.replay_path(tmp_path / "run", 200), weights_only=True)
    labels = replay["demonstrations"]
    assert len(labels["observation"]) == 6
    torch.testing.assert_close(labels["observation"], replay["transitions"]["observation"][80:200:20], rtol=0, atol=0)
    assert set(labels["action"].reshape(-1).tolist()) <= {-1.0, -0.5, 0.0, 0.5, 1.0}
    whole = checkpoint.load_checkpoint(checkpoint.checkpoint_path(tmp_path / "run", 200))
    assert whole["counters"]["demonstrations"] == 6
    _assert_resumes_exactly(config, tmp_path / "cut", whole)


def test_two_updates_a_step_train_before_the_first_label_is_taken(tmp_path):
    """The first updates come on the warm-up's last step, the first label on the next: with two updates a step the
    first actor update finds no label yet and goes without the clone's loss instead of stopping the run."""
    config = TrainConfig(env=EnvConfig(track="oval_small", simulator="kinematic", num_beams=20, obstacles=True),
                         collector=CollectorConfig(steps=60, warmup_steps=40, warmup_policy="actor", label_every=10),
                         optim=OptimConfig(bc_weight=1.0, batch_size=16, updates_per_step=2),
                         logging=LoggingConfig(checkpoint_every=60))
    train_population([config], [tmp_path / "run"])
    whole = checkpoint.load_checkpoint(checkpoint.checkpoint_path(tmp_path / "run", 60))
    assert whole["counters"]["updates"] == 2 * 21 and whole["counters"]["demonstrations"] == 2


def test_the_fine_oracle_in_sight_labels_a_privileged_actor_s_states(tmp_path, monkeypatch):
    """teacher 'search_fine' with oracle_in_sight and a margin: each member's labeller is planners.search's
    search_fine_in_sight on its own task, planning with the grown body, and its labels are its finer corrections."""
    made = []

    def spy(name, env, margin):
        made.append((name, env, margin))
        return search.make_oracle(name, env, margin)

    monkeypatch.setattr(train_module, "make_oracle", spy)
    config = TrainConfig(env=EnvConfig(track="oval_small", simulator="kinematic", num_beams=20, obstacles=True,
                                       preset_changes={"lookahead": 1.75, "speed_scale": 0.85}),
                         collector=CollectorConfig(steps=120, warmup_steps=40, warmup_policy="actor", label_every=4,
                                                   teacher="search_fine", oracle_in_sight=True, oracle_margin=0.05),
                         network=NetworkConfig(hidden_sizes=(32, 32), privileged_actor=True),
                         optim=OptimConfig(bc_weight=1.0, batch_size=16), logging=LoggingConfig(checkpoint_every=120))
    train_population([config, dataclasses.replace(config, env=dataclasses.replace(config.env, seed=1))],
                     [tmp_path / "a", tmp_path / "b"])
    assert [(name, margin) for name, _, margin in made] == [("search_fine_in_sight", 0.05)] * 2
    assert made[0][1] is not made[1][1]
    labels = torch.load(checkpoint.replay_path(tmp_path / "a", 120), weights_only=True)["demonstrations"]
    assert len(labels["action"]) == 20
    assert set(labels["action"].reshape(-1).tolist()) <= set(search.FINE_CORRECTIONS)
    with pytest.raises(ValueError, match="collector.teacher must be one of search, search_fine, RUN_DIR:STEP or RUN_DIR:STEP\\+RUN_DIR:STEP\\+..., got 'serch'"):
        TrainConfig(collector=CollectorConfig(label_every=1, teacher="serch"), optim=OptimConfig(bc_weight=1.0))


def test_prioritized_replay_draws_by_priority_weights_by_chance_and_round_trips():
    buffer = PopulationReplay(members=2, capacity=4, seed=0, priority_alpha=1.0)
    for i in range(4):
        buffer.extend(TensorDict({"x": torch.tensor([[float(i)], [10.0 + i]])}, batch_size=[2]), keep=torch.tensor([True, True]))
    # Member 0: transition 2's |TD error| nine times the others'; member 1's all equal.
    errors = torch.tensor([[1.0, 1.0, 9.0, 1.0], [1.0, 1.0, 1.0, 1.0]]) - PRIORITY_EPS
    buffer.update_priorities(torch.arange(4).expand(2, 4), errors)
    batch = buffer.sample(6000, beta=1.0)
    x, weight = batch["x"][..., 0], batch["priority_weight"]
    assert abs((x[0] == 2.0).float().mean() - 0.75) < 0.03
    assert all(abs((x[1] == 10.0 + i).float().mean() - 0.25) < 0.03 for i in range(4))
    # (size P(i))**-beta over the largest: the drawn-often transition counts 1/9 of the others.
    torch.testing.assert_close(weight[0][x[0] == 2.0], torch.full_like(weight[0][x[0] == 2.0], 1 / 9))
    torch.testing.assert_close(weight[0][x[0] != 2.0], torch.ones_like(weight[0][x[0] != 2.0]))
    torch.testing.assert_close(weight[1], torch.ones_like(weight[1]))
    assert (batch["x"][0, :, 0] == batch["index"][0].float()).all()
    # A new transition enters at its member's largest priority so far, where it is written.
    buffer.extend(TensorDict({"x": torch.tensor([[4.0], [14.0]])}, batch_size=[2]), keep=torch.tensor([True, False]))
    assert buffer.priorities[0].tolist() == pytest.approx([9.0, 1.0, 9.0, 1.0])
    copy = PopulationReplay(members=2, capacity=4, seed=0, priority_alpha=1.0)
    for k in range(2):
        copy.load_member_state(k, buffer.member_state(k))
    copy.set_generator_state(buffer.generator_state())
    a, b = copy.sample(50, beta=0.5), buffer.sample(50, beta=0.5)
    for key in ("x", "index", "priority_weight"):
        torch.testing.assert_close(a[key], b[key])
    with pytest.raises(ValueError, match="priority_alpha must be in"):
        PopulationReplay(1, 4, 0, priority_alpha=1.5)


def test_priority_weights_scale_each_sample_s_critic_loss():
    """TD3Loss reads the replay's "priority_weight" key: a prioritized batch's losses are the weighted ones."""
    loss, _ = make_population_loss(OptimConfig(), NET, [0, 1], OBS, ACT)
    batch, weights = _batch(2), torch.rand(2, 16)
    torch.manual_seed(0)
    plain = loss.value_loss(batch)[0]
    batch["priority_weight"] = weights
    torch.manual_seed(0)
    torch.testing.assert_close(loss.value_loss(batch)[0], plain * weights)


def test_prioritized_population_resumes_exactly(tmp_path):
    whole, cut = [tmp_path / "whole" / str(k) for k in range(2)], [tmp_path / "cut" / str(k) for k in range(2)]
    # beta held at 1: an annealed one follows each call's --steps, as a longer resumed run does.
    train_population(_configs(80, priority_alpha=0.6, priority_beta=1.0), whole)
    train_population(_configs(40, priority_alpha=0.6, priority_beta=1.0), cut)
    train_population(_configs(80, priority_alpha=0.6, priority_beta=1.0), cut, resume=True)
    for a, b in zip(whole, cut):
        assert (a / "updates.csv").read_text() == (b / "updates.csv").read_text()
        state_a = torch.load(checkpoint.checkpoint_path(a, 80), weights_only=True)
        state_b = torch.load(checkpoint.checkpoint_path(b, 80), weights_only=True)
        for key, value in state_a["loss"].items():
            torch.testing.assert_close(state_b["loss"][key], value, rtol=0, atol=0)
        priorities = torch.load(checkpoint.replay_path(a, 80), weights_only=True)["priorities"]
        assert priorities.std() > 0  # the critics' TD errors reached the buffer
        torch.testing.assert_close(torch.load(checkpoint.replay_path(b, 80), weights_only=True)["priorities"], priorities)


def _configs(steps: int, seeds=(3, 4), **optim) -> list[TrainConfig]:
    return [
        TrainConfig(
            env=EnvConfig(task=task, simulator="kinematic", seed=seed),
            collector=CollectorConfig(steps=steps, warmup_steps=30, warmup_policy="actor"),
            network=NET,
            optim=OptimConfig(batch_size=16, exploration_kind="ou", exploration_noise=0.3, updates_per_step=2, **optim),
            logging=LoggingConfig(checkpoint_every=40, log_every=20, progress_bar=False),
        )
        for task, seed in zip(("cth_mincurve", "no_racing"), seeds)
    ]


def test_population_resumes_exactly_and_members_evaluate_as_runs(tmp_path):
    whole = [tmp_path / "whole" / str(k) for k in range(2)]
    cut = [tmp_path / "cut" / str(k) for k in range(2)]
    summaries = train_population(_configs(100), whole)
    train_population(_configs(50), cut)  # stops mid-episode: the running episode is replayed on resume
    train_population(_configs(100), cut, resume=True)
    assert [s["steps"] for s in summaries] == [100, 100]
    for a, b in zip(whole, cut):
        for name in ("episodes.csv", "updates.csv"):
            assert (a / name).read_text() == (b / name).read_text()
        state_a = torch.load(checkpoint.checkpoint_path(a, 100), weights_only=True)
        state_b = torch.load(checkpoint.checkpoint_path(b, 100), weights_only=True)
        for key, value in state_a["loss"].items():
            torch.testing.assert_close(state_b["loss"][key], value, rtol=0, atol=0)
        assert state_a["counters"] == state_b["counters"] and state_a["counters"]["updates"] == 2 * (100 - 30 + 1)
    # updates_per_step is what the run did: two critic updates per step once the warm-up is over.
    assert state_a["config"]["optim"]["updates_per_step"] == 2

    # A member's checkpoint evaluates as a single run's: its actor acts as the member did in the population.
    policy = checkpoint.load_policy(checkpoint.checkpoint_path(whole[1], 100))
    assert policy.meta["task"] == "no_racing"
    loss, _ = make_population_loss(OptimConfig(), NET, [0, 0], OBS, ACT)
    loss.load_state_dict({**loss.state_dict(), **_stacked(whole)})
    observation = {"speed": [0.3], "steering": [0.1], "pp_speed": [0.4], "pp_steering": [-0.2], "ranges": np.linspace(0.1, 1, 10)}
    vector = torch.from_numpy(policy_vector(observation)).expand(2, 1, OBS)
    with torch.no_grad():
        expected = loss.actor_network(TensorDict(observation=vector, batch_size=[2, 1]))["action"][1, 0]
    np.testing.assert_allclose(policy(observation), expected.numpy(), rtol=1e-5, atol=1e-6)


def _stacked(run_dirs):
    from f1tenth_mj.rl.ensemble import stack_loss_states

    return stack_loss_states([torch.load(checkpoint.checkpoint_path(d, 100), weights_only=True)["loss"] for d in run_dirs])


def test_a_population_resumes_only_from_one_step(tmp_path):
    dirs = [tmp_path / "a", tmp_path / "b"]
    train_population(_configs(40), dirs)
    checkpoint.checkpoint_path(dirs[1], 40).unlink()
    with pytest.raises(ValueError, match="no resumable checkpoint"):
        train_population(_configs(80), dirs, resume=True)


def test_a_member_with_a_damaged_newest_checkpoint_takes_the_population_back_a_step(tmp_path):
    dirs, whole = [tmp_path / "a", tmp_path / "b"], [tmp_path / "wa", tmp_path / "wb"]
    train_population(_configs(80), dirs)
    train_population(_configs(100), whole)
    damaged = checkpoint.checkpoint_path(dirs[1], 80)
    damaged.write_bytes(damaged.read_bytes()[:1000])  # cut mid-write
    train_population(_configs(100), dirs, resume=True)  # both members go back to step 40
    for a, b in zip(dirs, whole):
        assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()


def test_a_non_finite_loss_is_refused_before_any_parameter_moves():
    from f1tenth_mj.rl.train import NonFiniteLoss

    loss, updater = make_population_loss(OptimConfig(), NET, [0, 1], OBS, ACT)
    actor_optim, critic_optim = make_optimizers(OptimConfig(), loss)
    before = {k: v.clone() for k, v in loss.state_dict().items()}
    batch = _batch(2)
    batch["next", "reward"][1, 3] = float("nan")
    with pytest.raises(NonFiniteLoss, match=r"non-finite critic loss of member\(s\) \[1\]"):
        td3_update(batch, loss, critic_optim, actor_optim, updater, update_actor=True)
    for key, value in loss.state_dict().items():
        assert torch.equal(value, before[key]), key


def test_a_run_initialised_from_another_starts_with_each_members_networks(tmp_path):
    source = [tmp_path / "source" / task / f"seed_{seed}" for task, seed in (("cth_mincurve", 3), ("no_racing", 4))]
    train_population(_configs(40), source)
    tuned = [tmp_path / "tuned" / str(k) for k in range(2)]
    configs = [dataclasses.replace(c, collector=dataclasses.replace(c.collector, warmup_steps=100),
                                   network=dataclasses.replace(c.network, init_from=f"{tmp_path / 'source'}:40"))
               for c in _configs(20)]
    train_population(configs, tuned)  # all warm-up: no update moves the networks it started from
    for a, b in zip(source, tuned):
        started = torch.load(checkpoint.checkpoint_path(b, 20), weights_only=True)
        for key, value in torch.load(checkpoint.checkpoint_path(a, 40), weights_only=True)["loss"].items():
            torch.testing.assert_close(started["loss"][key], value, rtol=0, atol=0)
        assert started["counters"]["steps"] == 20 and started["config"]["network"]["init_from"].endswith(":40")
    with pytest.raises(ValueError, match="no checkpoint .*step_0000030.pt"):
        checkpoint.member_checkpoint(f"{tmp_path / 'source'}:30", "cth_mincurve", 3)
    with pytest.raises(ValueError, match="network.init_from must be RUN_DIR:STEP, got 'runs/a'"):
        TrainConfig.from_dict({"network": {"init_from": "runs/a"}})
