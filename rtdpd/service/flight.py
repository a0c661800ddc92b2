"""The flight script of one mission: take-off, the first plan, the outbound transport, the hover
at B (a goal changed there is flown on; the release; the settle), the return leg to A
(:mod:`.flight_return`) and the hand-back. The plan runner (:func:`fly_mission`) owns every task
the flight starts through one :class:`asyncio.TaskGroup`: the mission worker, the holds at a goal,
the wind's table builds — none outlives the flight."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING

from rtdpd import clock
from rtdpd.errors import DeviceError, LinkError
from rtdpd.io.realtime import sender_settings
from rtdpd.mission import Sample, TransportMission
from rtdpd.planner import course_environment
from rtdpd.service.flight_return import fly_return, prepare_return
from rtdpd.service.flight_rows import log_row
from rtdpd.service.legs import begin_leg, end_leg
from rtdpd.service.planner_calls import plan_bounded
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun, ModelEnergy, RunStream
from rtdpd.service.ticker import rounded
from rtdpd.service.worker import Worker

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: The first plan's table build (this journey's distance, λ and wind), before the stream starts.
FIRST_PLAN_TIMEOUT_S = 10.0


def _root(exc: BaseException) -> BaseException:
    """The failure inside a TaskGroup's ExceptionGroup (the body's own and its task's may be the same)."""
    while isinstance(exc, BaseExceptionGroup) and exc.exceptions:
        exc = exc.exceptions[0]
    return exc


async def fly_mission(d: Daemon, run: MissionRun) -> None:
    """The plan runner: the flight in a TaskGroup of its own, its executor shut down after it;
    a failure ends the mission safe (Hold where it is ours) and says why."""
    executor = d._pool(1, "rtdpd-mission")
    run.executor = executor
    try:
        async with asyncio.TaskGroup() as group:
            worker = Worker(d, run, group)
            try:
                await Flight(d, run, worker).fly()
            finally:
                worker.cancel_all()
    except asyncio.CancelledError:
        raise  # whoever cancelled ends the mission (end_mission)
    except Exception as exc:  # ours, MAVSDK's or the gripper's: end safe, say why
        err = _root(exc)
        d.log("mission.failed", level="error", error=str(err))
        d._ending.request("abort", f"mission failed: {err}")
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


class Flight:
    def __init__(self, d: Daemon, run: MissionRun, worker: Worker) -> None:
        self.d, self.run, self.worker = d, run, worker

    async def fly(self) -> None:
        d, run = self.d, self.run
        req = run.request
        d._open_log(run)
        log_row(d, f"{d.sm.state.value}: {d.sm.reason}")  # the acceptance, with λ and the goal
        if req.takeoff:
            await self._takeoff(req.altitude_m or d.cfg.service.takeoff_altitude_m)
        mission = await self._first_plan()
        stream = await self._transport(mission)
        go_on, back = await self._at_b()
        if not go_on:
            return
        run.closed_for = "the return leg to A is starting" if back is not None else "the mission is ending at B"
        if back is not None:
            await fly_return(d, run, self, back)
        end_leg(d, run)
        d.sm.to(State.HANDBACK, "land" if req.land else "hold")
        await (d.link.land() if req.land else d.link.hold())
        d.setpoint = None
        stream.silence()
        run.outcome = "arrived, not released: returned with the payload" if run.released is False else "arrived"
        await d._ending.finish(run, landing=req.land)  # idle once the summary is made, not before
        d.sm.to(State.IDLE, "mission complete")

    async def _takeoff(self, altitude_m: float) -> None:
        d, run = self.d, self.run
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
                return
            if clock.now() > deadline:
                raise LinkError(f"take-off to {altitude_m:g} m did not complete in {deadline - run.accepted_s:.0f} s")
            await asyncio.sleep(0.1)

    async def _first_plan(self) -> TransportMission:
        """This journey's tables (bounded: a planner that times out says so) and its mission."""
        d, run = self.d, self.run
        req, planner = run.request, d._planner
        assert planner is not None
        env = course_environment(d.cfg, req.goal_ne_m)  # the configured wind's head component on A→B
        await plan_bounded(run.executor, planner.replan, 0.0, math.hypot(*req.goal_ne_m), req.lam, env,
                           timeout_s=FIRST_PLAN_TIMEOUT_S, what="the first plan (planner.replan)")  # fmt: skip
        mission = TransportMission(planner, env, d._settings, req.lam, req.goal_ne_m, plan_fn=d._plan_fn)
        run.mission = mission
        run.model_energy = ModelEnergy(planner.model, env.air_density_kgm3, env.headwind_mps)
        return mission

    async def first_sample(self, what: str) -> Sample:
        d = self.d
        sample: Sample | None = d.link.sample
        if sample is None or clock.now() - sample.t_s > 0.5 * d.cfg.mission.stale_after_s:
            sample = await d.link.next_sample(2.0)
        if sample is None:
            raise LinkError(f"no position telemetry: cannot start {what}")
        return sample

    async def _transport(self, mission: TransportMission) -> RunStream:
        """The stream's first set-point, PX4's switch to OFFBOARD, the outbound leg to B."""
        d, run = self.d, self.run
        first = await self.worker.step(await self.first_sample("the transport"))
        if mission.guard.last_good is None:
            raise LinkError(f"position telemetry cannot be trusted: {mission.guard.last_rejection}")
        stream: RunStream = d.link.open_stream(sender_settings(d.cfg))
        run.stream = stream
        d.setpoint = first.setpoint
        stream.post(first.setpoint.velocity_ned_mps, first.setpoint.yaw_deg)
        await stream.wait_first_send(2.0)
        d.sm.to(State.STARTING, "first set-point sent")
        # From the first set-point on, every sample steers (and is checked), also while
        # PX4 is switching to OFFBOARD.
        leg = self.worker.spawn(self.worker.fly_leg(), "mission-worker")
        # PX4's acknowledgement is the switch; its heartbeat, 1 Hz and lossy, may take
        # seconds to say so. The mode watch judges from then on (Ticker._watch_mode).
        run.offboard_acked_s = run.transport_s = await d.link.start_offboard(stream)
        begin_leg(d, run, "outbound", mission, payload=d.cfg.payload.carried)
        d.sm.to(State.TRANSPORT, "offboard started")
        await leg
        return stream

    async def _at_b(self) -> tuple[bool, TransportMission | None]:
        """Hover at B: a goal changed here is flown (the outbound leg goes on), then the release
        and the settle. (False, None): the mission was ended; else (True, the return leg's mission
        with ``--return``)."""
        d, run = self.d, self.run
        req = run.request
        while True:
            await self.at_goal("B")
            holding = self.worker.spawn(self.worker.hold(), "hold-at-goal")
            back: TransportMission | None = None
            try:
                if not await self._release():
                    return False, None
                await self.settle()
                if req.return_home and run.pending_goal is None:
                    back = await prepare_return(d, run)
            finally:
                holding.cancel()
            await asyncio.wait({holding})  # no step of the outbound mission after this
            if run.pending_goal is None:
                return True, back

    async def at_goal(self, where: str) -> None:
        """Arrived at the leg's goal; a goal changed meanwhile flies on from here."""
        d, run = self.d, self.run
        while True:
            run.arrived = True
            leg = run.leg
            if leg is not None:
                leg.arrived_s = clock.now()
            assert run.mission is not None
            d.sm.to(State.AT_GOAL, f"within {run.mission.remaining_m:.2f} m of {where}")
            if run.pending_goal is None:
                return
            run.arrived = False
            d.sm.to(State.TRANSPORT, f"goal changed at {where}")
            await self.worker.fly_leg()

    async def _release(self) -> bool:
        """At B: release the payload if asked (waiting the EPM's settle time). False when the
        mission was ended instead: a failed release without ``--return`` holds at B; with it the
        vehicle comes home with the payload (and its model), and says so."""
        d, run = self.d, self.run
        cfg, req = d.cfg, run.request
        if not req.release_at_goal or run.released is True:
            if run.released is True:
                d.log("gripper.release_skipped", reason=f"the payload was released {run.released_where}")
            return True
        leg, mission, gripper = run.leg, run.mission, d.gripper
        assert mission is not None and gripper is not None  # start_mission refuses a release without one
        d.sm.to(State.RELEASING, "release at goal")
        try:
            async with asyncio.timeout(cfg.gripper.reply_timeout_s + 2.0):
                result = await gripper.release()
        except (DeviceError, TimeoutError) as exc:
            run.released = False
            if leg is not None:
                leg.released = False
            why = str(exc) or "no answer"
            if req.return_home:
                note = "not released: returning with the payload"
                if leg is not None:
                    leg.note = note
                d.log("gripper.release_failed", level="error", backend=cfg.gripper.backend, error=why,
                      remaining_m=rounded(mission.remaining_m), note=note)  # fmt: skip
                log_row(d, f"release failed: {why}; {note}")
                return True
            run.outcome = None
            d.log("gripper.release_failed", level="error", backend=cfg.gripper.backend,
                  error=why, remaining_m=rounded(mission.remaining_m))  # fmt: skip
            d._ending.request("abort", f"arrived, not released: {why}")
            return False
        run.released, run.released_where = True, "at B"
        d.payload.released("at B")
        if leg is not None:
            leg.released = True
        d.log("gripper.released", backend=cfg.gripper.backend, reply=result.reply, settle_s=result.settle_s,
              remaining_m=rounded(mission.remaining_m))  # fmt: skip
        log_row(d, f"released: {result.reply}; waiting {result.settle_s:g} s for the EPM")
        await asyncio.sleep(result.settle_s)
        return True

    async def settle(self) -> None:
        """Wait (bounded) until PX4 can hold the goal itself: before the hand-back, and before
        the return leg, whose PX4 lead starts from a bled integrator."""
        d, run = self.d, self.run
        mission = run.mission
        assert mission is not None
        t0 = clock.now()
        while not mission.handback_ready and clock.now() - t0 < d.cfg.mission.handback_settle_max_s:
            if run.pending_goal is not None:
                return  # a new goal: flown from here, no hand-back
            await asyncio.sleep(0.1)
        drift = mission.lead.handback_drift_m() if mission.lead is not None else 0.0
        d.log("mission.settled", level="info" if mission.handback_ready else "warning",
              waited_s=round(clock.now() - t0, 2), px4_hold_drift_m=round(drift, 3))  # fmt: skip
