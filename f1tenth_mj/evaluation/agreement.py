"""How closely a trained agent follows the search oracle on its own laps, DAgger's check of a pupil: the oracle
(`planners.search`) labels every decision of the agent's deterministic driving, and the labels are compared with
the agent's actions where the oracle corrects the path follower and where it leaves it alone."""

from __future__ import annotations

import numpy as np

from f1tenth_mj.planners.search import make_oracle


def oracle_agreement(evaluator, laps: int, teacher: str = "search") -> dict[str, float | int]:
    """Episodes 0..laps-1 of a benchmark evaluation (`benchmark.Evaluator`) with every decision labelled by the
    oracle `teacher` (one of planners.search.ORACLES): the laps completed, the share of decisions the oracle
    corrects, the share of those the agent takes to the same side, the agent's mean distance to the oracle's action
    on them, and the agent's mean |action| where the oracle corrects nothing."""
    oracle = make_oracle(teacher, evaluator.env)
    agent, pairs = evaluator.policy, []

    def labelled(observation):
        action = agent(observation)
        pairs.append((float(action[0]), float(oracle(observation)[0])))
        return action

    evaluator.policy = labelled
    try:
        completed = sum(evaluator.episode(index).outcome == "completed" for index in range(laps))
    finally:
        evaluator.policy = agent
    action, label = np.array(pairs).T
    corrects = label != 0
    return {
        "laps": laps,
        "completed": int(completed),
        "decisions": len(pairs),
        "oracle_corrects": _mean(corrects),
        "same_side": _mean(np.sign(action[corrects]) == np.sign(label[corrects])),
        "distance_where_correcting": _mean(np.abs(action - label)[corrects]),
        "action_where_not": _mean(np.abs(action[~corrects])),
    }


def _mean(values: np.ndarray) -> float:
    """The mean to 4 places; NaN for no values."""
    return round(float(values.mean()), 4) if len(values) else float("nan")
