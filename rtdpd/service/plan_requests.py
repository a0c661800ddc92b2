"""The vehicle requests of the flight plan's stepper, carried out through ``VehicleLink`` verbs and
the gripper: take off, build a leg's tables, start OFFBOARD, release at the drop, hand back. Each
returns the vehicle event that answers it (rtdpd.mission.stepper_io); a failure is
:class:`~rtdpd.mission.stepper_io.VehicleFailed` (or ``LegBuildFailed``) saying why."""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

from rtdpd import clock
from rtdpd.errors import DeviceError, LinkError
from rtdpd.io.realtime import sender_settings
from rtdpd.mission.stepper_io import (
    BuildLeg,
    HandedBack,
    LegBuildFailed,
    LegBuilt,
    OffboardStarted,
    Released,
    StartOffboard,
    TakeoffDone,
)
from rtdpd.service.flight_rows import log_row
from rtdpd.service.planner_calls import plan_bounded
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun, RunStream
from rtdpd.service.ticker import rounded

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: A leg's table build (its distance, λ, wind and payload), before it flies.
LEG_BUILD_TIMEOUT_S = 10.0


async def take_off(d: Daemon, run: MissionRun, altitude_m: float) -> TakeoffDone:
    link = d.link
    d.sm.to(State.TAKEOFF, f"take-off to {altitude_m:g} m")
    d.log("mission.takeoff", altitude_m=altitude_m)
    await link.arm()
    t0 = run.takeoff_sent_s = await link.takeoff(altitude_m)
    run.takeoff_acked_s = clock.now()
    deadline = clock.now() + 30.0 + 2.0 * altitude_m
    while True:
        snap = link.snapshot()
        if snap.reports("TAKEOFF", t0):
            run.takeoff_seen = True
        if snap.relative_altitude_m > altitude_m - 0.5 and snap.reports("HOLD", t0):
            return TakeoffDone(clock.now())
        if clock.now() > deadline:
            raise LinkError(f"take-off to {altitude_m:g} m did not complete in {deadline - run.accepted_s:.0f} s")
        await asyncio.sleep(0.1)


async def build_leg(d: Daemon, req: BuildLeg, first: bool) -> LegBuilt | LegBuildFailed:
    """The leg's mission and tables, off the loop and bounded: a planner that times out says so."""
    what = "the first plan (the outbound leg's tables)" if first else f"the {req.name} leg's tables"
    try:
        mission = await plan_bounded(None, req.build, timeout_s=LEG_BUILD_TIMEOUT_S, what=what)
    except Exception as exc:  # the planner's own error or its timeout: the stepper ends the mission safe
        d.log("mission.failed", level="error", error=str(exc), leg=req.name)
        return LegBuildFailed(clock.now(), req.index, str(exc))
    return LegBuilt(clock.now(), req.index, mission)


async def start_offboard(d: Daemon, run: MissionRun, req: StartOffboard) -> OffboardStarted:
    """The stream's first set-point, then PX4's switch to OFFBOARD (its acknowledgement is the switch;
    its heartbeat, 1 Hz and lossy, may take seconds to say so: the mode watch judges from then on)."""
    stream: RunStream = d.link.open_stream(sender_settings(d.cfg))
    run.stream = stream
    sp = req.setpoint
    d.setpoint = sp
    stream.post(sp.velocity_ned_mps, sp.yaw_deg)
    await stream.wait_first_send(2.0)
    d.sm.to(State.STARTING, "first set-point sent")
    acked: float = await d.link.start_offboard(stream)
    run.offboard_acked_s = run.transport_s = acked
    return OffboardStarted(acked)


async def release_at_drop(d: Daemon, run: MissionRun) -> Released:
    """The gripper opened at B (bounded), the EPM's settle time in the answer."""
    cfg, gripper, mission = d.cfg, d.gripper, run.mission
    remaining = rounded(mission.remaining_m) if mission is not None else None
    if gripper is None:
        return Released(clock.now(), False, message="no gripper")
    try:
        async with asyncio.timeout(cfg.gripper.reply_timeout_s + 2.0):
            result = await gripper.release()
    except (DeviceError, TimeoutError) as exc:
        why = str(exc) or "no answer"
        note = "not released: returning with the payload" if run.request.return_home else None
        d.log("gripper.release_failed", level="error", backend=cfg.gripper.backend, error=why,
              remaining_m=remaining, **({"note": note} if note else {}))  # fmt: skip
        if note is not None:
            log_row(d, f"release failed: {why}; {note}")
        return Released(clock.now(), False, message=why)
    d.log("gripper.released", backend=cfg.gripper.backend, reply=result.reply, settle_s=result.settle_s,
          remaining_m=remaining)  # fmt: skip
    log_row(d, f"released: {result.reply}; waiting {result.settle_s:g} s for the EPM")
    return Released(clock.now(), True, result.settle_s, result.reply)


async def hand_back(d: Daemon, run: MissionRun, land: bool) -> HandedBack:
    """PX4 lands or holds; the stream goes silent once PX4 has the vehicle."""
    await (d.link.land() if land else d.link.hold())
    d.setpoint = None
    if run.stream is not None:
        run.stream.silence()
    return HandedBack(clock.now())
