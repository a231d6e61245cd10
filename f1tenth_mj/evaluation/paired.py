"""Whether two finished evaluations differ, lap by lap.

Episode n of every evaluation with one track, simulator, obstacle setting and seed races the same squares
(`envs.reseed`), so two agents can be compared on the laps they share: the laps only one of them completes decide,
by McNemar's exact test (a binomial test of those laps at one half). Pairing takes away what the layouts alone
explain, which the spread of two completion rates over 1000 laps (about 0.7 points each at 95 %) does not.
"""

from __future__ import annotations

from scipy import stats

from f1tenth_mj.evaluation.results import read_finished

SHARED = ("track", "simulator", "obstacles", "seed", "laps")
"""What two evaluations must share for their episode n to race the same squares."""


def check_same_laps(folder_a, request_a: dict, folder_b, request_b: dict) -> None:
    """Refuses, naming both folders and the first setting of SHARED they differ in, two evaluations (their
    requests) whose episode n does not race the same squares."""
    for key in SHARED:
        if request_a.get(key) != request_b.get(key):
            raise ValueError(f"{folder_a} and {folder_b} race different laps: {key} {request_a.get(key)!r} "
                             f"against {request_b.get(key)!r}")


def paired_completion(folder_a, folder_b) -> dict:
    """A's and B's completion on the laps they share, the k-th agent of each paired (lap n against lap n), the
    laps only one completes, and McNemar's exact two-sided p-value of a difference."""
    request_a, episodes_a = read_finished(folder_a)
    request_b, episodes_b = read_finished(folder_b)
    check_same_laps(folder_a, request_a, folder_b, request_b)
    if len(episodes_a) != len(episodes_b):
        raise ValueError(f"{folder_a} holds {len(episodes_a)} agents and {folder_b} {len(episodes_b)}: "
                         "pairing takes the k-th agent of each")
    pairs = []
    for laps_a, laps_b in zip(episodes_a.values(), episodes_b.values()):
        by_index = {e.episode: e for e in laps_b}
        pairs += [(a, by_index[a.episode]) for a in laps_a if a.episode in by_index]
    if not pairs:
        raise ValueError(f"{folder_a} and {folder_b} share no lap")
    done_a = [a.outcome == "completed" for a, _ in pairs]
    done_b = [b.outcome == "completed" for _, b in pairs]
    only_a = sum(x and not y for x, y in zip(done_a, done_b))
    only_b = sum(y and not x for x, y in zip(done_a, done_b))
    discordant = only_a + only_b
    return {
        "a": str(folder_a),
        "b": str(folder_b),
        "laps": len(pairs),
        "completion_a": round(sum(done_a) / len(pairs), 4),
        "completion_b": round(sum(done_b) / len(pairs), 4),
        "only_a": only_a,
        "only_b": only_b,
        "p_value": float(stats.binomtest(only_b, discordant, 0.5).pvalue) if discordant else 1.0,
        "same_squares": all(a.num_obstacles == b.num_obstacles for a, b in pairs),
    }
