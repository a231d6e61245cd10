"""The protocol on a local two-CPU Ray cluster: the same results as the local engine, a rerun that submits
nothing, and a resume from what the driver holds. Skipped when ray is not installed."""

import dataclasses
import os
import shutil
import tempfile

import pytest

from f1tenth_mj.assets import TRACKS_DIR
from f1tenth_mj.experiments import Protocol, reproduce
from f1tenth_mj.rl import checkpoint

ray = pytest.importorskip("ray")

RUN = "runs/kinematic/cth_mincurve/seed0"


@pytest.fixture(scope="module")
def cluster():
    # Ray's socket paths must stay under 107 bytes: a pytest tmp_path is too long. Never `ray stop` here: it
    # would stop every Ray process on the machine.
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    env = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}  # a private cluster: no token in ~/.ray
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    ray.init(num_cpus=2, _temp_dir=temp, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
    for key, value in saved.items():
        os.environ.pop(key) if value is None else os.environ.__setitem__(key, value)
    shutil.rmtree(temp, ignore_errors=True)


def results(folder) -> dict:
    """What a protocol produced: the training logs and every evaluated episode."""
    return {p.relative_to(folder): p.read_text() for p in sorted(folder.rglob("*"))
            if p.name in ("episodes.csv", "episodes.json")}


def test_protocol_on_ray_resumes_and_equals_the_local_engine(cluster, tmp_path):
    # A map path, so the map travels to the workers (it lives outside the results folder).
    protocol = Protocol(track=str(TRACKS_DIR / "oval_small" / "map.yaml"), tasks=("cth_mincurve",), seeds=(0, 1),
                        simulators=("kinematic",), steps=100, warmup_steps=50, laps_no_obstacles=1,
                        laps_obstacles=2, workers=1)
    on_ray, local, lines = tmp_path / "ray", tmp_path / "local", []
    reproduce(protocol, on_ray, log=lambda _: None, engine="ray")
    first = checkpoint.checkpoint_steps(on_ray / RUN)

    reproduce(protocol, on_ray, log=lines.append, engine="ray")
    assert "[train] 2 of 2 runs finished, 0 to train" in lines
    assert any(line.endswith(" 0 episodes to run in 0 units") for line in lines)

    longer, lines = dataclasses.replace(protocol, steps=200), []
    reproduce(longer, on_ray, log=lines.append, engine="ray")
    assert "[train] 0 of 2 runs finished, 2 to train" in lines
    steps = checkpoint.checkpoint_steps(on_ray / RUN)
    assert steps[0] == first[-1] and steps[-1] >= 200  # resumed from the checkpoint the driver held

    # A resumed run continues exactly as an uninterrupted one: the local engine trains straight to 200.
    reproduce(longer, local, log=lambda _: None, engine="local")
    assert results(on_ray) == results(local)
