"""The results README states only what the runs made: no video that was not rendered, no 0% "highest completion"."""

from f1tenth_mj.experiments import Protocol, results_readme

TASKS = ("cth_mincurve", "no_racing")


def _summary(complete: tuple[float, float], video: bool) -> dict:
    rows = [{"Vehicle/Reward Name": name, "Avg. time (s)": 8.0 if done else None, "% Complete": done}
            for name, done in zip(("CTH (min. curve line)", "No Racing Reward"), complete)]
    summary = {"tables": {"kinematic_benchmark2": rows}}
    if video:
        summary["video"] = {"file": "best_agent.mp4", "task": "cth_mincurve", "simulator": "kinematic", "seed": 0}
    return summary


def test_no_video_and_no_highest_completion_when_no_agent_completes_a_lap():
    text = results_readme(Protocol(track="oval_small", tasks=TASKS), _summary((0.0, 0.0), video=False))
    assert "best_agent.mp4" not in text
    assert "- Highest completion: none, no agent completes a lap" in text
    assert "(0.0%)" not in text


def test_the_video_and_the_safest_agent_are_named_when_they_exist():
    text = results_readme(Protocol(track="oval_small", tasks=TASKS), _summary((16.0, 10.0), video=True))
    assert "video: `best_agent.mp4`" in text
    assert "- Highest completion: CTH (min. curve line) (16.0%)" in text


def test_the_papers_claims_are_judged_from_the_numbers():
    rows = [{"Vehicle/Reward Name": name, "Avg. time (s)": time, "% Complete": done}
            for name, time, done in (("Reference Path Follower", 7.0, 100.0), ("CTH (min. curve line)", 8.0, 100.0),
                                     ("No Racing Reward", 9.0, 100.0), ("Minimum steering", 8.5, 100.0))]
    tasks = ("cth_mincurve", "no_racing", "min_steering")
    summary = {"tables": {"kinematic_benchmark1": rows, "kinematic_benchmark2": rows[1:]}}
    text = results_readme(Protocol(track="oval_small", tasks=tasks), summary)
    assert "- Every racing reward laps faster than no racing reward: yes" in text
    assert "- Minimum steering is the slowest racing reward: yes" in text
    assert "- The path follower alone laps faster than every trained agent: yes" in text
    assert "- No racing reward crashes least (completes the most laps): yes" in text  # a tie is no more crashes
