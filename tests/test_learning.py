"""A learning smoke test that can fail: a short training run must beat pure pursuit alone with obstacles."""

import numpy as np

import tasks
from f1tenth_mj.evaluation.paper_agents import run_laps, summary
from f1tenth_mj.rl import checkpoint
from f1tenth_mj.rl.config import CollectorConfig, EnvConfig, LoggingConfig, OptimConfig, TrainConfig
from f1tenth_mj.rl.train import train

STEPS, LAPS = 2500, 30


def test_a_short_training_run_beats_pure_pursuit_with_obstacles(tmp_path):
    """In the paper code's environment the obstacles sit on the racing line, so pure pursuit alone (action 0)
    hits nearly all of them; the agent must learn to steer round them, from its range readings, within 2,500
    steps (with the exploration that learns: Ornstein-Uhlenbeck noise, actor warm-up)."""
    config = TrainConfig(
        env=EnvConfig(task="cth_mincurve", track="oval_small", simulator="kinematic", seed=0, preset="paper_code"),
        collector=CollectorConfig(steps=STEPS, warmup_steps=500, warmup_policy="actor"),
        optim=OptimConfig(exploration_kind="ou", exploration_noise=0.3),
        logging=LoggingConfig(checkpoint_every=STEPS, progress_bar=False),
    )
    train(config, tmp_path)
    policy = checkpoint.load_policy(checkpoint.checkpoint_path(tmp_path, STEPS))

    def laps(agent):
        # Evaluation laps start on the start line (training's too here) with their own seed's obstacles.
        env = tasks.load("cth_mincurve", track="oval_small", simulator="kinematic", seed=123, preset="paper_code")
        return summary(run_laps(env, agent, LAPS))

    pure_pursuit = laps(lambda observation: np.zeros(1, np.float32))
    trained = laps(policy)
    assert trained["completion"] >= pure_pursuit["completion"] + 30, (trained, pure_pursuit)
