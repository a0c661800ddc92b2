"""What one mission leaves behind: its record while it flies and its summary when it ends.

A summary is written for every mission that was accepted, however it ended — arrived,
aborted, handed over to PX4 or a pilot, failed, or stopped by SIGTERM during take-off —
because the one flight nobody can explain is the one without a summary.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Protocol

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.io.flightlog import FlightLog
from rtdpd.io.power import EnergyCounter
from rtdpd.mission import TransportMission
from rtdpd.mission.energy_budget import ReserveWatch
from rtdpd.mission.model_energy import ModelEnergy
from rtdpd.planner.tables import Environment
from rtdpd.service.request_rules import MissionRequest as MissionRequest  # its home; imported from here too

__all__ = ["ENERGY_KEYS", "Leg", "MissionRequest", "MissionRun", "ModelEnergy", "RunStream", "build_summary",
           "energy_figures", "gap_stats", "leg_figures"]  # fmt: skip  (ModelEnergy: rtdpd.mission.model_energy's)


class RunStream(Protocol):
    """What the daemon reads of a mission's set-point stream (rtdpd.io.link.OffboardStream)."""

    silenced: bool
    last_send_s: float | None
    repeats: int
    priority: object

    @property
    def send_times(self) -> Sequence[float]: ...

    @property
    def post_times(self) -> Sequence[float]: ...

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None: ...

    def silence(self) -> None: ...

    async def wait_first_send(self, timeout_s: float) -> None: ...


def gap_stats(times: Sequence[float]) -> dict[str, float]:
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


def _loop_posts(stream: RunStream | None) -> dict[str, Any]:
    """The set-point loop's own posts (fresh set-points) beside the sends: how many sends only
    repeated the newest set-point because the loop was late, and the loop's largest gap."""
    if stream is None:
        return {}
    posts = gap_stats(stream.post_times)
    return {
        "repeats": stream.repeats,
        "loop_gap_ms_max": posts.get("gap_ms_max"),
        "loop_gap_ms_p99": posts.get("gap_ms_p99"),
        "sender_priority": getattr(stream.priority, "got", None),
    }


@dataclass
class Leg:
    """One leg of a mission (``outbound`` A→B, ``return`` B→A): its mission and where the mission's
    energy counters stood when it began and ended, so each leg reports its own share."""

    name: str
    mission: TransportMission
    payload: bool  # the leg's model carries the payload
    mass_kg: float  # the planner model's mass for this leg
    started_s: float  # monotonic: its transport began
    measured0: tuple[float, float]  # (energy J, covered s) of the measured counter at the start
    predicted0: tuple[float, float]  # the same of the model's counter
    arrived_s: float | None = None  # first within tolerance of its goal
    ended_s: float | None = None
    measured1: tuple[float, float] | None = None
    predicted1: tuple[float, float] | None = None
    released: bool | None = None  # outbound: the release at B (None: not asked)
    note: str | None = None
    lambdas: list[float] = field(default_factory=list)  # λ as flown: the leg's first, then each change in flight

    @classmethod
    def begin(cls, run: MissionRun, name: str, mission: TransportMission, *, payload: bool, mass_kg: float) -> Leg:
        """A leg that starts now, from where the mission's counters stand."""
        return cls(name, mission, payload, mass_kg, clock.now(), _counter(run.energy), _counter(run.model_energy),
                   lambdas=[mission.lam] if mission is not None else [])  # fmt: skip

    def end(self, run: MissionRun, now: float | None = None) -> None:
        """Freeze this leg's figures (once): the next leg, the hand-back or the summary."""
        if self.ended_s is not None:
            return
        self.ended_s = clock.now() if now is None else now
        self.measured1 = _counter(run.energy)
        self.predicted1 = _counter(run.model_energy)


def _counter(c: EnergyCounter | ModelEnergy | None) -> tuple[float, float]:
    return (c.energy_j, c.covered_s) if c is not None else (0.0, 0.0)


def leg_figures(run: MissionRun, leg: Leg, now: float | None = None) -> dict[str, Any]:
    """A leg's summary: its own time (its transport to its end, hover at its goal included, as
    the whole mission's ``time_s``), λ, and the energy counted within it — measured under the
    rule of :func:`energy_figures` (the sensor covered nearly all of it), predicted by its model."""
    now = clock.now() if now is None else now
    end = leg.ended_s if leg.ended_s is not None else now
    m1 = leg.measured1 if leg.measured1 is not None else _counter(run.energy)
    p1 = leg.predicted1 if leg.predicted1 is not None else _counter(run.model_energy)
    t = max(0.0, end - leg.started_s)
    measured_j, measured_s = m1[0] - leg.measured0[0], m1[1] - leg.measured0[1]
    predicted_j, predicted_s = p1[0] - leg.predicted0[0], p1[1] - leg.predicted0[1]
    measured_ok = t > 0 and measured_s >= 0.9 * t
    m = leg.mission
    rem = m.remaining_m if m is not None else math.nan
    return {
        "leg": leg.name,
        "lambda": m.lam if m is not None else None,
        "lambdas": list(leg.lambdas),  # every λ the leg flew, in order (a change in flight adds one)
        "time_s": round(t, 3),
        "arrived_after_s": round(leg.arrived_s - leg.started_s, 3) if leg.arrived_s is not None else None,
        "energy_measured_j": round(measured_j, 1) if measured_ok else None,
        "energy_predicted_j": round(predicted_j, 1) if predicted_s > 0 else None,
        "payload": leg.payload,
        "mass_kg": round(leg.mass_kg, 4),
        "released": leg.released,
        "goal_ne_m": list(m.goal_rel) if m is not None else None,
        "remaining_m": round(rem, 3) if math.isfinite(rem) else None,
        "replans": m.replans if m is not None else 0,
        "note": leg.note,
    }


@dataclass
class MissionRun:
    """One accepted mission, from acceptance to its summary (owned by the event loop)."""

    request: MissionRequest
    accepted_s: float = field(default_factory=clock.now)
    transport_s: float | None = None  # offboard started
    mission: TransportMission | None = None  # once built
    stream: RunStream | None = None  # the OffboardStream, once opened
    log: FlightLog | None = None
    energy: EnergyCounter = field(default_factory=EnergyCounter)
    model_energy: ModelEnergy | None = None  # the model's energy over the same ticks (see ModelEnergy)
    landed_s: float | None = None  # when PX4 reported the vehicle down after our Land
    replan_latency_ms: list[float] = field(default_factory=list)
    rejected_samples: int = 0
    battery_start_pct: float | None = None
    executor: Executor | None = None  # the mission's own one-thread executor
    start_mode: str = "HOLD"  # PX4's mode when the mission was accepted
    takeoff_seen: bool = False  # PX4 reported TAKEOFF after our command
    offboard_acked_s: float | None = None  # PX4 acknowledged our offboard start
    offboard_seen: bool = False  # a heartbeat has reported OFFBOARD since
    pending_goal: tuple[float, float] | None = None  # a goal the plan took whose change the runner has not carried out
    pending_env: Environment | None = None  # a learned wind whose tables are built, for the worker
    wanted_env: Environment | None = None  # the newest learned wind
    arrived: bool = False
    released: bool | None = None
    outcome: str | None = None  # set once, when the mission ends
    battery: ReserveWatch | None = None  # the battery check's (rtdpd.mission.energy_budget), if it ran
    summary: dict[str, Any] | None = None
    legs: list[Leg] = field(default_factory=list)  # outbound, then return (with --return)
    released_where: str | None = None  # "at B", or where a forced release dropped it in flight
    closed_for: str | None = None  # why goal changes are over (rtdpd.service.admission)
    takeoff_sent_s: float | None = None  # our take-off command went out (monotonic)
    takeoff_acked_s: float | None = None  # PX4 acknowledged it (or showed it carried out)

    @property
    def leg(self) -> Leg | None:
        """The leg flying now (the last one begun)."""
        return self.legs[-1] if self.legs else None


#: The energy fields of a summary and of the live status (see energy_figures).
ENERGY_KEYS = (
    "energy_measured_j", "energy_predicted_j", "energy_planned_j", "energy_ratio", "energy_source", "energy_j"
)  # fmt: skip


def energy_figures(run: MissionRun, now: float | None = None) -> dict[str, Any]:
    """Energy since the transport began: measured where the power sensor covered (nearly) all
    of it, else the model's prediction over the same ticks (the plan's own sum before any tick
    was counted). One rule for the summary and the live status, so the two never disagree
    about which figure they show."""
    m = run.mission
    t = (clock.now() if now is None else now) - run.transport_s if run.transport_s is not None else 0.0
    measured_ok = t > 0 and run.energy.covered_s >= 0.9 * t
    me = run.model_energy
    predicted = round(me.energy_j, 1) if me is not None and me.covered_s > 0 else None
    if run.legs:  # every leg's plan (the return leg's mission is the run's mission by then)
        planned: float | None = round(sum(leg.mission.predicted_energy_j for leg in run.legs), 1)
    else:
        planned = round(m.predicted_energy_j, 1) if m is not None else None
    measured = round(run.energy.energy_j, 1) if measured_ok else None
    return {
        "energy_measured_j": measured,
        "energy_predicted_j": predicted,
        "energy_planned_j": planned,
        "energy_ratio": round(run.energy.energy_j / predicted, 3) if measured_ok and predicted else None,
        "energy_source": "measured" if measured_ok else "predicted: the power sensor gave no current",
        "energy_j": measured if measured_ok else (predicted if predicted is not None else planned),
    }


def build_summary(run: MissionRun, cfg: Config, *, battery_pct: float | None, log_error: str | None) -> dict[str, Any]:
    m = run.mission
    now = clock.now()
    t = now - run.transport_s if run.transport_s is not None else 0.0
    energy = energy_figures(run, now)
    req = run.request
    first = run.legs[0].mission if run.legs else m  # B and λ are the outbound leg's
    sends = run.stream.send_times if run.stream is not None else []
    summary: dict[str, Any] = {
        "outcome": run.outcome or "unknown",
        "arrived": run.arrived,
        "released": run.released,
        "released_where": run.released_where,
        "time_s": round(t, 3),
        "mission_s": round(now - run.accepted_s, 3),
        "lambda": first.lam if first is not None else req.lam,
        "goal_ne_m": list(first.goal_rel if first is not None else req.goal_ne_m),
        "remaining_m": round(m.remaining_m, 3) if m is not None and math.isfinite(m.remaining_m) else None,
        "replans": sum(leg.mission.replans for leg in run.legs) if run.legs else (m.replans if m is not None else 0),
        "energy_measured_j": energy["energy_measured_j"],
        "energy_predicted_j": energy["energy_predicted_j"],
        "energy_planned_j": energy["energy_planned_j"],
        "energy_ratio": energy["energy_ratio"],
        "energy_source": energy["energy_source"],
        "battery_start_pct": run.battery_start_pct,
        "battery_end_pct": battery_pct,
        "telemetry_rejected": run.rejected_samples,
        "setpoints": gap_stats(sends) | _loop_posts(run.stream),
        "replan_latency_ms_max": round(max(run.replan_latency_ms), 2) if run.replan_latency_ms else None,
        "log_error": log_error,
        "log_path": str(run.log.path) if run.log is not None else None,  # the flight log (its summary: .json)
        "battery": run.battery.to_json() if run.battery is not None else None,
        "settings": {
            "interval_m": cfg.planner.interval_m,
            "horizon_stages": cfg.planner.horizon_stages,
            "dv_mps": cfg.planner.dv_mps,
            "setpoint_rate_hz": cfg.service.setpoint_rate_hz,
            "takeoff": req.takeoff,
            "land": req.land,
            "release_at_goal": req.release_at_goal,
            "return": req.return_home,
            "lambda_return": req.lambda_return,
        },
        "legs": [leg_figures(run, leg, now) for leg in run.legs],
    }
    summary["energy_j"] = energy["energy_j"]
    return summary
