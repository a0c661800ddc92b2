"""Ending a mission, exactly once: stop the plan runner, brake, Hold/Land/Return where that is
ours to command, and write the summary — also when the daemon is stopping (SIGTERM) and the
end has only ``close``'s budget: the summary is then written and journalled however far the
vehicle commands got (:meth:`Ending.stop`)."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.errors import LinkError
from rtdpd.mission import Setpoint
from rtdpd.service.envelope_watch import END_HOLD, END_LAND
from rtdpd.service.flight_rows import log_closed, log_row
from rtdpd.service.legs import end_leg
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRun, build_summary

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: While the daemon stops: how long the plan runner may take to stop, and a Hold to go out.
_STOPPING_TASK_S = 0.3
_STOPPING_HOLD_S = 1.0


class Ending:
    """The one owner of a mission's end: its task (awaited by :meth:`end_mission` and
    :meth:`stop`), and the landing's logger that keeps the log open after it."""

    def __init__(self, d: Daemon) -> None:
        self.d = d
        self.task: asyncio.Task[None] | None = None
        self._stopping = False

    @property
    def busy(self) -> bool:
        return self.task is not None and not self.task.done()

    async def end_mission(self, kind: str, reason: str, *, link_down: bool = False) -> None:
        """End the current mission once (``kind``: ``abort``, ``handover`` or ``battery``) and wait for it."""
        self.request(kind, reason, link_down=link_down)
        if self.task is not None:
            await asyncio.shield(self.task)

    def request(self, kind: str, reason: str, *, link_down: bool = False) -> None:
        """From anywhere on the loop: end the mission; the first reason wins."""
        if self.busy:
            return
        d = self.d
        run = d.run
        if run is None or run.outcome is not None or not d.sm.active:
            return
        self.task = asyncio.create_task(self._end(run, kind, reason, link_down), name="mission-end")

    async def stop(self, budget_s: float) -> None:
        """The daemon stops: end the mission within ``budget_s`` (a Hold where it is ours,
        briefly), and whatever happens, the summary is written and in the journal."""
        self._stopping = True
        if self.d.sm.active:
            self.request("abort", "daemon stopping")
        task = self.task
        if task is None or task.done():
            return
        await asyncio.wait({task}, timeout=max(0.0, budget_s - 0.1))
        if not task.done():  # its finally writes the summary
            task.cancel()
            await asyncio.wait({task}, timeout=0.1)

    async def _end(self, run: MissionRun, kind: str, reason: str, link_down: bool) -> None:
        d = self.d
        stream = run.stream
        end_state = State.HANDED_OVER if kind == "handover" else State.ABORTED
        try:
            if kind == "handover" or link_down:
                # PX4 has the vehicle (or nobody can reach it): not one more set-point from us.
                d.setpoint = None
                if stream is not None:
                    stream.silence()
            elif stream is not None:
                d.setpoint = Setpoint((0.0, 0.0, 0.0), 0.0, "stop: mission ending")
            await self._stop_runner()
            if kind in ("battery", END_HOLD) and not link_down and not self._stopping:
                await self._brake(run)  # still streaming the stop set-point: PX4's own limits brake
            run.outcome = f"{end_state.value}: {reason}"
            d.sm.to(end_state, reason)
            landing = await self._vehicle_action(run, kind, reason, link_down)
            d.setpoint = None
            if stream is not None:
                stream.silence()
            await self.finish(run, landing=landing)
        finally:
            if run.outcome is None:  # cancelled before it was said: say it now
                run.outcome = f"{end_state.value}: {reason}"
                d.sm.to(end_state, reason)
            if stream is not None:
                stream.silence()
            if run.summary is None:  # cancelled (close's budget ran out): the summary all the same
                self._summarise(run)
                log, run.log = run.log, None
                if log is not None:
                    log_closed(d, log, run, log.close(run.summary))

    async def _stop_runner(self) -> None:
        d = self.d
        task = d._fly_task
        if task is None or task.done() or task is asyncio.current_task():
            return
        task.cancel()
        done, _ = await asyncio.wait({task}, timeout=_STOPPING_TASK_S if self._stopping else 2.0)
        if not done:  # a bug of ours: say where it hangs, and end the mission anyway
            d.log("mission.task_stuck", level="error", stack=repr(task.get_stack(limit=3)))

    async def _vehicle_action(self, run: MissionRun, kind: str, reason: str, link_down: bool) -> bool:
        """Hold, Land or the battery's action, only where PX4 is in a mode we put it in. True: it lands."""
        d = self.d
        if link_down:
            return False
        if kind == "battery":  # battery.action: the link's may-we-command policy decides, as for Hold
            return bool(await d.link.act_if_offboard(d.cfg.battery.action, reason, switched_s=run.offboard_acked_s,
                                                     event="vehicle.battery_action"))  # fmt: skip
        if kind == END_LAND:
            return bool(await d.link.land_if_offboard(reason, run.offboard_acked_s))
        if kind not in ("abort", END_HOLD):
            return False
        try:
            async with asyncio.timeout(_STOPPING_HOLD_S if self._stopping else None):
                if run.takeoff_sent_s is not None and run.offboard_acked_s is None:
                    # Aborted during our take-off: only a heartbeat heard after PX4 acknowledged it tells
                    # its mode (before: TAKEOFF is believed); Hold over PX4's own Hold is harmless.
                    acked = run.takeoff_acked_s if run.takeoff_acked_s is not None else clock.now()
                    await d.link.hold_if_offboard(reason, ours=("TAKEOFF", "HOLD"), switched_s=acked,
                                                  switched_to="TAKEOFF")  # fmt: skip
                else:
                    await d.link.hold_if_offboard(reason, ours=("OFFBOARD", "TAKEOFF"),
                                                  switched_s=run.offboard_acked_s)  # fmt: skip
        except TimeoutError:
            d.log("vehicle.hold_unanswered", level="error", reason=reason,
                  error=f"no answer to Hold within {_STOPPING_HOLD_S:g} s while the daemon stops")  # fmt: skip
        except LinkError as exc:
            d.log("vehicle.hold_failed", level="error", reason=reason, error=str(exc))
        return False

    async def _brake(self, run: MissionRun, max_s: float = 10.0) -> None:
        """Zero set-points until the vehicle is (nearly) at rest, bounded, while PX4 stays in OFFBOARD."""
        link = self.d.link
        deadline = clock.now() + max_s
        while clock.now() < deadline and run.offboard_acked_s is not None:
            s, snap = link.sample, link.snapshot()
            left = snap.mode_trusted and snap.flight_mode != "OFFBOARD"
            if s is None or left or math.hypot(*s.velocity_ned_mps[:2]) < 0.3:
                return
            await asyncio.sleep(0.05)

    def _summarise(self, run: MissionRun) -> dict[str, Any]:
        """The summary (once): in the run, the status and the journal, before any file is written."""
        d = self.d
        if run.summary is not None:
            return run.summary
        end_leg(d, run)
        summary = build_summary(run, d.cfg, battery_pct=d.link.snapshot().battery_pct, log_error=d.log_error)
        run.summary = summary
        d.last_summary = summary
        level = "info" if run.arrived and run.outcome == "arrived" else "warning"
        d.log("mission.summary", level=level, **{k: v for k, v in summary.items() if k != "settings"})
        return summary

    async def finish(self, run: MissionRun, *, landing: bool = False) -> None:
        """The summary and the flight log of a mission that has ended (once). ``landing``: the
        log stays open, logging the landing, until PX4 reports the vehicle down (bounded);
        the summary file is written then."""
        if run.summary is not None:
            return
        summary = self._summarise(run)
        spawned = (
            landing
            and run.log is not None
            and not self._stopping
            and self.d._tasks.spawn(self._log_landing(run, summary), "log-landing", key="log-landing") is not None
        )
        if spawned:
            return
        log, run.log = run.log, None
        if log is not None:
            ok = await asyncio.to_thread(log.close, summary)
            log_closed(self.d, log, run, ok)

    @property
    def logging_landing(self) -> bool:
        return self.d._tasks.running("log-landing")

    async def _log_landing(self, run: MissionRun, summary: dict[str, Any]) -> None:
        """Rows of phase ``landing`` until PX4 says landed or disarmed (at most 60 s plus 1 s per
        metre of height), then the log's end and the summary file."""
        d = self.d
        period = 1.0 / d.cfg.service.log_rate_hz
        snap = d.link.snapshot()
        deadline = clock.now() + 60.0 + max(0.0, snap.relative_altitude_m)
        try:
            while clock.now() < deadline:
                snap = d.link.snapshot()
                if not snap.armed or not snap.in_air:
                    run.landed_s = clock.now()
                    log_row(d, f"landed: {'disarmed' if not snap.armed else 'on the ground'}", run=run,
                            phase="landing")  # fmt: skip
                    break
                log_row(d, run=run, phase="landing")
                await asyncio.sleep(period)
        finally:
            log, run.log = run.log, None
            if log is not None:
                if run.landed_s is not None:
                    summary = {**summary, "landed_s": round(run.landed_s - run.accepted_s, 3)}
                ok = await asyncio.to_thread(log.close, summary)
                log_closed(d, log, run, ok)
