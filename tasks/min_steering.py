"""Action-based reward: penalise the magnitude of the steering reference."""

from dm_control.utils import containers

from f1tenth_mj import envs, rewards

SUITE = containers.TaggedTasks()


@SUITE.add("action")
def min_steering(**options):
    """r_racing = -beta_steering |delta_ref| / delta_max."""
    return envs.make_environment(rewards.min_steering, reference="centerline", **options)
