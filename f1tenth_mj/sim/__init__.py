"""Simulators of one car on one track, behind one interface (`base.Simulator`)."""

from __future__ import annotations

from f1tenth_mj.sim.base import SimConfig, SimState, Simulator
from f1tenth_mj.vehicle import VehicleParams

SIMULATORS = ("mujoco", "kinematic")
"""Names make_simulator accepts."""


def make_simulator(name: str, track, params: VehicleParams | None = None, config: SimConfig | None = None) -> Simulator:
    """The simulator called name ("mujoco": the MuJoCo Ackermann car, "kinematic": the paper's bicycle model) on track."""
    # Imported here so that each simulator loads only what it needs.
    if name == "mujoco":
        from f1tenth_mj.sim.mujoco_sim import MujocoSim

        return MujocoSim(track, params, config)
    if name == "kinematic":
        from f1tenth_mj.sim.kinematic import KinematicSim

        return KinematicSim(track, params, config)
    raise ValueError(f"unknown simulator {name!r}; valid names: {', '.join(SIMULATORS)}")


__all__ = ["SIMULATORS", "SimConfig", "SimState", "Simulator", "make_simulator"]
