"""Mission logic with no I/O: telemetry samples in, velocity set-points and events out."""

from rtdpd.mission.transport import (
    BoundariesPassed,
    Event,
    MissionSettings,
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    Sample,
    Setpoint,
    StepResult,
    TelemetryRejected,
    TransportMission,
)

__all__ = [
    "BoundariesPassed",
    "Event",
    "MissionSettings",
    "Phase",
    "PhaseChanged",
    "PlanFailed",
    "Replanned",
    "Sample",
    "Setpoint",
    "StepResult",
    "TelemetryRejected",
    "TransportMission",
]
