"""The mission worker: every new telemetry sample through the leg's :class:`TransportMission` on
the mission's own one-thread executor, the operator's goal and λ applied there too (so no step
runs while they change), and the step's events turned into states, journal lines and log rows."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Coroutine
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.mission import (
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    Sample,
    StepResult,
    TelemetryRejected,
    TransportMission,
    WindLearned,
)
from rtdpd.mission.wind import WindRejected
from rtdpd.service import payload_gone
from rtdpd.service.flight_rows import log_row
from rtdpd.service.planner_calls import MissionFailed
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


class Worker:
    """Steps one mission run; its wind-table builds are tasks of the run's TaskGroup."""

    def __init__(self, d: Daemon, run: MissionRun, group: asyncio.TaskGroup) -> None:
        self.d = d
        self.run = run
        self.group = group
        self.tasks: list[asyncio.Task[None]] = []  # the run's own tasks, cancelled when it ends

    async def in_executor(self, fn: object, *args: object) -> object:
        """A call on the mission's executor (behind any step still running there)."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self.run.executor, fn, *args)  # type: ignore[arg-type]

    async def step(self, sample: Sample, mission: TransportMission | None = None) -> StepResult:
        """One sample through ``mission`` (the run's current one by default) on the mission's executor."""
        d, run = self.d, self.run
        m = mission or run.mission
        assert m is not None
        loop = asyncio.get_running_loop()
        d._busy_since = clock.now()
        try:
            return await loop.run_in_executor(run.executor, m.step, sample)
        finally:
            d._busy_since = None

    async def apply_commands(self, mission: TransportMission) -> TransportMission:
        """The goal and λ the operator changed, and a learned wind whose tables exist: each taken
        once, by this leg's worker, applied on the mission's executor between two steps."""
        run = self.run
        if run.pending_mission is not None:  # a release in flight: the rest of the leg without the payload
            mission = payload_gone.adopt(self.d, run)
        goal = run.pending_goal
        if goal is not None:
            run.pending_goal = None
            await self.in_executor(mission.set_goal, goal)
            log_row(self.d, f"goal changed to {goal[0]:g} N {goal[1]:g} E")
        lam = run.pending_lambda
        if lam is not None:
            run.pending_lambda = None
            await self.in_executor(mission.set_lambda, lam)
            if run.leg is not None:
                run.leg.lambdas.append(lam)  # λ as flown, per leg (status, the summary)
            log_row(self.d, f"lambda changed to {lam:g}")
        env = run.pending_env
        if env is not None:  # a learned wind whose tables now exist: flown from the next replan
            run.pending_env = None
            mission.set_environment(env)
            if run.model_energy is not None:
                run.model_energy.headwind_mps = env.headwind_mps
        return mission

    async def fly_leg(self) -> None:
        """Step until the leg's mission arrives (or fails: :class:`MissionFailed`)."""
        d, run = self.d, self.run
        mission = run.mission
        assert mission is not None
        stale = d.cfg.mission.stale_after_s
        while True:
            mission = await self.apply_commands(mission)
            sample = await d.link.next_sample(stale)
            if sample is None:
                continue  # the set-point loop acts on stale telemetry
            result = await self.step(sample)
            self.handle_events(sample, result)
            if not any(isinstance(ev, TelemetryRejected) for ev in result.events):
                d.setpoint = result.setpoint
            if mission.phase is Phase.ARRIVED:
                return
            if mission.phase is Phase.FAILED:
                raise MissionFailed(f"no feasible plan, stopped {mission.remaining_m:.1f} m before B")

    async def hold(self) -> None:
        """From the arrival to the hand-back: keep flying the mission's hold at its goal. Its
        set-point cancels PX4's wound-up velocity integrator while that bleeds; a frozen set-point
        would let the vehicle drift off as the integrator runs down. Commands wait for the worker."""
        d, run = self.d, self.run
        mission = run.mission
        assert mission is not None
        stale = d.cfg.mission.stale_after_s
        try:
            while mission.phase is not Phase.FAILED:
                sample = await d.link.next_sample(stale)
                if sample is None:
                    continue
                result = await self.step(sample)
                self.handle_events(sample, result)
                if not any(isinstance(ev, TelemetryRejected) for ev in result.events):
                    d.setpoint = result.setpoint
        except Exception as exc:  # the last set-point stays; the settle wait is bounded
            d.log("mission.hold_failed", level="warning", error=str(exc))

    def handle_events(self, sample: Sample, result: StepResult) -> None:
        d, run = self.d, self.run
        for ev in result.events:
            if isinstance(ev, Replanned):
                stream = run.stream
                if stream is not None and d.sm.streaming:
                    # A new decision goes out now, not at the next tick of the set-point loop.
                    sp = result.setpoint
                    stream.post(sp.velocity_ned_mps, sp.yaw_deg)
                    run.replan_latency_ms.append((clock.now() - sample.t_s) * 1000.0)
                log_row(d, f"replan at boundary {ev.boundary}", decision_mps=ev.result.decision_mps,
                        sweep_ms=ev.result.sweep_s * 1000.0)  # fmt: skip
            elif isinstance(ev, TelemetryRejected):
                run.rejected_samples += 1
                log_row(d, f"telemetry rejected: {ev.field} {ev.reason}", position=False)
                if run.rejected_samples == 1 or run.rejected_samples % 100 == 0:
                    d.log("telemetry.rejected", level="warning", field=ev.field, reason=ev.reason,
                          count=run.rejected_samples)  # fmt: skip
            elif isinstance(ev, WindLearned):
                self._wind_learned(ev)
            elif isinstance(ev, WindRejected):  # PX4's wind estimate refused (or taken again), and why
                d.log("wind.autopilot", level="info" if ev.used else "warning", used=ev.used, reason=ev.reason,
                      autopilot_mps=round(ev.autopilot_mps, 2),
                      tilt_mps=None if ev.tilt_mps is None else round(ev.tilt_mps, 2))  # fmt: skip
                log_row(d, f"wind: {ev.reason}")
            elif isinstance(ev, PlanFailed):
                d.log("mission.plan_failed", level="warning", error=ev.message)
                log_row(d, f"plan failed: {ev.message}")
            elif isinstance(ev, PhaseChanged):
                self._phase_changed(ev)

    def _phase_changed(self, ev: PhaseChanged) -> None:
        sm = self.d.sm
        if ev.new is Phase.FINAL and sm.state is State.TRANSPORT:
            sm.to(State.FINAL, ev.reason)
        elif ev.new is Phase.TRANSPORT and sm.state is State.FINAL:
            sm.to(State.TRANSPORT, ev.reason)
        elif ev.new in (Phase.BRAKING, Phase.FAILED):
            self.d.log("mission.braking" if ev.new is Phase.BRAKING else "mission.stopped",
                       level="warning", reason=ev.reason)  # fmt: skip

    def _wind_learned(self, ev: WindLearned) -> None:
        """Build the learned wind's tables in a worker thread (never on the loop); the mission
        worker hands them to the mission once built, unless a newer wind was learned meanwhile."""
        d, run = self.d, self.run
        d.log("wind.learned", headwind_mps=ev.headwind_mps, step_mps=ev.step_mps, source=ev.source)
        log_row(d, f"wind learned: {ev.headwind_mps:+.1f} m/s head wind")
        run.wanted_env = env = ev.env
        planner, mission = d._planner, run.mission
        assert planner is not None and mission is not None
        remaining = max(mission.remaining_m, env.interval_m) if math.isfinite(mission.remaining_m) else env.interval_m
        lam = mission.lam

        async def build() -> None:
            try:
                await asyncio.to_thread(planner.replan, 0.0, remaining, lam, env)
            except Exception as exc:  # the old environment keeps flying
                d.log("wind.tables_failed", level="warning", headwind_mps=env.headwind_mps, error=str(exc))
                return
            if run.wanted_env is env:
                run.pending_env = env

        self.spawn(build(), "wind-tables")

    def spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = self.group.create_task(coro, name=name)
        self.tasks.append(task)
        return task

    def cancel_all(self) -> None:
        for task in self.tasks:
            task.cancel()
