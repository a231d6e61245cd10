"""Velocity-based reward: cross-track and heading error against a reference line."""

from dm_control.utils import containers

from f1tenth_mj import envs, rewards

SUITE = containers.TaggedTasks()


@SUITE.add("velocity", "centerline")
def cth_centerline(**options):
    """r_racing = beta_heading V cos(theta) / V_max - beta_cross_track d_c / width, on the center line."""
    return envs.make_environment(rewards.cross_track_heading, reference="centerline", **options)


@SUITE.add("velocity", "mincurve")
def cth_mincurve(**options):
    """r_racing = beta_heading V cos(theta) / V_max - beta_cross_track d_c / width, on the racing line."""
    return envs.make_environment(rewards.cross_track_heading, reference="mincurve", **options)
