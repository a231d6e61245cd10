"""A learning smoke test that can fail: a short training run must beat pure pursuit alone with obstacles."""

import numpy as np

import tasks
from f1tenth_mj.evaluation.paper_agents import run_laps, summary
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, OptimConfig, TrainConfig
from f1tenth_mj.rl.train import train_population

STEPS, LAPS, SEEDS = 2500, 30, (0, 1, 2)


def test_a_short_training_run_beats_pure_pursuit_with_obstacles(tmp_path):
    """In the paper code's environment the obstacles sit on the racing line, so pure pursuit alone (action 0)
    hits nearly all of them; agents must learn to steer round them, from their range readings, within 2,500
    steps (with the exploration that learns: Ornstein-Uhlenbeck noise, actor warm-up). Three seeds train as one
    population and two of them must clear the bar: a single seed can fail to learn in so short a run (seed 0 did
    after its racing line moved by 5 mm)."""
    configs = [
        TrainConfig(
            env=EnvConfig(task="cth_mincurve", track="oval_small", simulator="kinematic", seed=seed, preset="paper_code"),
            collector=CollectorConfig(steps=STEPS, warmup_steps=500, warmup_policy="actor"),
            optim=OptimConfig(exploration_kind="ou", exploration_noise=0.3),
            logging=LoggingConfig(checkpoint_every=STEPS, progress_bar=False),
        )
        for seed in SEEDS
    ]
    runs = [tmp_path / f"seed_{seed}" for seed in SEEDS]
    train_population(configs, runs)

    def laps(agent):
        # Evaluation laps start on the start line (training's too here) with their own seed's obstacles.
        env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", seed=123, preset="paper_code")
        return summary(run_laps(env, agent, LAPS))

    pure_pursuit = laps(lambda observation: np.zeros(1, np.float32))
    trained = [laps(checkpoint.load_policy(checkpoint.checkpoint_path(run, STEPS))) for run in runs]
    beating = [t["completion"] >= pure_pursuit["completion"] + 30 for t in trained]
    assert sum(beating) >= 2, ([t["completion"] for t in trained], pure_pursuit["completion"])
