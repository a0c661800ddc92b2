"""The plan runner: the daemon flies a mission's :class:`~rtdpd.mission.plan.FlightPlan` through the
one pure stepper (:class:`~rtdpd.mission.stepper.PlanStepper`) that the simulator flies too.

The stepper decides what comes next; this runner feeds it every telemetry sample (on the mission's
one-thread executor: a replan never runs on the loop), the answers to its vehicle requests, and
the operator's commands: each is taken or refused by the stepper itself the moment it is asked
(:meth:`PlanRunner.command`, between two steps), so a reply never promises what the plan then
drops, and what it changes is carried out here, once. It streams the stepper's set-points and carries out its requests
(:mod:`.plan_requests`) as tasks of one :class:`asyncio.TaskGroup`: none outlives the flight. The
stepper's stages become the daemon's states; its legs the run's legs (:mod:`.legs`); its end the one
owner of ending (:class:`~rtdpd.service.ending.Ending`) or, complete, the summary and idle.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Coroutine
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.mission import Sample, TransportMission
from rtdpd.mission.leg_factory import ConfigLegs
from rtdpd.mission.model_energy import ModelEnergy
from rtdpd.mission.plan import FlightPlan
from rtdpd.mission.stepper import PlanStepper
from rtdpd.mission.stepper_io import (
    ArmAndTakeOff,
    BuildLeg,
    Finish,
    HandBack,
    Hold,
    LegEnded,
    LegStarted,
    Output,
    Release,
    Released,
    Reply,
    Request,
    Stage,
    StageChanged,
    StartOffboard,
    VehicleEvent,
    VehicleFailed,
)
from rtdpd.service import plan_requests
from rtdpd.service.flight_rows import log_row
from rtdpd.service.legs import begin_leg, end_leg
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun
from rtdpd.service.worker import MissionEvents

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


def _root(exc: BaseException) -> BaseException:
    """The failure inside a TaskGroup's ExceptionGroup (the body's own and its task's may be the same)."""
    while isinstance(exc, BaseExceptionGroup) and exc.exceptions:
        exc = exc.exceptions[0]
    return exc


async def fly_mission(d: Daemon, run: MissionRun) -> None:
    """The plan runner's task: the flight in a TaskGroup of its own, its executor shut down after it;
    a failure of ours ends the mission safe (Hold where it is ours) and says why."""
    executor = d._pool(1, "rtdpd-mission")
    run.executor = executor
    try:
        async with asyncio.TaskGroup() as group:
            runner = d._runner = PlanRunner(d, run, MissionEvents(d, run, group))
            try:
                await runner.fly()
            finally:
                d._runner = None
                runner.events.cancel_all()
    except asyncio.CancelledError:
        raise  # whoever cancelled ends the mission (end_mission)
    except Exception as exc:  # ours, MAVSDK's or the gripper's: end safe, say why
        err = _root(exc)
        d.log("mission.failed", level="error", error=str(err))
        d._ending.request("abort", f"mission failed: {err}")
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


class PlanRunner:
    def __init__(self, d: Daemon, run: MissionRun, events: MissionEvents) -> None:
        self.d, self.run, self.events = d, run, events
        cfg, planner = d.cfg, d._planner
        assert planner is not None
        plan = FlightPlan.from_request(run.request, default_altitude_m=cfg.service.takeoff_altitude_m,
                                       payload=cfg.payload.carried)  # fmt: skip
        legs = ConfigLegs(cfg, d._settings, planner, plan_fn=d._plan_fn)
        self.stepper = PlanStepper(plan, legs, payload=cfg.payload.carried,
                                   settle_max_s=cfg.mission.handback_settle_max_s)  # fmt: skip
        self.answers: asyncio.Queue[VehicleEvent] = asyncio.Queue()
        self.outputs: list[Output] = []  # what the operator's commands changed, for the loop to carry out
        self.wake = asyncio.Event()  # an answer or a command's output is waiting
        self.idle = threading.Event()  # no step runs on the executor: the stepper may be asked
        self.idle.set()
        self.done = False
        self._settle_t0: float | None = None
        self._first_build = True

    async def fly(self) -> None:
        d, run, st = self.d, self.run, self.stepper
        d._open_log(run)
        log_row(d, f"{d.sm.state.value}: {d.sm.reason}")  # the acceptance, with λ and the goal
        await self.carry(st.start(clock.now()))
        stale = d.cfg.mission.stale_after_s
        while not self.done and st.active:
            await self.take_inputs()
            if self.done or not st.active:
                break
            sample = await self.next_sample(stale)
            if sample is not None and st.active and not self.done:
                d._busy_since = clock.now()
                self.idle.clear()
                try:
                    out = await asyncio.get_running_loop().run_in_executor(run.executor, self._step, sample)
                finally:
                    d._busy_since = None
                await self.carry(out, sample)

    def _step(self, sample: Sample) -> Output:
        try:
            return self.stepper.on_sample(sample)
        finally:
            self.idle.set()

    #: A command waits this long for a step in progress (a replan: milliseconds) before it is refused.
    COMMAND_WAIT_S = 1.0

    def command(self, kind: str, value: Any) -> tuple[Reply, bool]:
        """An operator's command, from the loop, taken or refused by the stepper now (between two
        steps: a step in progress is waited for, briefly); and whether the leg flying now took it
        (a λ at B is the next leg's). Its changes are carried out by the loop."""
        st, run = self.stepper, self.run
        if not self.idle.wait(self.COMMAND_WAIT_S):
            return Reply(False, "the planner is busy with a replan; try again in a moment"), False
        now = clock.now()
        flying = st.stage in (Stage.STARTING, Stage.TRANSPORT) and st.mission is not None
        if kind == "goal":
            reply = st.set_goal(value, now)
        elif kind == "lambda":
            reply = st.set_lambda(value, now)
            if reply.ok and flying and run.leg is not None:
                run.leg.lambdas.append(value)  # λ as flown, per leg (status, the summary)
        else:  # "released": the operator's release, confirmed by the gripper (its Release is done)
            reply = st.release(now, force=True)
            if reply.ok:
                reply = Reply(True, reply.message, st.on_event(Released(now, True)))
        if reply.ok:
            if kind == "goal":
                log_row(self.d, f"goal changed to {value[0]:g} N {value[1]:g} E")
            elif kind == "lambda":
                log_row(self.d, f"lambda changed to {value:g}" if flying else f"lambda {value:g} for the next leg")
            self.outputs.append(reply.output)
            self.wake.set()
        return reply, flying

    async def next_sample(self, stale_s: float) -> Sample | None:
        """The next telemetry sample, or None as soon as an answer or a command's output is waiting."""
        self.wake.clear()
        if self.outputs or not self.answers.empty():
            return None
        sample = asyncio.ensure_future(self.d.link.next_sample(stale_s))
        woken = asyncio.ensure_future(self.wake.wait())
        try:
            await asyncio.wait({sample, woken}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            woken.cancel()
            if not sample.done():
                sample.cancel()
        return sample.result() if sample.done() and not sample.cancelled() else None

    # ------------------------------------------------------------------ inputs: answers, commands, wind

    async def take_inputs(self) -> None:
        run, st = self.run, self.stepper
        while not self.answers.empty() and not self.done:
            await self.carry(st.on_event(self.answers.get_nowait()))
        while self.outputs and not self.done:
            await self.carry(self.outputs.pop(0))
        run.pending_goal = None  # its change carried out: the plan flies it
        env, m = run.pending_env, st.mission
        if env is not None and m is not None:  # a learned wind whose tables now exist: flown from the next replan
            run.pending_env = None
            m.set_environment(env)
            if run.model_energy is not None:
                run.model_energy.headwind_mps = env.headwind_mps

    # ------------------------------------------------------------------ outputs

    async def carry(self, out: Output, sample: Sample | None = None) -> None:
        d, run, st = self.d, self.run, self.stepper
        # The mission's events first, in the state they happened in (a leg's first step is judged
        # before the leg's stage begins, as its phase then is not a change of the daemon's state).
        self.events.handle(sample, out.setpoint, out.events)
        for ev in out.events:
            if isinstance(ev, StageChanged):
                self._stage(ev, out)
            elif isinstance(ev, LegStarted):
                self._leg_started(ev)
            elif isinstance(ev, LegEnded):
                end_leg(d, run)
        if out.setpoint is not None and not out.rejected:
            d.setpoint = out.setpoint
        self._follow_mission()
        finishing = any(isinstance(r, Finish) and r.kind != "complete" for r in out.requests)
        for req in out.requests:
            if isinstance(req, Hold) and finishing:
                continue  # the end holds where it is ours (rtdpd.service.ending)
            await self._request(req)
        if st.released is not None and run.released is not True:  # an operator's release says where itself
            run.released, run.released_where = st.released, st.released_where

    def _follow_mission(self) -> None:
        """The stepper's mission is the run's (a leg planned, or rebuilt without a released payload)."""
        d, run, m = self.d, self.run, self.stepper.mission
        if m is None or m is run.mission:
            return
        old, run.mission = run.mission, m
        if run.model_energy is None:
            run.model_energy = ModelEnergy(m.planner.model, m.env.air_density_kgm3, m.env.headwind_mps)
        else:
            run.model_energy.use(m.planner.model, m.env.air_density_kgm3, m.env.headwind_mps)
        leg = run.leg
        if old is not None and leg is not None and leg.mission is old and leg.ended_s is None:  # rebuilt in flight
            mass = m.planner.model.mass_kg
            leg.mission, leg.payload, leg.mass_kg = m, False, mass
            rem = old.remaining_m
            d.log("leg.payload_free", leg=leg.name, mass_kg=round(mass, 4), remaining_m=round(rem, 1))
            log_row(d, f"replanned without the payload: model {mass:.3f} kg")

    def _leg_started(self, ev: LegStarted) -> None:
        d, run, m = self.d, self.run, self.stepper.mission
        assert m is not None
        self._follow_mission()
        run.arrived = False
        begin_leg(d, run, ev.name, m, payload=ev.payload)

    def _stage(self, ev: StageChanged, out: Output) -> None:
        run, sm = self.run, self.d.sm
        if ev.old is Stage.SETTLING:
            self._settled(ev.t_s)
        new = ev.new
        if new is Stage.TRANSPORT:
            run.arrived = False
            reason = ev.reason
            started = next((e for e in out.events if isinstance(e, LegStarted)), None)
            if started is not None and started.name == "return":
                what = "with the payload" if started.payload else "without the payload"
                reason = f"return leg to A: λ {started.lam:g}, {what}"
            sm.to(State.TRANSPORT, reason)
        elif new is Stage.AT_GOAL:
            run.arrived = True
            if run.leg is not None:
                run.leg.arrived_s = clock.now()
            sm.to(State.AT_GOAL, ev.reason)
        elif new is Stage.RELEASING:
            sm.to(State.RELEASING, ev.reason)
        elif new is Stage.SETTLING:
            self._settle_t0 = ev.t_s
        elif new is Stage.PREPARING and self.stepper.mission is not None:
            run.closed_for = "the return leg to A is starting"  # rtdpd.service.admission
        elif new is Stage.HANDBACK:
            run.closed_for = "the mission is ending"
            sm.to(State.HANDBACK, ev.reason)

    def _settled(self, t_s: float) -> None:
        m, t0 = self.stepper.mission, self._settle_t0
        if m is None or t0 is None:
            return
        drift = m.lead.handback_drift_m() if m.lead is not None else 0.0
        self.d.log("mission.settled", level="info" if m.handback_ready else "warning",
                   waited_s=round(t_s - t0, 2), px4_hold_drift_m=round(drift, 3))  # fmt: skip
        self._settle_t0 = None

    async def _request(self, req: Request) -> None:
        d, run = self.d, self.run
        if isinstance(req, ArmAndTakeOff):
            self._answer(lambda: plan_requests.take_off(d, run, req.altitude_m), "takeoff")
        elif isinstance(req, BuildLeg):
            first, self._first_build = self._first_build, False
            self._answer(lambda: plan_requests.build_leg(d, req, first), f"build-{req.name}")
        elif isinstance(req, StartOffboard):
            self._answer(lambda: plan_requests.start_offboard(d, run, req), "start-offboard")
        elif isinstance(req, Release) and req.by == "drop":
            self._answer(lambda: self._release(), "release-at-goal")
        elif isinstance(req, HandBack):
            self._answer(lambda: plan_requests.hand_back(d, run, req.land), "hand-back")
        elif isinstance(req, Hold):
            self.events.spawn(self._hold(req.reason), "hold")
        elif isinstance(req, Finish):
            await self._finish(req)

    async def _release(self) -> Released:
        d, run = self.d, self.run
        ev = await plan_requests.release_at_drop(d, run)
        leg = run.leg
        if ev.ok:
            d.payload.released("at B")
        if leg is not None:
            leg.released = ev.ok
            if not ev.ok and run.request.return_home:
                leg.note = "not released: returning with the payload"
        return ev

    async def _hold(self, reason: str) -> None:
        run = self.run
        await self.d.link.hold_if_offboard(reason, switched_s=run.offboard_acked_s)

    def _answer(self, make: Callable[[], Coroutine[Any, Any, VehicleEvent]], name: str) -> None:
        """Carry out a request in a task of the flight; its answer (or failure) back to the stepper."""

        async def go() -> None:
            try:
                ev = await make()
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # the link, the gripper, ours: the stepper ends the mission safe
                self.d.log("mission.failed", level="error", error=str(exc), request=name)
                ev = VehicleFailed(clock.now(), str(exc))
            self.answers.put_nowait(ev)
            self.wake.set()

        self.events.spawn(go(), name)

    async def _finish(self, req: Finish) -> None:
        d, run = self.d, self.run
        self.done = True
        if req.kind == "complete":
            run.outcome = req.outcome
            await d._ending.finish(run, landing=run.request.land)  # idle once the summary is made, not before
            d.sm.to(State.IDLE, "mission complete")
        elif req.kind == "handed over":
            d._ending.request("handover", req.outcome)
        else:
            d._ending.request("abort", req.outcome)


__all__ = ["PlanRunner", "TransportMission", "fly_mission"]
