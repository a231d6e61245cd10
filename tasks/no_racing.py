"""The baseline: no racing reward, only the crash and lap terminal rewards."""

from dm_control.utils import containers

from f1tenth_mj import envs, rewards

SUITE = containers.TaggedTasks()


@SUITE.add("baseline")
def no_racing(**options):
    """r_racing = 0."""
    return envs.make_environment(rewards.no_racing, reference="centerline", **options)
