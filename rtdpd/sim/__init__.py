"""The 6-DOF multirotor simulator (Eqs. 8-13, Section 3.1) and closed-loop transports."""

from rtdpd.sim.multirotor import Environment6Dof, Multirotor, MultirotorParams
from rtdpd.sim.run import LOG_COLUMNS, GoalChange, SimResult, SimulationError, simulate_transport

__all__ = [
    "LOG_COLUMNS",
    "Environment6Dof",
    "GoalChange",
    "Multirotor",
    "MultirotorParams",
    "SimResult",
    "SimulationError",
    "simulate_transport",
]
