"""Mission logic with no I/O: telemetry samples in, velocity set-points and events out.

A mission is a :class:`FlightPlan` (plan.py: take-off, transport legs, drops, hand-back) flown
by one :class:`PlanStepper` (stepper.py, its currency in stepper_io.py); each leg's velocity
profile is a :class:`TransportMission` (transport.py).
"""

from rtdpd.mission.events import (
    BoundariesPassed,
    Event,
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    StepResult,
    TelemetryRejected,
    WindLearned,
)
from rtdpd.mission.legs import LegBook, LegRecord
from rtdpd.mission.plan import Drop, FlightPlan, HandBack, TakeOff, TransportLeg
from rtdpd.mission.settings import MissionSettings
from rtdpd.mission.stepper import LegFactory, LegSpec, PlanStepper
from rtdpd.mission.stepper_io import Output, Reply, Stage
from rtdpd.mission.telemetry import GuardSettings, Rejection, TelemetryGuard
from rtdpd.mission.transport import TransportMission
from rtdpd.mission.types import Sample, Setpoint

__all__ = [
    "BoundariesPassed",
    "Drop",
    "Event",
    "FlightPlan",
    "GuardSettings",
    "HandBack",
    "LegBook",
    "LegFactory",
    "LegRecord",
    "LegSpec",
    "MissionSettings",
    "Output",
    "Phase",
    "PhaseChanged",
    "PlanFailed",
    "PlanStepper",
    "Rejection",
    "Replanned",
    "Reply",
    "Sample",
    "Setpoint",
    "Stage",
    "StepResult",
    "TakeOff",
    "TelemetryGuard",
    "TelemetryRejected",
    "TransportLeg",
    "TransportMission",
    "WindLearned",
]
