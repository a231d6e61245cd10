"""Position-based reward: progress along a reference line, scaled by its length."""

from dm_control.utils import containers

from f1tenth_mj import envs, rewards

SUITE = containers.TaggedTasks()


@SUITE.add("position", "centerline")
def distance_centerline(**options):
    """r_racing = beta_distance ds / s_total along the track's center line."""
    return envs.make_environment(rewards.distance, reference="centerline", **options)


@SUITE.add("position", "mincurve")
def distance_mincurve(**options):
    """r_racing = beta_distance ds / s_total along the minimum-curvature racing line."""
    return envs.make_environment(rewards.distance, reference="mincurve", **options)
