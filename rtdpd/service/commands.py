"""The operator's commands during a mission — goal, λ, gripper — checked against the command
rules (:mod:`rtdpd.service.admission`) and handed to their one consumer: a goal and an in-flight λ
to the leg's worker, a λ asked at B for the return leg to that leg alone, a release to the
gripper (and, confirmed, to the mission: :mod:`rtdpd.service.payload_gone`)."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

from rtdpd.errors import DeviceError, GripperError, MissionRefused
from rtdpd.io.gripper import GripperResult
from rtdpd.mission.energy_budget import energy_used
from rtdpd.physics.geo import GeoReference
from rtdpd.service import admission, payload_gone
from rtdpd.service.payload_state import payload_heard
from rtdpd.service.summary import MissionRun, energy_figures
from rtdpd.service.ticker import rounded

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


def _to_plan(d: Daemon, kind: str, value: object) -> bool:
    """The command to its one consumer, the flight plan's stepper (rtdpd.service.plan_runner), which
    takes it now or refuses it (MissionRefused, its reason); whether the leg flying now took it."""
    runner = d._runner
    if runner is None:
        raise MissionRefused(f"no transport in flight ({d.sm.state.value})")
    reply, flying = runner.command(kind, value)
    if not reply.ok:
        raise MissionRefused(reply.message)
    return flying


def view(d: Daemon) -> admission.MissionView:
    """What the command rules (rtdpd.service.admission) need to know of the mission now."""
    run, state = d.run, d.sm.state
    if run is None or not d.sm.active:
        return admission.MissionView(state)
    m = run.mission
    return admission.MissionView(
        state, run.leg.name if run.leg is not None else None, run.request.return_home,
        run.pending_goal is not None, run.closed_for, m.remaining_m if m is not None else math.nan,
    )  # fmt: skip


def set_goal(d: Daemon, goal_ne_m: tuple[float, float]) -> None:
    run = d.run
    refusal = admission.refuse_goal(view(d))
    if refusal is not None or run is None or run.mission is None:
        raise MissionRefused(refusal or f"no transport in flight ({d.sm.state.value})")
    if not all(math.isfinite(g) for g in goal_ne_m):
        raise MissionRefused(f"goal must be finite metres north, east; got {goal_ne_m!r}")
    m = run.mission
    s = m.guard.last_good
    dist = math.nan
    if m.start_ned is not None and s is not None:
        here = (s.position_ned_m[0] - m.start_ned[0], s.position_ned_m[1] - m.start_ned[1])
        dist = math.hypot(goal_ne_m[0] - here[0], goal_ne_m[1] - here[1])
        if dist > d.cfg.mission.max_goal_distance_m:
            raise MissionRefused(
                f"the new goal is {dist:.0f} m from the vehicle; at most "
                f"{d.cfg.mission.max_goal_distance_m:g} m (mission.max_goal_distance_m)"
            )
    _goal_battery_check(d, run, goal_ne_m, dist)  # refuses a goal the battery cannot reach
    _to_plan(d, "goal", goal_ne_m)
    run.pending_goal = goal_ne_m
    d.log("mission.goal", goal_ne_m=list(goal_ne_m), old_goal_ne_m=list(m.goal_rel),
          distance_m=round(dist, 1) if math.isfinite(dist) else None)  # fmt: skip


def _goal_battery_check(d: Daemon, run: MissionRun, goal_ne_m: tuple[float, float], to_goal_m: float) -> None:
    """The battery check again for a goal change (MissionRefused, both numbers, when it does not fit)."""
    watch = run.battery
    if watch is None or not d.cfg.battery.enabled:
        return
    if not math.isfinite(to_goal_m):  # no trusted position yet: judge from A, the longer way
        to_goal_m = math.hypot(*goal_ne_m)
    used, _ = energy_used(energy_figures(run))
    returning = run.leg is not None and run.leg.name == "return"
    verdict = watch.goal_change(used, to_goal_m, math.hypot(*goal_ne_m), d.link.snapshot().battery_pct,
                                returning=returning)  # fmt: skip
    d.log("battery.goal_check", level="info" if verdict.ok else "warning", goal_ne_m=list(goal_ne_m),
          **verdict.to_json())  # fmt: skip
    if not verdict.ok:
        raise MissionRefused(verdict.message)


def set_lambda(d: Daemon, lam: float) -> None:
    run = d.run
    v = view(d)
    refusal = admission.refuse_lambda(v)
    if refusal is not None or run is None or run.mission is None:
        raise MissionRefused(refusal or f"no transport in flight ({d.sm.state.value})")
    if not (math.isfinite(lam) and 0.0 <= lam <= 1.0):
        raise MissionRefused(f"lambda must be within [0, 1], got {lam!r}")
    at_b = not _to_plan(d, "lambda", lam)  # at B with --return the plan makes it the return leg's
    rem = run.mission.remaining_m
    d.log("mission.lambda", **{"lambda": lam, "old_lambda": run.mission.lam},
          remaining_m=round(rem, 1) if math.isfinite(rem) else None,
          **({"leg": "return"} if at_b else {}))  # fmt: skip


def goal_from_gps(d: Daemon, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """A WGS-84 goal as metres north, east of the mission start (or of here, before one)."""
    snap = d.link.snapshot()
    s = snap.sample
    if not (math.isfinite(snap.lat_deg) and math.isfinite(snap.lon_deg)) or s is None:
        raise MissionRefused("no global position from the vehicle yet: give the goal as north,east metres")
    here = GeoReference(snap.lat_deg, snap.lon_deg, 0.0)
    north, east, _ = here.to_local(lat_deg, lon_deg, 0.0)
    m = d.mission
    if m is not None and m.start_ned is not None and d.sm.active:
        north += s.position_ned_m[0] - m.start_ned[0]
        east += s.position_ned_m[1] - m.start_ned[1]
    return north, east


async def gripper_command(d: Daemon, action: str, force: bool = False) -> dict[str, Any]:
    """``grab``, ``release`` or ``status`` on the configured gripper (GripperError on failure).
    A release in flight (take-off, transport, hand-back) is refused unless ``force``; a
    confirmed release during a mission is the mission's too (rtdpd.service.payload_gone)."""
    if d.gripper is None:
        raise MissionRefused("the daemon is not connected yet: no gripper")
    if action not in ("grab", "release", "status"):
        raise MissionRefused(f"unknown gripper action {action!r}")
    v = view(d)
    refusal = admission.refuse_gripper(v, action, force)
    if refusal is not None:
        d.log("gripper.refused", level="warning", action=action, state=v.state.value, reason=refusal)
        raise MissionRefused(refusal)
    in_flight = action == "release" and admission.release_in_flight(v)
    if in_flight:
        d.log("gripper.forced_release", level="warning", state=v.state.value,
              remaining_m=rounded(v.remaining_m, 1), note="--force: it drops in flight")  # fmt: skip
    backend = d.cfg.gripper.backend
    try:
        async with asyncio.timeout(d.cfg.gripper.reply_timeout_s + 2.0):
            result: GripperResult = await getattr(d.gripper, action)()
    except TimeoutError as exc:
        d.log("gripper.failed", level="warning", action=action, backend=backend, error="no answer in time")
        raise GripperError(f"the gripper did not answer {action} in time") from exc
    except DeviceError as exc:
        d.log("gripper.failed", level="warning", action=action, backend=backend, error=str(exc))
        raise
    in_air = d.link.snapshot().in_air
    d.log("gripper.command", action=action, backend=backend, state=result.state.value, reply=result.reply,
          settle_s=result.settle_s, in_air=in_air)  # fmt: skip
    run = d.run
    in_mission = run is not None and d.sm.active
    payload_heard(d, action, result.confirmed, in_air, in_mission=in_mission)
    if action == "release" and run is not None and d.sm.active:
        if result.confirmed:
            payload_gone.released(d, run, in_flight=in_flight)
        else:  # MAVLink's IN_PROGRESS: sent, not known to be done
            d.log("payload.release_unconfirmed", level="warning", reply=result.reply,
                  note="the mission keeps the payload's model")  # fmt: skip
    return {"gripper": result.state.value, "reply": result.reply, "settle_s": result.settle_s}
