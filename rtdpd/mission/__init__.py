"""Mission logic with no I/O: telemetry samples in, velocity set-points and events out."""

from rtdpd.mission.telemetry import GuardSettings, Rejection, TelemetryGuard
from rtdpd.mission.transport import (
    BoundariesPassed,
    Event,
    MissionSettings,
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    StepResult,
    TelemetryRejected,
    TransportMission,
    WindLearned,
)
from rtdpd.mission.types import Sample, Setpoint

__all__ = [
    "BoundariesPassed",
    "Event",
    "GuardSettings",
    "MissionSettings",
    "Phase",
    "PhaseChanged",
    "PlanFailed",
    "Rejection",
    "Replanned",
    "Sample",
    "Setpoint",
    "StepResult",
    "TelemetryGuard",
    "TelemetryRejected",
    "TransportMission",
    "WindLearned",
]
