"""What a leg's :class:`TransportMission` reports while it flies, turned into states, journal
lines and log rows: replans (sent at once), rejected telemetry, a learned wind (its tables built
in a task of the plan runner's TaskGroup), PX4's wind refused, a plan that failed, the phases."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Coroutine, Sequence
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.mission import Phase, PhaseChanged, PlanFailed, Replanned, Sample, Setpoint, TelemetryRejected, WindLearned
from rtdpd.mission.wind import WindRejected
from rtdpd.service.flight_rows import log_row
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


class MissionEvents:
    """The mission's events of one run; the run's own tasks (cancelled when it ends)."""

    def __init__(self, d: Daemon, run: MissionRun, group: asyncio.TaskGroup) -> None:
        self.d = d
        self.run = run
        self.group = group
        self.tasks: list[asyncio.Task[None]] = []

    def spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = self.group.create_task(coro, name=name)
        self.tasks.append(task)
        return task

    def cancel_all(self) -> None:
        for task in self.tasks:
            task.cancel()

    def handle(self, sample: Sample | None, setpoint: Setpoint | None, events: Sequence[object]) -> None:
        d, run = self.d, self.run
        for ev in events:
            if isinstance(ev, Replanned):
                stream = run.stream
                if stream is not None and d.sm.streaming and setpoint is not None:
                    # A new decision goes out now, not at the next tick of the set-point loop.
                    stream.post(setpoint.velocity_ned_mps, setpoint.yaw_deg)
                    if sample is not None:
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
        """Build the learned wind's tables in a worker thread (never on the loop); the plan runner
        hands them to the mission once built, unless a newer wind was learned meanwhile."""
        d, run = self.d, self.run
        d.log("wind.learned", headwind_mps=ev.headwind_mps, step_mps=ev.step_mps, source=ev.source)
        log_row(d, f"wind learned: {ev.headwind_mps:+.1f} m/s head wind")
        run.wanted_env = env = ev.env
        mission = run.mission
        assert mission is not None
        planner = mission.planner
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
