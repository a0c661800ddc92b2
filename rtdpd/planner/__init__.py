"""The RTDP planner of Section 2: transition tables, the two sweeps and their result."""

from rtdpd.planner.journey import JourneyResult, fly_receding_horizon
from rtdpd.planner.planner import Planner, course_environment, environment_from_config, reduced_model, split_distance
from rtdpd.planner.sweep import PlanResult, SweepMode, sweep
from rtdpd.planner.tables import Environment, Limits, SpeedGrid, TransitionTables, build_tables, transitions
from rtdpd.planner.validate import validate_config

__all__ = [
    "Environment",
    "JourneyResult",
    "Limits",
    "PlanResult",
    "Planner",
    "SpeedGrid",
    "SweepMode",
    "TransitionTables",
    "build_tables",
    "course_environment",
    "environment_from_config",
    "fly_receding_horizon",
    "reduced_model",
    "split_distance",
    "sweep",
    "transitions",
    "validate_config",
]
