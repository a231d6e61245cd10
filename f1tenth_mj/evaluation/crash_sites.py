"""Where finished evaluations' laps end: their crashes binned by how far round the lap they came, and the laps
that no agent completes, each with the square it ended at.

Episode n of evaluations with one track, simulator, obstacle setting and seed races the same squares (`paired`),
so a lap that every agent fails points at its layout rather than at the agents; binned along the lap, the crashes
show whether a few places on the track hold most of them. A failed lap's square is the one nearest where its
agents' crashes end, with the free width beside it on either side (`avoidability.side_gaps`): against the
obstacle rule's minimum gap, it says how tight a place the layout leaves.
"""

from __future__ import annotations

import numpy as np

from f1tenth_mj.evaluation.avoidability import side_gaps
from f1tenth_mj.evaluation.benchmark import Evaluator, Setup
from f1tenth_mj.evaluation.paired import check_same_laps
from f1tenth_mj.evaluation.results import read_finished


def crash_sites(folders, bins: int = 20) -> dict:
    """The crashes (every lap that ends short of a lap: timeouts too) of every agent of the finished evaluations
    `folders` (which must race the same laps) in `bins` equal stretches of the lap, and the laps every agent fails
    with the square each ended at."""
    if bins < 1:
        raise ValueError(f"bins must be at least 1, got {bins}")
    if not folders:
        raise ValueError("crash_sites needs at least one evaluation folder")
    first, laps_by_agent = None, []
    for folder in folders:
        request, episodes = read_finished(folder)
        first = first or request
        check_same_laps(folders[0], first, folder, request)
        if not request.get("obstacles"):
            raise ValueError(f"{folder} raced without obstacles: there are no squares to end at")
        laps_by_agent += [{e.episode: e for e in laps} for laps in episodes.values()]
    shared = sorted(set.intersection(*(set(laps) for laps in laps_by_agent)))
    crashes = [laps[n] for laps in laps_by_agent for n in shared if laps[n].outcome != "completed"]
    counts, edges = np.histogram(np.clip([e.progress for e in crashes], 0.0, 1.0), bins=bins, range=(0.0, 1.0))
    failed = [n for n in shared if all(laps[n].outcome != "completed" for laps in laps_by_agent)]
    evaluator = _evaluator(first) if failed else None
    return {
        "folders": [str(folder) for folder in folders],
        "agents": len(laps_by_agent),
        "laps": len(shared),
        "crashes": len(crashes),
        "bins": [{"from": round(float(lo), 4), "to": round(float(hi), 4), "crashes": int(count),
                  "share": round(int(count) / max(len(crashes), 1), 4)}
                 for lo, hi, count in zip(edges[:-1], edges[1:], counts)],
        "failed_by_all": [_failed_lap(evaluator, n, [laps[n] for laps in laps_by_agent]) for n in failed],
    }  # fmt: skip


def _evaluator(request: dict) -> Evaluator:
    """The task of the request's first agent, built to draw its laps' squares."""
    preset_changes = tuple(sorted((request.get("preset_changes") or {}).items()))
    return Evaluator(Setup(request["agents"][0], request["track"], request["simulator"], True, request["seed"],
                           preset=request.get("preset"), preset_changes=preset_changes))


def _failed_lap(evaluator: Evaluator, index: int, episodes) -> dict:
    """Lap `index`, failed by every agent (`episodes`): where round the lap its crashes end (median), and the square
    nearest their median crash point: where round the lap it lies, its offset from the center line (left positive)
    and the free width beside it on the side the crashes came and on the other."""
    track, size = evaluator.course.track, evaluator.config.obstacle_size
    squares = np.asarray(evaluator.obstacles(index)).reshape(-1, 3)
    crash = np.median([[e.x, e.y] for e in episodes], axis=0)
    row = {"episode": index, "progress": round(float(np.median([e.progress for e in episodes])), 4),
           "outcomes": sorted({e.outcome for e in episodes})}
    if not len(squares):
        return row
    square = squares[int(np.argmin(np.hypot(*(squares[:, :2] - crash).T)))]
    start = float(track.centerline.project(np.asarray(evaluator.env.task.start_pose[:2], float)).s)
    at = track.centerline.project(square[:2])
    taken, other = side_gaps(evaluator.course, square, size, crash)
    row["square"] = {"progress": round((float(at.s) - start) % track.length / track.length, 4),
                     "offset": round(float(at.offset), 3), "gap_taken": round(float(taken), 3),
                     "gap_other": round(float(other), 3)}  # fmt: skip
    return row
