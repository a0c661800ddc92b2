"""The 6-DOF hex-rotor simulator (Eqs. 8-13, Section 3.1) and closed-loop transports."""

from rtdpd.sim.hexrotor import Environment6Dof, HexParams, Hexrotor
from rtdpd.sim.run import LOG_COLUMNS, GoalChange, SimResult, SimulationError, simulate_transport

__all__ = [
    "LOG_COLUMNS",
    "Environment6Dof",
    "GoalChange",
    "HexParams",
    "Hexrotor",
    "SimResult",
    "SimulationError",
    "simulate_transport",
]
