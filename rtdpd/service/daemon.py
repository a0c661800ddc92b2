"""``rtdpd serve``: the onboard daemon wiring the mission logic to PX4 — a thin runner.

One event loop owns everything that changes: the state machine (:mod:`.state`), the current
mission's record (:mod:`.summary`) and the set-point of the moment. Each job has one owner:

* **commands** (:mod:`.mission_start`, :mod:`.commands`): whether a mission may start, its battery
  check, the goal, λ and gripper commands, each checked by the rules of :mod:`.admission`;
* the **plan runner** (:mod:`.flight`, :mod:`.flight_return`, :mod:`.worker`): one task per
  mission, owning every task it starts through an :class:`asyncio.TaskGroup`; every telemetry
  sample goes through :class:`TransportMission` on a one-thread executor of the mission's own,
  so a sweep never runs on the loop and a planner that hangs takes only its own thread;
* the **set-point ticker** (:mod:`.ticker`): posts the newest set-point on a deadline clock and
  watches the telemetry, PX4's mode, the link, the envelope and the battery's reserve;
* **ending** (:mod:`.ending`): a mission ends exactly once — the plan runner cancelled and awaited,
  Hold only where PX4 is still in OFFBOARD (a vehicle in Land, Return or a pilot's mode is left
  alone), the stream silenced for good, the state changed, the summary written (also on SIGTERM);
* **views** (:mod:`.status_dict`, :mod:`.flight_rows`): the status and the flight log's rows;
* the **watchdog thread** (:mod:`.watchdog`): Hold and the mission's end when the loop, the
  planner or the set-point sender stalls; a separate object a harness may leave unstarted.

Background tasks that outlive a mission belong to one :class:`~.tasks.TaskSet`, closed by :meth:`Daemon.close`.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from rtdpd import clock
from rtdpd.config import Config, LinkConfig
from rtdpd.errors import MissionRefused, RtdpdError
from rtdpd.io.calls import DaemonThreadPool
from rtdpd.io.flightlog import AutopilotClock, FlightLog, new_log_name
from rtdpd.io.gripper import Gripper
from rtdpd.io.link import MavsdkLink, check_link_free
from rtdpd.io.power import PowerSensor
from rtdpd.io.vehicle_info import VehicleInfo, VehicleInfoReader
from rtdpd.io.vehicle_link import VehicleLink
from rtdpd.logtypes import Log
from rtdpd.mission import MissionSettings, Setpoint, TransportMission
from rtdpd.mission.energy_budget import ReserveWatch, VerticalSpeeds
from rtdpd.planner import Planner, environment_from_config
from rtdpd.planner.tables import Environment
from rtdpd.service import commands, connect, mission_start
from rtdpd.service.ending import Ending
from rtdpd.service.envelope_watch import EnvelopeWatch
from rtdpd.service.flight_rows import log_failed_threadsafe, log_row
from rtdpd.service.ground import tee
from rtdpd.service.ground_mode import GroundModeReset
from rtdpd.service.payload_state import PayloadOnBoard
from rtdpd.service.plan_runner import PlanRunner, fly_mission
from rtdpd.service.planner_calls import MissionFailed, PlannerTimeout
from rtdpd.service.power_watch import PowerWatch
from rtdpd.service.px4_limits import LimitsReading
from rtdpd.service.state import STREAMING, State, StateMachine, Transition
from rtdpd.service.status_dict import daemon_status
from rtdpd.service.summary import MissionRequest, MissionRun
from rtdpd.service.tasks import TaskSet
from rtdpd.service.ticker import Ticker
from rtdpd.service.vehicle_events import GroundWatch
from rtdpd.service.watchdog import Beats, Watchdog

__all__ = ["Daemon", "MissionFailed", "MissionRefused", "MissionRequest", "PlannerTimeout", "State"]


def _quiet_log(event: str, **kw: Any) -> None:
    return None


class Daemon:
    def __init__(
        self,
        cfg: Config,
        *,
        log: Log | None = None,
        plan_fn: Any = None,
        link: Callable[[LinkConfig, Log], VehicleLink] | None = None,
        pool: Callable[[int, str], Executor] = DaemonThreadPool,
        watchdog: bool = True,
    ) -> None:
        """``link`` makes the vehicle link (MAVSDK by default; a virtual link in simulated time);
        ``pool`` makes the mission's one-thread executor (an inline one in simulated time);
        ``watchdog=False`` leaves the watchdog thread unstarted (simulated time: the loop's clock
        jumps while a thread sleeps, so the thread would call a loop that runs every callback in
        order late)."""
        self.cfg = cfg
        # Every event is logged; mission milestones also go to the ground station (STATUSTEXT).
        self.log: Log = tee(log or _quiet_log, self._status_text)
        # Any: VehicleLink.snapshot() returns object (rtdpd/io/vehicle_link.py); the daemon reads a VehicleSnapshot.
        self.link: Any = (link or MavsdkLink)(cfg.link, self.log)
        self._pool = pool
        self.sm = StateMachine(self.log, self._on_transition)
        self.run: MissionRun | None = None
        self.setpoint: Setpoint | None = None
        self.last_summary: dict[str, Any] | None = None
        self.last_log_path: Path | None = None
        self.gripper: Gripper | None = None
        self.gripper_error: str | None = None
        self.payload = PayloadOnBoard(cfg.payload)  # on board between missions too
        self._power: PowerSensor | None = None
        self._power_watch: PowerWatch | None = None  # every power reading judged before it counts
        self._plan_fn = plan_fn
        self._planner: Planner | None = None
        self._env: Environment | None = None
        self._settings = MissionSettings.from_config(cfg, "px4")  # PX4 flies; its own gains replace these
        self._fly_task: asyncio.Task[None] | None = None  # the plan runner's task (rtdpd.service.plan_runner)
        self._runner: PlanRunner | None = None  # the plan runner, while it flies: the commands' one consumer
        self._ending = Ending(self)  # the one owner of a mission's end
        self._ticker = Ticker(self)  # the set-point loop and its checks
        self._tasks = TaskSet(self.log)  # background tasks, closed by close()
        self._ground_mode = GroundModeReset()  # PX4's OFFBOARD after disarming on the ground -> Hold
        self._loop: asyncio.AbstractEventLoop | None = None
        self._beat_s = clock.now()
        self._busy_since: float | None = None
        self.log_error: str | None = None
        self.autopilot_clock = AutopilotClock()  # for the flight log's autopilot_time_s
        self._vertical = VerticalSpeeds.from_config(cfg)  # PX4's climb/descent speeds, read at start
        self._budget: tuple[MissionRequest, ReserveWatch] | None = None  # the last start's battery check
        self.px4_limits: LimitsReading | None = None  # PX4's limits, read at connect
        self._envelope = EnvelopeWatch(cfg)  # the flight envelope of the leg being flown
        self._ground_watch = GroundWatch()  # the journal's "landed" and "disarmed" lines
        self.vehicle_info: VehicleInfo | None = None  # PX4's firmware and vehicle type, once known
        self._identity = VehicleInfoReader(self.link)
        self._watchdog = Watchdog(
            cfg.service.watchdog_s, self._beats, self._watchdog_hold, self._watchdog_fire, self.log
        )
        self._watchdog_on = watchdog

    # ------------------------------------------------------------------ views

    @property
    def state(self) -> State:
        return self.sm.state

    @property
    def reason(self) -> str:
        return self.sm.reason

    @property
    def logging_landing(self) -> bool:
        """The last mission's log is still open, logging its landing (its summary file comes after)."""
        return self._ending.logging_landing

    @property
    def mission(self) -> TransportMission | None:
        return self.run.mission if self.run is not None else None

    @property
    def mission_running(self) -> bool:
        """The plan runner or the end of the last mission has not finished yet."""
        return (self._fly_task is not None and not self._fly_task.done()) or self._ending.busy

    def status(self) -> dict[str, Any]:
        """What the daemon knows, JSON-ready; ``None`` wherever it does not know (rtdpd status
        prints it: rtdpd/service/status_text.py)."""
        return daemon_status(self)

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        """Connect, check the vehicle, and start the background tasks (cancellable at any point)."""
        # The process's settings (switch interval, default executor) are its owner's: see
        # rtdpd.service.process.configure_process, called by serve, demo and the test benches.
        self._loop = asyncio.get_running_loop()
        self.sm.bind_to_this_thread()
        cfg = self.cfg
        await self._tasks.open()
        self.sm.to(State.CONNECTING, "building the planner's tables")  # status says so meanwhile
        planner = self._planner = Planner.from_config(cfg)
        env = self._env = environment_from_config(cfg)
        await asyncio.to_thread(planner.tables, env)  # built once, before any flight
        check_link_free(cfg.link.url)
        self.sm.to(State.CONNECTING, f"connecting to {cfg.link.url}")
        await self.link.connect()
        self.log("link.connected", url=cfg.link.url)
        self._tasks.spawn(connect.identify(self), "vehicle-info")
        await connect.watch_autopilot_clock(self)
        self._tasks.spawn(self._ticker.run(), "setpoint-loop")
        if self._watchdog_on:
            self._watchdog.start()
        self.sm.to(State.CONNECTING, "waiting for health")
        await self.link.wait_healthy(cfg.link.health_timeout_s, on_wait=self._waiting_for)
        params = await self.link.check_offboard_safety()
        self.log("link.params_ok", **params)
        await connect.read_velocity_gains(self)
        await connect.apply_px4_limits(self)
        px4_z = await self.link.read_floats(("MPC_TKO_SPEED", "MPC_Z_VEL_MAX_DN", "MPC_LAND_SPEED"))
        self._vertical = VerticalSpeeds.from_config(self.cfg, px4_z)
        await self.link.set_rates(cfg.link.telemetry_rate_hz)
        await connect.open_devices(self)
        deadline = clock.now() + 3.0
        while not self.link.snapshot().mode_trusted and clock.now() < deadline:
            await asyncio.sleep(0.05)  # a heartbeat's flight mode, at most a second away
        await self.link.settle_discovery()  # every autopilot on the link heard; more than one with auto refuses
        self._tasks.spawn(self.link.watch_systems(), "link-systems")
        if self.link.snapshot().in_air:
            # Never resume an old mission (PX4 would go back to OFFBOARD by itself), and never
            # cancel a Land or Return that PX4 began when the last daemon died.
            await self.link.hold_if_offboard("started with the vehicle in the air", wait_mode_s=3.0)
        self.sm.to(State.IDLE, "ready")

    def _status_text(self, text: str, level: str) -> None:
        link = getattr(self, "link", None)
        if link is not None:
            link.status_text(text, level)

    def _waiting_for(self, why: str) -> None:
        self.sm.to(State.CONNECTING, f"waiting for health: {why}")

    async def close(self, budget_s: float = 1.8) -> None:
        """End any mission (Hold where it flies) and release everything, within about ``budget_s``:
        the mission's summary is written and journalled whatever the vehicle answers."""
        t0 = clock.now()
        await self._ending.stop(max(0.2, budget_s - 0.6))
        task = self._fly_task
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait({task}, timeout=0.2)
        await self._tasks.close(timeout_s=0.2)
        self._watchdog.stop()
        run = self.run
        if run is not None and run.stream is not None:
            run.stream.silence()
        left = max(0.1, budget_s - (clock.now() - t0))
        for device in (self._power, self.gripper):
            if device is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(device.close(), min(0.5, left / 2))
        await self.link.close()

    # ------------------------------------------------------------------ commands

    def start_mission(self, req: MissionRequest) -> None:
        """Accept a mission or raise :class:`MissionRefused` saying why (nothing changes then)."""
        mission_start.refuse_start(self, req)
        snap = self.link.snapshot()
        run = MissionRun(req, battery_start_pct=snap.battery_pct, start_mode=snap.flight_mode)
        if self._budget is not None and self._budget[0] is req:
            run.battery = self._budget[1]  # check_battery judged this very request
        self.run = run
        self._watchdog.rearm()
        self.setpoint = None
        first = State.TAKEOFF if req.takeoff else State.STARTING
        self.sm.to(first, f"mission accepted: λ {req.lam:g}, goal {req.goal_ne_m[0]:g} N {req.goal_ne_m[1]:g} E")
        self._fly_task = asyncio.create_task(fly_mission(self, run), name="mission")

    async def check_battery(self, req: MissionRequest) -> None:
        """Refuse (MissionRefused, both numbers) a mission the battery cannot fly above its
        reserve; the prediction is planned off the loop, bounded. Call before start_mission."""
        self._budget = None
        watch = await mission_start.check_battery(self, req)
        if watch is not None:
            self._budget = (req, watch)

    def goal_from_gps(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """A WGS-84 goal as metres north, east of the mission start (or of here, before one)."""
        return commands.goal_from_gps(self, lat_deg, lon_deg)

    def set_goal(self, goal_ne_m: tuple[float, float]) -> None:
        commands.set_goal(self, goal_ne_m)

    def set_lambda(self, lam: float) -> None:
        commands.set_lambda(self, lam)

    async def abort(self, reason: str = "abort requested") -> str:
        """End the mission with Hold where PX4 is in OFFBOARD; say what was done."""
        if not self.sm.active:
            return "nothing to abort: no mission is running"
        await self.end_mission("abort", reason)
        return f"aborted ({self.sm.state.value}: {self.sm.reason})"

    async def gripper_command(self, action: str, force: bool = False) -> dict[str, Any]:
        """``grab``, ``release`` or ``status`` on the configured gripper (rtdpd.service.commands)."""
        return await commands.gripper_command(self, action, force)

    async def end_mission(self, kind: str, reason: str, *, link_down: bool = False) -> None:
        """End the current mission once (``kind``: ``abort``, ``handover`` or ``battery``) and wait for it."""
        await self._ending.end_mission(kind, reason, link_down=link_down)

    # ------------------------------------------------------------------ the flight log

    def _on_transition(self, t: Transition) -> None:
        if self.run is not None:
            log_row(self, f"{t.new.value}: {t.reason}")

    def _open_log(self, run: MissionRun) -> None:
        try:
            run.log = FlightLog(self.cfg.service.log_dir, new_log_name(),
                                on_error=lambda message: log_failed_threadsafe(self, message))  # fmt: skip
        except RtdpdError as exc:
            self.log_error = str(exc)
            self.log("flightlog.unavailable", level="error", error=str(exc))
            return
        self.last_log_path = run.log.path

    def _log_row(self, event: str | None = None, **kw: Any) -> None:
        """One flight-log row (rtdpd.service.flight_rows.log_row)."""
        log_row(self, event, **kw)

    def _end_leg(self, run: MissionRun) -> None:
        from rtdpd.service.legs import end_leg

        end_leg(self, run)

    # ------------------------------------------------------------------ watchdog hooks (its thread)

    def _beats(self) -> Beats:
        run = self.run
        stream = run.stream if run is not None else None
        return Beats(
            streaming=self.sm.state in STREAMING and stream is not None and not stream.silenced,
            loop_s=self._beat_s,
            planner_busy_since_s=self._busy_since,
            last_send_s=stream.last_send_s if stream is not None else None,
        )

    def _watchdog_hold(self) -> bool:
        run = self.run
        return bool(self.link.hold_nowait(switched_s=run.offboard_acked_s if run is not None else None))

    def _watchdog_fire(self, reason: str) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._ending.request, "abort", f"watchdog: {reason}")
