"""What one mission leaves behind: its record while it flies and its summary when it ends.

A summary is written for every mission that was accepted, however it ended — arrived,
aborted, handed over to PX4 or a pilot, failed, or stopped by SIGTERM during take-off —
because the one flight nobody can explain is the one without a summary.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

from rtdpd.config import Config
from rtdpd.io.power import EnergyCounter


@dataclass(frozen=True)
class MissionRequest:
    lam: float
    goal_ne_m: tuple[float, float]
    altitude_m: float | None = None
    takeoff: bool = False
    release_at_goal: bool = False
    land: bool = False


def gap_stats(times: list[float]) -> dict[str, float]:
    """Set-point send gaps (ms) of the daemon's own sends (not MAVSDK's re-sends)."""
    gaps = sorted((b - a) * 1000.0 for a, b in itertools.pairwise(times))
    if not gaps:
        return {"sends": len(times)}
    p99 = gaps[min(len(gaps) - 1, math.ceil(0.99 * len(gaps)) - 1)]
    return {
        "sends": len(times),
        "gap_ms_max": round(gaps[-1], 2),
        "gap_ms_p99": round(p99, 2),
        "gap_ms_median": round(statistics.median(gaps), 2),
    }


@dataclass
class MissionRun:
    """One accepted mission, from acceptance to its summary (owned by the event loop)."""

    request: MissionRequest
    accepted_s: float = field(default_factory=time.monotonic)
    transport_s: float | None = None  # offboard started
    mission: Any = None  # the TransportMission, once built
    stream: Any = None  # the OffboardStream, once opened
    log: Any = None  # the FlightLog
    energy: EnergyCounter = field(default_factory=EnergyCounter)
    replan_latency_ms: list[float] = field(default_factory=list)
    rejected_samples: int = 0
    battery_start_pct: float | None = None
    executor: Any = None  # the mission's own one-thread executor
    start_mode: str = "HOLD"  # PX4's mode when the mission was accepted
    takeoff_seen: bool = False  # PX4 reported TAKEOFF after our command
    offboard_acked_s: float | None = None  # PX4 acknowledged our offboard start
    offboard_seen: bool = False  # a heartbeat has reported OFFBOARD since
    pending_goal: tuple[float, float] | None = None  # changes asked over the socket, applied by the worker
    pending_lambda: float | None = None
    arrived: bool = False
    released: bool | None = None
    outcome: str | None = None  # set once, when the mission ends
    summary: dict[str, Any] | None = None


#: The energy fields of a summary and of the live status (see energy_figures).
ENERGY_KEYS = ("energy_measured_j", "energy_predicted_j", "energy_source", "energy_j")


def energy_figures(run: MissionRun, now: float | None = None) -> dict[str, Any]:
    """Energy since the transport began: measured where the power sensor covered (nearly) all
    of it, else the model's prediction. One rule for the summary and the live status, so the
    two never disagree about which figure they show."""
    m = run.mission
    t = (time.monotonic() if now is None else now) - run.transport_s if run.transport_s is not None else 0.0
    measured_ok = t > 0 and run.energy.covered_s >= 0.9 * t
    predicted = round(m.predicted_energy_j, 1) if m is not None else None
    measured = round(run.energy.energy_j, 1) if measured_ok else None
    return {
        "energy_measured_j": measured,
        "energy_predicted_j": predicted,
        "energy_source": "measured" if measured_ok else "predicted: the power sensor gave no current",
        "energy_j": measured if measured_ok else predicted,
    }


def build_summary(run: MissionRun, cfg: Config, *, battery_pct: float | None, log_error: str | None) -> dict[str, Any]:
    m = run.mission
    now = time.monotonic()
    t = now - run.transport_s if run.transport_s is not None else 0.0
    energy = energy_figures(run, now)
    req = run.request
    sends = run.stream.send_times if run.stream is not None else []
    summary: dict[str, Any] = {
        "outcome": run.outcome or "unknown",
        "arrived": run.arrived,
        "released": run.released,
        "time_s": round(t, 3),
        "mission_s": round(now - run.accepted_s, 3),
        "lambda": m.lam if m is not None else req.lam,
        "goal_ne_m": list(m.goal_rel if m is not None else req.goal_ne_m),
        "remaining_m": round(m.remaining_m, 3) if m is not None and math.isfinite(m.remaining_m) else None,
        "replans": m.replans if m is not None else 0,
        "energy_measured_j": energy["energy_measured_j"],
        "energy_predicted_j": energy["energy_predicted_j"],
        "energy_source": energy["energy_source"],
        "battery_start_pct": run.battery_start_pct,
        "battery_end_pct": battery_pct,
        "telemetry_rejected": run.rejected_samples,
        "setpoints": gap_stats(sends),
        "replan_latency_ms_max": round(max(run.replan_latency_ms), 2) if run.replan_latency_ms else None,
        "log_error": log_error,
        "settings": {
            "interval_m": cfg.planner.interval_m,
            "horizon_stages": cfg.planner.horizon_stages,
            "dv_mps": cfg.planner.dv_mps,
            "setpoint_rate_hz": cfg.service.setpoint_rate_hz,
            "takeoff": req.takeoff,
            "land": req.land,
            "release_at_goal": req.release_at_goal,
        },
    }
    summary["energy_j"] = energy["energy_j"]
    return summary
