"""The return leg, B → A: its mission planned while the vehicle holds B (without the payload's
mass and drag once it was released), then flown on the stream that already flies, and A held
until PX4 can hold it itself. λ asked for the return leg while hovering at B is this leg's, and
only this leg's: it survives a goal change at B (the leg then begins at the new B)."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING

from rtdpd.config import replace_in
from rtdpd.errors import LinkError
from rtdpd.mission import TransportMission
from rtdpd.planner import Planner, course_environment
from rtdpd.service.legs import begin_leg, end_leg
from rtdpd.service.planner_calls import plan_bounded
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon
    from rtdpd.service.flight import Flight

#: The return leg's tables, built while the vehicle holds B.
RETURN_PLAN_TIMEOUT_S = 10.0


def return_lambda(run: MissionRun, out: TransportMission) -> float:
    """The return leg's λ: one asked at B, else ``--lambda-return``, else the outbound leg's."""
    if run.return_lambda is not None:
        return run.return_lambda
    lr = run.request.lambda_return
    return lr if lr is not None else out.lam


async def prepare_return(d: Daemon, run: MissionRun) -> TransportMission:
    """The return leg's mission, from B to A: its tables built in a thread of their own while the
    vehicle holds B (the hold keeps stepping on the mission's executor)."""
    out = run.mission
    assert out is not None
    keep = d.cfg.payload.carried and run.released is not True
    leg_cfg, planner = d.cfg, d._planner
    if not keep:
        leg_cfg = replace_in(d.cfg, "payload", attached=False)
        planner = Planner.from_config(leg_cfg)
    assert planner is not None and out.start_ned is not None
    lam = return_lambda(run, out)
    here = out.guard.last_good or d.link.sample
    home_ne = (0.0, 0.0)  # B → A
    if here is not None:
        home_ne = (out.start_ned[0] - here.position_ned_m[0], out.start_ned[1] - here.position_ned_m[1])
    dist = math.hypot(*home_ne)
    env = course_environment(leg_cfg, home_ne if dist > 0 else (-out.goal_rel[0], -out.goal_rel[1]))
    d.log("leg.preparing", leg="return", **{"lambda": lam}, payload=keep,
          mass_kg=round(planner.model.mass_kg, 4), distance_m=round(dist, 2))  # fmt: skip
    if dist > d.cfg.mission.arrival_tolerance_m:
        await plan_bounded(None, planner.replan, 0.0, dist, lam, env, timeout_s=RETURN_PLAN_TIMEOUT_S,
                           what="the return leg's tables (planner.replan)")  # fmt: skip
    back = TransportMission(planner, env, d._settings, lam, (0.0, 0.0), plan_fn=d._plan_fn)
    back.start_ned = out.start_ned  # goals stay metres from A, as on the outbound leg
    if back.lead is not None and out.lead is not None:
        # PX4's velocity integrator flies on from B: its copy does too (the bias starts
        # afresh: it absorbed the outbound model's errors, and the model has changed).
        back.lead.integral_ne = list(out.lead.integral_ne)
    return back


async def fly_return(d: Daemon, run: MissionRun, flight: Flight, back: TransportMission) -> None:
    """B → A on the stream that already flies (PX4 stays in OFFBOARD), then hold A until settled
    (``flight``'s hover and settle, as at B)."""
    worker = flight.worker
    first = await worker.step(await flight.first_sample("the return leg"), back)
    if back.guard.last_good is None:
        raise LinkError(f"position telemetry cannot be trusted: {back.guard.last_rejection}")
    lam = run.return_lambda
    run.return_lambda = None  # taken: this leg's
    if lam is not None and lam != back.lam:  # asked while its tables were being built
        await worker.in_executor(back.set_lambda, lam)
    end_leg(d, run)
    run.mission = back
    d.setpoint = first.setpoint
    if run.model_energy is not None:
        run.model_energy.use(back.planner.model, back.env.air_density_kgm3, back.env.headwind_mps)
    payload = d.cfg.payload.carried and run.released is not True
    run.arrived = False
    begin_leg(d, run, "return", back, payload=payload)
    what = "with the payload" if payload else "without the payload"
    d.sm.to(State.TRANSPORT, f"return leg to A: λ {back.lam:g}, {what}")
    await worker.fly_leg()
    await flight.at_goal("A")
    holding = worker.spawn(worker.hold(), "hold-at-A")
    try:
        await flight.settle()
    finally:
        holding.cancel()
    await asyncio.wait({holding})
