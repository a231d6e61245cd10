"""Real-time factors of the simulators: simulated seconds per wall-clock second, one core, no rendering.

Each simulator drives a scripted car (the planners' pure pursuit of the center line at a constant speed)
with the paper's 10 beams read at the planner rate (10 Hz), and with a 1080-beam, 270-degree LiDAR
scanning at 40 Hz; the batched kinematic model drives 1024 cars at once with 10 beams (the same pursuit,
vectorised). A car that crashes is put back at the start. Real-time factors are measured on the wall
clock, and also on this process's CPU time (`*_cpu` keys), which a machine busy with other work inflates
less; beside each figure, the machine's 1-minute load average when it was measured (`loads`). The last
line printed is a JSON summary; --readme also saves it (results/speed/simulators.json) and writes the
README's speed table from the saved summaries (f1tenth_mj/speed_table.py).

    python scripts/bench.py [--track NAME_OR_YAML] [--seconds 20] [--cars 1024] [--readme README.md]
"""

from __future__ import annotations

import os

# One core: numpy's and MuJoCo's thread pools would otherwise spread the work.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from f1tenth_mj.assets import builtin_tracks  # noqa: E402
from f1tenth_mj.cli import HelpFormatter  # noqa: E402
from f1tenth_mj.plan.raceline import Raceline  # noqa: E402
from f1tenth_mj.planners.pure_pursuit import LOOKAHEAD, PurePursuit  # noqa: E402
from f1tenth_mj.readme import replace_block  # noqa: E402
from f1tenth_mj.sim import make_simulator  # noqa: E402
from f1tenth_mj.sim.base import SimConfig  # noqa: E402
from f1tenth_mj.sim.kinematic import BatchedKinematic  # noqa: E402
from f1tenth_mj.speed_table import load_summaries, save_summary, speed_table  # noqa: E402
from f1tenth_mj.track import load_track  # noqa: E402
from f1tenth_mj.vehicle import VehicleParams  # noqa: E402

PORTO = Path(__file__).resolve().parents[2] / "shared" / "maps" / "porto" / "porto.yaml"
SPEED = 3.0
"""Speed reference of the scripted driver (m/s)."""
# Control steps per scan of the 40 Hz LiDAR at the 100 Hz control rate: 2.5 on average.
LIDAR_STEPS = (2, 3)


def paper_config() -> SimConfig:
    """The paper's 10 beams over the 180 degrees in front."""
    return SimConfig()


def lidar_config() -> SimConfig:
    """A Hokuyo UST-10LX: 1080 beams over 270 degrees."""
    return SimConfig(num_beams=1080, fov=1.5 * np.pi)


def follow(track, pose, s, wheelbase: float):
    """Steering of many cars (PurePursuit's law, vectorised) towards the center line LOOKAHEAD ahead of their projections s."""
    target = track.centerline.point_at(np.asarray(s) + LOOKAHEAD)
    delta = target - np.asarray(pose)[..., :2]
    alpha = np.arctan2(delta[..., 1], delta[..., 0]) - np.asarray(pose)[..., 2]
    return np.arctan(2 * wheelbase * np.sin(alpha) / np.hypot(delta[..., 0], delta[..., 1]))


def single_rtf(name: str, track, config: SimConfig, seconds: float, scan_steps) -> dict:
    """Real-time factor of one simulator: the driver decides every planner step, scans come every scan_steps."""
    params = VehicleParams()
    sim = make_simulator(name, track, params, config)
    line = track.centerline
    driver = PurePursuit(Raceline(line, np.full(len(line), SPEED), np.zeros(len(line))), params.wheelbase,
                         max_steering=params.max_steering)
    state = sim.reset()
    crashes, simulated = 0, 0.0
    start, cpu = time.perf_counter(), time.process_time()
    while simulated + state.time < seconds:
        speed, steering = driver(state)
        for n in scan_steps:
            state = sim.step(speed, steering, n)
        if state.crashed or state.physics_failure:
            crashes += 1
            simulated += state.time
            state = sim.reset()
    simulated += state.time
    return _result(simulated, time.perf_counter() - start, time.process_time() - cpu, crashes)


def _result(simulated: float, wall: float, cpu: float, crashes: int) -> dict:
    return {"rtf": simulated / wall, "rtf_cpu": simulated / cpu, "simulated_s": simulated, "wall_s": wall,
            "crashes": crashes}


def batched_rtf(track, n_cars: int, seconds: float) -> dict:
    """Real-time factor (car-seconds per wall second) of the batched kinematic model with the paper's 10 beams."""
    params, config = VehicleParams(), paper_config()
    batch = BatchedKinematic(track, n_cars, params, config)
    # Cars spread along the track, each facing the driving direction.
    s = np.linspace(0, track.length, n_cars, endpoint=False)
    starts = np.column_stack([track.centerline.point_at(s), track.centerline.heading_at(s)])
    state = batch.reset(starts)
    crashes, simulated = 0, 0.0
    start, cpu = time.perf_counter(), time.process_time()
    while simulated + state.time.sum() < seconds * n_cars:
        steering = follow(track, state.pose, state.s, params.wheelbase)
        state = batch.step(np.full(n_cars, SPEED), steering, config.planner_every)
        stopped = np.flatnonzero(state.crashed | state.physics_failure)
        if len(stopped):
            crashes += len(stopped)
            simulated += state.time[stopped].sum()
            state = batch.reset(starts[stopped], cars=stopped)
    simulated += state.time.sum()
    return _result(simulated, time.perf_counter() - start, time.process_time() - cpu, crashes)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    parser.add_argument("--track", default=None,
                        help="built-in track name or map YAML (default: the first built-in track, else Porto)")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    parser.add_argument("--cars", type=int, default=1024, help="cars of the batched kinematic model")
    parser.add_argument("--simulators", nargs="+", default=["mujoco", "kinematic"], help="simulators to measure")
    parser.add_argument("--readme", type=Path, default=None,
                        help="save the summary in results/speed/ and write the speed table into this Markdown file")
    args = parser.parse_args()
    if args.seconds <= 0 or args.cars < 1:
        parser.error(f"--seconds must be positive and --cars at least 1, got {args.seconds} and {args.cars}")
    if args.readme is not None and not args.readme.is_file():
        parser.error(f"--readme {args.readme} is not a file")

    name = args.track or (builtin_tracks()[0] if builtin_tracks() else str(PORTO))
    track = load_track(name)
    print(f"track {track.name}: {track.length:.1f} m, {args.seconds:g} simulated s per measurement")
    loads = {}
    summary = {"benchmark": "simulators", "track": track.name, "load_average": round(os.getloadavg()[0], 2),
               "loads": loads, "cpus": os.cpu_count(), "cars": args.cars, "command": shlex.join(["python", "scripts/bench.py", *sys.argv[1:]]),
               "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}
    paper_steps = (paper_config().planner_every,)
    lidar_steps = LIDAR_STEPS * (paper_config().planner_every // sum(LIDAR_STEPS))
    for sim in args.simulators:
        for key, config, steps, label in ((f"{sim}_rtf_10", paper_config(), paper_steps, "10 beams at 10 Hz"),
                                          (f"{sim}_rtf_1080", lidar_config(), lidar_steps, "1080 beams at 40 Hz")):
            loads[key] = round(os.getloadavg()[0], 2)
            try:
                result = single_rtf(sim, track, config, args.seconds, steps)
            except Exception as error:  # a simulator still being written must not hide the others' numbers
                print(f"{sim:10s} {label:22s} failed: {error!r}")
                summary[key] = None
                continue
            print(f"{sim:10s} {label:22s} RTF {result['rtf']:8.1f} (CPU {result['rtf_cpu']:8.1f})  "
                  f"{result['simulated_s']:.1f} s in {result['wall_s']:.2f} s, {result['crashes']} crashes, "
                  f"load {loads[key]:.2f}")
            summary[key] = round(result["rtf"], 1)
            summary[f"{key}_cpu"] = round(result["rtf_cpu"], 1)
    if "kinematic" in args.simulators:
        loads["kinematic_batched_rtf_10"] = round(os.getloadavg()[0], 2)
        result = batched_rtf(track, args.cars, args.seconds)
        print(f"kinematic  batched x{args.cars:<5d} 10 beams RTF {result['rtf']:8.0f} (CPU {result['rtf_cpu']:8.0f})  "
              f"{result['simulated_s']:.0f} car-s in {result['wall_s']:.2f} s, {result['crashes']} crashes, "
              f"load {loads['kinematic_batched_rtf_10']:.2f}")
        summary["kinematic_batched_rtf_10"] = round(result["rtf"])
        summary["kinematic_batched_rtf_10_cpu"] = round(result["rtf_cpu"])
    if args.readme is not None:
        print(f"saved {save_summary(summary)}")
        replace_block(args.readme, "bench", speed_table(load_summaries()))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
