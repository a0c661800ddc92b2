"""``rtdpd serve``: the onboard daemon wiring the mission logic to PX4.

One event loop owns everything that changes: the state machine (:mod:`.state`), the current
mission's record (:mod:`.summary`) and the set-point of the moment. Around it:

* the **mission worker** (a coroutine) feeds every new telemetry sample to
  :class:`TransportMission` on a one-thread executor of the mission's own, so a sweep or a
  table build never runs on the loop and a planner that hangs takes only its own thread;
* the **set-point loop** ticks on a deadline clock, posts the newest set-point to the
  mission's :class:`OffboardStream` (which never blocks), and watches: telemetry that cannot
  be trusted for ``mission.stale_after_s`` (Hold), PX4 leaving OFFBOARD without being asked
  (hand over, stop streaming), the link's age, the battery (its reserve: the energy used plus
  the predicted remainder, :mod:`rtdpd.mission.energy_budget`); an exception in a tick is logged
  and the loop goes on;
* the **watchdog thread** (:mod:`.watchdog`) commands Hold and asks the loop to end the
  mission when the loop, the planner or the set-point sender stalls.

A mission ends exactly once, through :meth:`Daemon.end_mission`: the mission task is
cancelled and awaited, Hold is commanded only where PX4 is still in OFFBOARD (a vehicle in
Land, Return or a pilot's mode is left alone), the stream is silenced for good, the state
changes, and the summary is written. A new mission is refused until that has finished.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import math
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any

from rtdpd import clock
from rtdpd.config import Config, LinkConfig, replace_in
from rtdpd.errors import DeviceError, GripperError, LinkError, MissionRefused, RtdpdError
from rtdpd.io.calls import DaemonThreadPool, bounded
from rtdpd.io.flightlog import AutopilotClock, FlightLog, new_log_name, utc_iso
from rtdpd.io.gripper import open_gripper
from rtdpd.io.link import MavsdkLink, VehicleSnapshot, check_link_free
from rtdpd.io.power import open_power
from rtdpd.io.realtime import sender_settings
from rtdpd.io.vehicle_info import VehicleInfo, VehicleInfoReader
from rtdpd.io.vehicle_link import VehicleLink
from rtdpd.logtypes import Log
from rtdpd.mission import (
    MissionSettings,
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    Sample,
    Setpoint,
    StepResult,
    TelemetryRejected,
    TransportMission,
    WindLearned,
)
from rtdpd.mission.energy_budget import BatteryBudget, ReserveWatch, VerticalSpeeds, energy_used, judge, predict_mission
from rtdpd.mission.energy_mismatch import mismatch as energy_mismatch
from rtdpd.mission.wind import WindRejected
from rtdpd.physics.geo import GeoReference
from rtdpd.planner import Planner, course_environment, environment_from_config
from rtdpd.service import admission, payload_gone
from rtdpd.service.envelope_watch import END_HOLD, END_LAND, EnvelopeWatch, end_kind, land_if_offboard
from rtdpd.service.ground import tee
from rtdpd.service.ground_mode import GroundModeReset, offboard_on_ground
from rtdpd.service.payload_state import PayloadOnBoard, apply_payload_state, payload_heard
from rtdpd.service.power_watch import PowerWatch
from rtdpd.service.px4_limits import LimitsReading, read_px4_limits
from rtdpd.service.state import READY, STREAMING, State, StateMachine, Transition
from rtdpd.service.status_view import FRAMES, mission_view, phase, px4_activity
from rtdpd.service.summary import (
    ENERGY_KEYS,
    Leg,
    MissionRequest,
    MissionRun,
    ModelEnergy,
    build_summary,
    energy_figures,
    leg_figures,
)
from rtdpd.service.vehicle_events import GroundWatch
from rtdpd.service.watchdog import Beats, Watchdog

__all__ = ["Daemon", "MissionRefused", "MissionRequest", "State"]


#: Flight modes in which a mission may take over the vehicle (PX4's own or a pilot's
#: controlled hover); never Land, Return, Mission or another controller's Offboard.
_START_MODES = frozenset({"HOLD", "POSCTL", "ALTCTL", "READY", "MANUAL", "STABILIZED"})


#: States whose energy is counted, measured and predicted alike: the transport and the hover at
#: its goal (the EPM's release there included).
_COUNTED = frozenset({State.TRANSPORT, State.FINAL, State.AT_GOAL, State.RELEASING})

#: After PX4 acknowledged OFFBOARD, heartbeats this old may still show the mode before it
#: (MAVSDK's own offboard plugin waits as long before it believes one).
_STALE_HEARTBEAT_S = 3.0

#: The battery check's planning at mission start (tens of ms; a new table build takes longer).
_PREDICT_TIMEOUT_S = 10.0


def _rounded(x: float, digits: int = 2) -> float | None:
    return round(x, digits) if math.isfinite(x) else None


def _kj(energy_j: float | None) -> str:
    return f"{energy_j / 1000.0:.2f} kJ" if energy_j is not None else "unknown"


def _quiet_log(event: str, **kw: Any) -> None:
    return None


class MissionFailed(RtdpdError):
    """The mission logic cannot go on (no feasible plan from rest); the message says why."""


class Daemon:
    def __init__(
        self,
        cfg: Config,
        *,
        log: Log | None = None,
        plan_fn: Any = None,
        link: Callable[[LinkConfig, Log], VehicleLink] | None = None,
        pool: Callable[[int, str], Executor] = DaemonThreadPool,
    ) -> None:
        """``link`` makes the vehicle link (MAVSDK by default; a virtual link in simulated time);
        ``pool`` makes the mission's one-thread executor (an inline one in simulated time)."""
        self.cfg = cfg
        # Every event is logged; mission milestones also go to the ground station (STATUSTEXT).
        self.log: Log = tee(log or _quiet_log, self._status_text)
        self.link: Any = (link or MavsdkLink)(cfg.link, self.log)
        self._pool = pool
        self.sm = StateMachine(self.log, self._on_transition)
        self.run: MissionRun | None = None
        self.setpoint: Setpoint | None = None
        self.last_summary: dict[str, Any] | None = None
        self.last_log_path: Any = None
        self.gripper: Any = None
        self.gripper_error: str | None = None
        self.payload = PayloadOnBoard(cfg.payload)  # on board between missions too
        self._power: Any = None
        self._power_watch: PowerWatch | None = None  # every power reading judged before it counts
        self._plan_fn = plan_fn
        self._planner: Planner | None = None
        self._env: Any = None
        self._settings = MissionSettings.from_config(cfg, "px4")  # PX4 flies; its own gains replace these
        self._fly_task: asyncio.Task[None] | None = None
        self._end_task: asyncio.Task[None] | None = None
        self._aux_task: asyncio.Task[Any] | None = None
        self._ground_mode = GroundModeReset()  # PX4's OFFBOARD after disarming on the ground -> Hold
        self._ground_task: asyncio.Task[Any] | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._beat_s = clock.now()
        self._busy_since: float | None = None
        self._link_up = False
        self._link_lost_s: float | None = None
        self._port_gone: str | None = None  # a serial device that vanished and has not been reopened
        self._reopen_task: asyncio.Task[None] | None = None
        self._warned: set[str] = set()
        self.log_error: str | None = None
        self._tick_errors = 0
        self.autopilot_clock = AutopilotClock()  # for the flight log's autopilot_time_s
        self._landing_task: asyncio.Task[None] | None = None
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
        return self._landing_task is not None and not self._landing_task.done()

    @property
    def mission(self) -> TransportMission | None:
        return self.run.mission if self.run is not None else None

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        """Connect, check the vehicle, and start the background tasks (cancellable at any point)."""
        # The process's settings (switch interval, default executor) are its owner's: see
        # rtdpd.service.process.configure_process, called by serve, demo and the test benches.
        self._loop = asyncio.get_running_loop()
        self.sm.bind_to_this_thread()
        cfg = self.cfg
        self.sm.to(State.CONNECTING, "building the planner's tables")  # status says so meanwhile
        self._planner = Planner.from_config(cfg)
        self._env = environment_from_config(cfg)
        await asyncio.to_thread(self._planner.tables, self._env)  # built once, before any flight
        check_link_free(cfg.link.url)
        self.sm.to(State.CONNECTING, f"connecting to {cfg.link.url}")
        await self.link.connect()
        self.log("link.connected", url=cfg.link.url)
        self._tasks.append(asyncio.create_task(self._identify(), name="vehicle-info"))
        await self._subscribe_autopilot_clock()
        self._tasks.append(asyncio.create_task(self._setpoint_loop(), name="setpoint-loop"))
        self._watchdog.start()
        self.sm.to(State.CONNECTING, "waiting for health")
        await self.link.wait_healthy(cfg.link.health_timeout_s, on_wait=self._waiting_for)
        params = await self.link.check_offboard_safety()
        self.log("link.params_ok", **params)
        await self._read_velocity_gains()
        await self._apply_px4_limits()
        px4_z = await self.link.read_floats(("MPC_TKO_SPEED", "MPC_Z_VEL_MAX_DN", "MPC_LAND_SPEED"))
        self._vertical = VerticalSpeeds.from_config(cfg, px4_z)
        await self.link.set_rates(cfg.link.telemetry_rate_hz)
        await self._open_devices()
        deadline = clock.now() + 3.0
        while not self.link.snapshot().mode_trusted and clock.now() < deadline:
            await asyncio.sleep(0.05)  # a heartbeat's flight mode, at most a second away
        await self.link.settle_discovery()  # every autopilot on the link heard; more than one with auto refuses
        self._tasks.append(asyncio.create_task(self.link.watch_systems(), name="link-systems"))
        snap = self.link.snapshot()
        if snap.in_air:
            # Never resume an old mission (PX4 would go back to OFFBOARD by itself), and never
            # cancel a Land or Return that PX4 began when the last daemon died.
            await self.link.hold_if_offboard("started with the vehicle in the air", wait_mode_s=3.0)
        self.sm.to(State.IDLE, "ready")

    async def _identify(self) -> None:
        """The journal's line on the vehicle: PX4's firmware version and the vehicle type (bounded)."""
        info = self.vehicle_info = await self._identity.read()
        self.log("vehicle.identified", level="info" if info.firmware else "warning", firmware=info.firmware,
                 autopilot=info.autopilot, vehicle=info.vehicle, system_id=self.link.system_id,
                 **({"error": info.error} if info.error else {}))  # fmt: skip

    def _status_text(self, text: str, level: str) -> None:
        link = getattr(self, "link", None)
        if link is not None:
            link.status_text(text, level)

    async def _subscribe_autopilot_clock(self) -> None:
        """PX4's boot clock for the flight log (see AutopilotClock); a log without it still flies."""
        try:
            await self.link.watch_autopilot_clock(self.autopilot_clock.observe)
        except Exception as exc:
            self.log("flightlog.no_autopilot_time", level="warning", error=str(exc))

    def _waiting_for(self, why: str) -> None:
        self.sm.to(State.CONNECTING, f"waiting for health: {why}")

    async def _open_devices(self) -> None:
        cfg = self.cfg
        self.gripper = open_gripper(cfg.gripper, self.link.system)
        if cfg.gripper.backend != "none":
            # "A serial gripper is opened and asked its status when the daemon starts."
            try:
                async with asyncio.timeout(self.gripper.open_timeout_s + 1.0):
                    await self.gripper.open()
            except (DeviceError, TimeoutError) as exc:
                self.gripper_error = str(exc) or "no answer"
                self.log("gripper.unavailable", level="error", error=self.gripper_error)
        self._power = open_power(cfg.power, self.link.battery_source())
        await self._power.start()  # never raises: a missing sensor shows in status, the flight uses the model
        if self._planner is not None and self._env is not None:
            self._power_watch = PowerWatch(self._power, cfg, self._planner.model, self._env.air_density_kgm3,
                                           self.log, now_s=clock.now())  # fmt: skip

    async def close(self, budget_s: float = 1.8) -> None:
        """End any mission (Hold where it flies) and release everything, within about ``budget_s``."""
        if self.sm.active:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.end_mission("abort", "daemon stopping"), budget_s)
        elif self._end_task is not None and not self._end_task.done():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(self._end_task), budget_s)
        tasks = (self._fly_task, self._aux_task, self._reopen_task, self._landing_task, self._ground_task)
        for task in (*self._tasks, *tasks):
            if task is not None and not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await asyncio.wait_for(task, 0.5)
        self._watchdog.stop()
        run = self.run
        if run is not None and run.stream is not None:
            run.stream.silence()
        for closer in (getattr(self._power, "close", None), getattr(self.gripper, "close", None)):
            if closer is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(closer(), 0.5)
        await self.link.close()

    # ------------------------------------------------------------------ commands

    def start_mission(self, req: MissionRequest) -> None:
        """Accept a mission or raise :class:`MissionRefused` saying why (nothing changes then)."""
        cfg = self.cfg
        if self.sm.state is State.CONNECTING:
            raise MissionRefused(f"the daemon is not ready yet ({self.sm.reason})")
        try:
            self.link.heard.check()  # link.system_id auto: a second autopilot heard since start
        except LinkError as exc:
            raise MissionRefused(str(exc)) from exc
        if self.sm.state not in READY:
            raise MissionRefused(f"a mission is already running ({self.sm.state.value}); abort it first")
        if not (math.isfinite(req.lam) and 0.0 <= req.lam <= 1.0):
            raise MissionRefused(f"lambda must be within [0, 1], got {req.lam!r}")
        if not all(math.isfinite(g) for g in req.goal_ne_m):
            raise MissionRefused(f"goal must be finite metres north, east; got {req.goal_ne_m!r}")
        lr = req.lambda_return
        if lr is not None and not (req.return_home and math.isfinite(lr) and 0.0 <= lr <= 1.0):
            raise MissionRefused(f"lambda_return must be within [0, 1] and needs return; got {lr!r}")
        dist = math.hypot(*req.goal_ne_m)
        if dist < cfg.mission.arrival_tolerance_m:
            raise MissionRefused("goal is where the vehicle already is")
        if dist > cfg.mission.max_goal_distance_m:
            raise MissionRefused(
                f"goal is {dist:.0f} m away; at most {cfg.mission.max_goal_distance_m:g} m "
                "(mission.max_goal_distance_m)"
            )
        snap = self.link.snapshot()
        if snap.telemetry_age_s > 0.5 * cfg.mission.stale_after_s:
            raise MissionRefused(
                f"no position telemetry from the vehicle for {snap.telemetry_age_s:.1f} s: the link is down"
            )
        if not snap.mode_trusted:
            raise MissionRefused("no fresh flight mode from PX4 yet (the link just came back); try again")
        if any(t is not None and not t.done() for t in (self._fly_task, self._end_task)):
            raise MissionRefused("the previous mission is still ending; try again in a moment")
        if req.takeoff and snap.in_air:
            raise MissionRefused("the vehicle is already in the air: start without --takeoff")
        if not req.takeoff and not snap.in_air:
            raise MissionRefused("the vehicle is on the ground: take off first or pass --takeoff")
        if offboard_on_ground(snap):
            raise MissionRefused(
                "PX4 still shows OFFBOARD from its last landing; the daemon is switching it to Hold: try again"
            )
        if snap.flight_mode not in _START_MODES:
            raise MissionRefused(
                f"PX4 is in {snap.flight_mode}: a mission would override what PX4 or the pilot is doing; "
                "switch to Hold first"
            )
        if snap.battery_pct is not None and snap.battery_pct < cfg.mission.min_battery_percent:
            raise MissionRefused(
                f"battery at {snap.battery_pct:.0f} %, below mission.min_battery_percent "
                f"({cfg.mission.min_battery_percent:g} %)"
            )
        if req.release_at_goal:
            if cfg.gripper.backend == "none":
                raise MissionRefused("--release-at-goal needs a gripper: set gripper.backend (serial or mavlink)")
            if self.gripper_error is not None:
                raise MissionRefused(f"--release-at-goal: the gripper is not available ({self.gripper_error})")
        run = MissionRun(req, battery_start_pct=snap.battery_pct, start_mode=snap.flight_mode)
        if self._budget is not None and self._budget[0] is req:
            run.battery = self._budget[1]  # check_battery judged this very request
        self.run = run
        self._watchdog.rearm()
        self.setpoint = None
        first = State.TAKEOFF if req.takeoff else State.STARTING
        self.sm.to(first, f"mission accepted: λ {req.lam:g}, goal {req.goal_ne_m[0]:g} N {req.goal_ne_m[1]:g} E")
        self._fly_task = asyncio.create_task(self._fly(run), name="mission")

    async def check_battery(self, req: MissionRequest) -> None:
        """Refuse (MissionRefused, both numbers) a mission the battery cannot fly above its
        reserve; the prediction is planned off the loop, bounded. Call before start_mission."""
        await apply_payload_state(self)  # a payload released and not grabbed since: planned without it
        bc, self._budget = self.cfg.battery, None
        snap = self.link.snapshot()
        if not bc.enabled or self.sm.state not in READY or snap.telemetry_age_s > 0.5 * self.cfg.mission.stale_after_s:
            return  # disabled, or start_mission refuses anyway (busy, connecting, no telemetry) and says why
        pct = snap.battery_pct
        if pct is None and self._power_watch is not None and (latest := self._power_watch.accepted()) is not None:
            pct = latest.remaining_pct  # the power sensor's own state of charge
        budget = BatteryBudget(bc.capacity_wh, bc.reserve_pct, pct)
        if not budget.known:
            raise MissionRefused(
                "the battery's remaining charge is unknown (PX4 reports none, nor does the power sensor): the "
                "daemon cannot tell whether the mission fits; check PX4's battery monitor (BAT1_SOURCE, "
                "BAT1_N_CELLS, BAT1_CAPACITY) or set battery.enabled: false to fly without the battery check"
            )
        alt = (req.altitude_m or self.cfg.service.takeoff_altitude_m) if req.takeoff else snap.relative_altitude_m
        goal = req.goal_ne_m
        plan = functools.partial(
            predict_mission, self.cfg, req.lam, math.hypot(*goal), altitude_m=alt, takeoff=req.takeoff,
            return_home=req.return_home, lambda_return=req.lambda_return,
            track_deg=math.degrees(math.atan2(goal[1], goal[0])) % 360.0, speeds=self._vertical,
            planner=self._planner, env=self._env,
        )  # fmt: skip
        try:
            pred = await asyncio.wait_for(asyncio.to_thread(plan), _PREDICT_TIMEOUT_S)
        except TimeoutError as exc:
            raise MissionRefused(f"the energy prediction took over {_PREDICT_TIMEOUT_S:g} s; try again") from exc
        except RtdpdError as exc:
            raise MissionRefused(f"cannot predict the mission's energy: {exc}") from exc
        verdict = judge(pred, bc.check_margin, budget)
        self.log("battery.check", level="info" if verdict.ok else "warning", **verdict.to_json(), **pred.to_json())
        if not verdict.ok:
            raise MissionRefused(verdict.message)
        self._budget = (req, ReserveWatch(pred, budget, bc.check_margin, took_off=req.takeoff))

    def goal_from_gps(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """A WGS-84 goal as metres north, east of the mission start (or of here, before one)."""
        snap = self.link.snapshot()
        s = snap.sample
        if not (math.isfinite(snap.lat_deg) and math.isfinite(snap.lon_deg)) or s is None:
            raise MissionRefused("no global position from the vehicle yet: give the goal as north,east metres")
        here = GeoReference(snap.lat_deg, snap.lon_deg, 0.0)
        north, east, _ = here.to_local(lat_deg, lon_deg, 0.0)
        m = self.mission
        if m is not None and m.start_ned is not None and self.sm.active:
            north += s.position_ned_m[0] - m.start_ned[0]
            east += s.position_ned_m[1] - m.start_ned[1]
        return north, east

    async def _read_velocity_gains(self) -> None:
        """The mission leads PX4's velocity loop (mission/response.py): with the gains this PX4 has."""
        names = ("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC")
        got = await self.link.read_floats(names)
        base = self._settings.px4
        assert base is not None
        gains = dataclasses.replace(
            base,
            p=got.get(names[0], base.p),
            i=got.get(names[1], base.i),
            d=got.get(names[2], base.d),
        )
        if gains.p <= 0.0:
            gains = dataclasses.replace(gains, p=base.p)
        self._settings = dataclasses.replace(self._settings, px4=gains)
        missing = [n for n in names if n not in got]
        if missing:
            self.log("link.px4_gains", level="warning", missing=missing, using="px4 section of the config")
        else:
            self.log("link.px4_gains", **got)

    async def _apply_px4_limits(self) -> None:
        """PX4's speed, acceleration, tilt and climb limits bound the plan and the set-points
        (rtdpd/mission/limits.py): the config, planner and mission settings are rebuilt within them."""
        reading = await read_px4_limits(self.link, self.cfg, self.log)
        self.px4_limits = reading
        if reading.config != self.cfg:
            self.cfg = reading.config
            self._planner = Planner.from_config(self.cfg)
            self._env = environment_from_config(self.cfg)
            await asyncio.to_thread(self._planner.tables, self._env)
        self._settings = dataclasses.replace(MissionSettings.from_config(self.cfg, "px4"), px4=self._settings.px4)

    def _view(self) -> admission.MissionView:
        """What the command rules (rtdpd.service.admission) need to know of the mission now."""
        run, state = self.run, self.sm.state
        if run is None or not self.sm.active:
            return admission.MissionView(state)
        m = run.mission
        return admission.MissionView(
            state, run.leg.name if run.leg is not None else None, run.request.return_home,
            run.pending_goal is not None, run.closed_for, m.remaining_m if m is not None else math.nan,
        )  # fmt: skip

    def set_goal(self, goal_ne_m: tuple[float, float]) -> None:
        run = self.run
        refusal = admission.refuse_goal(self._view())
        if refusal is not None or run is None or run.mission is None:
            raise MissionRefused(refusal or f"no transport in flight ({self.sm.state.value})")
        if not all(math.isfinite(g) for g in goal_ne_m):
            raise MissionRefused(f"goal must be finite metres north, east; got {goal_ne_m!r}")
        m = run.mission
        s = run.mission.guard.last_good
        dist = math.nan
        if m.start_ned is not None and s is not None:
            here = (s.position_ned_m[0] - m.start_ned[0], s.position_ned_m[1] - m.start_ned[1])
            dist = math.hypot(goal_ne_m[0] - here[0], goal_ne_m[1] - here[1])
            if dist > self.cfg.mission.max_goal_distance_m:
                raise MissionRefused(
                    f"the new goal is {dist:.0f} m from the vehicle; at most "
                    f"{self.cfg.mission.max_goal_distance_m:g} m (mission.max_goal_distance_m)"
                )
        self._goal_battery_check(run, goal_ne_m, dist)  # refuses a goal the battery cannot reach
        run.pending_goal = goal_ne_m
        self.log(
            "mission.goal",
            goal_ne_m=list(goal_ne_m),
            old_goal_ne_m=list(m.goal_rel),
            distance_m=round(dist, 1) if math.isfinite(dist) else None,
        )

    def _goal_battery_check(self, run: MissionRun, goal_ne_m: tuple[float, float], to_goal_m: float) -> None:
        """The battery check again for a goal change (MissionRefused, both numbers, when it does not fit)."""
        watch = run.battery
        if watch is None or not self.cfg.battery.enabled:
            return
        if not math.isfinite(to_goal_m):  # no trusted position yet: judge from A, the longer way
            to_goal_m = math.hypot(*goal_ne_m)
        used, _ = energy_used(energy_figures(run))
        returning = run.leg is not None and run.leg.name == "return"
        verdict = watch.goal_change(used, to_goal_m, math.hypot(*goal_ne_m), self.link.snapshot().battery_pct,
                                    returning=returning)  # fmt: skip
        self.log("battery.goal_check", level="info" if verdict.ok else "warning", goal_ne_m=list(goal_ne_m),
                 **verdict.to_json())  # fmt: skip
        if not verdict.ok:
            raise MissionRefused(verdict.message)

    def _tick_power(self, now: float, snap: VehicleSnapshot) -> Any:
        """The power sensor's reading judged (rtdpd.service.power_watch); rejected ones marked in the log."""
        watch = self._power_watch
        if watch is None:
            return None
        flying = snap.in_air and self.sm.state in STREAMING  # not the take-off's spool-up nor the landing
        latest = watch.tick(now, in_air=flying, px4_current_a=snap.battery_a, px4_t_s=snap.battery_t_s)
        for mark in watch.take_marks():
            self._log_row(mark)
        return latest

    def set_lambda(self, lam: float) -> None:
        run = self.run
        refusal = admission.refuse_lambda(self._view())
        if refusal is not None or run is None or run.mission is None:
            raise MissionRefused(refusal or f"no transport in flight ({self.sm.state.value})")
        if not (math.isfinite(lam) and 0.0 <= lam <= 1.0):
            raise MissionRefused(f"lambda must be within [0, 1], got {lam!r}")
        run.pending_lambda = lam
        rem = run.mission.remaining_m
        self.log(
            "mission.lambda",
            **{"lambda": lam, "old_lambda": run.mission.lam},
            remaining_m=round(rem, 1) if math.isfinite(rem) else None,
        )

    async def abort(self, reason: str = "abort requested") -> str:
        """End the mission with Hold where PX4 is in OFFBOARD; say what was done."""
        if not self.sm.active:
            return "nothing to abort: no mission is running"
        await self.end_mission("abort", reason)
        return f"aborted ({self.sm.state.value}: {self.sm.reason})"

    async def gripper_command(self, action: str, force: bool = False) -> dict[str, Any]:
        """``grab``, ``release`` or ``status`` on the configured gripper (GripperError on failure).
        A release in flight (take-off, transport, hand-back) is refused unless ``force``; a
        confirmed release during a mission is the mission's too (rtdpd.service.payload_gone)."""
        if self.gripper is None:
            raise MissionRefused("the daemon is not connected yet: no gripper")
        if action not in ("grab", "release", "status"):
            raise MissionRefused(f"unknown gripper action {action!r}")
        view = self._view()
        refusal = admission.refuse_gripper(view, action, force)
        if refusal is not None:
            self.log("gripper.refused", level="warning", action=action, state=view.state.value, reason=refusal)
            raise MissionRefused(refusal)
        in_flight = action == "release" and admission.release_in_flight(view)
        if in_flight:
            self.log("gripper.forced_release", level="warning", state=view.state.value,
                     remaining_m=_rounded(view.remaining_m, 1), note="--force: it drops in flight")  # fmt: skip
        backend = self.cfg.gripper.backend
        try:
            async with asyncio.timeout(self.cfg.gripper.reply_timeout_s + 2.0):
                result = await getattr(self.gripper, action)()
        except TimeoutError as exc:
            self.log("gripper.failed", level="warning", action=action, backend=backend, error="no answer in time")
            raise GripperError(f"the gripper did not answer {action} in time") from exc
        except DeviceError as exc:
            self.log("gripper.failed", level="warning", action=action, backend=backend, error=str(exc))
            raise
        self.log(
            "gripper.command", action=action, backend=backend, state=result.state.value, reply=result.reply,
            settle_s=result.settle_s, in_air=self.link.snapshot().in_air,
        )  # fmt: skip
        in_mission = self.run is not None and self.sm.active
        payload_heard(self, action, result.confirmed, self.link.snapshot().in_air, in_mission=in_mission)
        if action == "release" and self.run is not None and self.sm.active:
            if result.confirmed:
                payload_gone.released(self, self.run, in_flight=in_flight)
            else:  # MAVLink's IN_PROGRESS: sent, not known to be done
                self.log("payload.release_unconfirmed", level="warning", reply=result.reply,
                         note="the mission keeps the payload's model")  # fmt: skip
        return {"gripper": result.state.value, "reply": result.reply, "settle_s": result.settle_s}

    def status(self) -> dict[str, Any]:
        """What the daemon knows, JSON-ready; ``None`` wherever it does not know (rtdpd status
        prints it: rtdpd/service/status_text.py)."""
        snap = self.link.snapshot()
        s = snap.sample
        run = self.run
        m = self.mission
        heard = s is not None or math.isfinite(snap.mode_t_s)  # armed/in-air are only defaults before
        out: dict[str, Any] = {
            "state": self.sm.state.value,
            "reason": self.sm.reason,
            "link_url": self.cfg.link.url,
            "autopilot_found": self.link.system is not None,
            "connected": snap.alive,
            "telemetry_age_s": round(snap.telemetry_age_s, 2) if math.isfinite(snap.telemetry_age_s) else None,
            "flight_mode": snap.flight_mode if snap.mode_trusted else f"{snap.flight_mode} (stale)",
            "armed": snap.armed if heard else None,
            "in_air": snap.in_air if heard else None,
            "battery_pct": snap.battery_pct,
            "battery_v": round(snap.battery_v, 2) if snap.battery_v is not None else None,
            "log_error": self.log_error,
            "gripper_error": self.gripper_error,
            "power_error": self._power_watch.problem if self._power_watch is not None else None,
        }
        if self._power_watch is not None:
            out["power_check"] = self._power_watch.status()
        if run is not None and run.log is not None:  # the open log's rows lost, live
            out["log_rows_lost"] = run.log.rows_lost
        good = m.guard.last_good if m is not None else s
        if good is not None:
            out["position_ned_m"] = [round(v, 3) for v in good.position_ned_m]
            out["speed_mps"] = round(math.hypot(*good.velocity_ned_mps[:2]), 3)
        if self.setpoint is not None:
            out["setpoint_ned_mps"] = [round(v, 3) for v in self.setpoint.velocity_ned_mps]
        if run is not None and m is None and self.sm.active:  # taking off: the mission is not built yet
            out["lambda"] = run.request.lam
            out["goal_ne_m"] = [round(v, 2) for v in run.request.goal_ne_m]
        if m is not None and self.sm.active:
            out["lambda"] = m.lam
            out["remaining_m"] = round(m.remaining_m, 2) if math.isfinite(m.remaining_m) else None
            out["replans"] = m.replans
            out["goal_ne_m"] = [round(v, 2) for v in m.goal_rel]
            lambdas = [(leg.name, leg.lambdas or [leg.mission.lam]) for leg in run.legs] if run is not None else []
            out.update(mission_view(m, leg_lambdas=lambdas, position_ned=good.position_ned_m if good else None,
                                    speed_mps=out.get("speed_mps")))  # fmt: skip
        if m is not None and m.wind is not None:
            out["wind"] = m.wind.report()  # what is flown, PX4's and the tilt's estimates, why PX4's is not used
        if run is not None and run.leg is not None and self.sm.active:
            out["leg"] = run.leg.name
        if run is not None and run.battery is not None and self.sm.active:
            out["battery_check"] = run.battery.to_json()  # the prediction the start was judged on
        if run is not None:
            # An ended mission's figures are its summary's: the clock must not keep running on them.
            energy = energy_figures(run) if run.summary is None else {k: run.summary.get(k) for k in ENERGY_KEYS}
            if energy["energy_j"] is None:
                energy["energy_source"] = None  # nothing flown yet: neither figure exists
            out.update(energy)
        if self.last_summary is not None:
            out["last_flight"] = self.last_summary
        if self.px4_limits is not None:
            out["px4_limits"] = self.px4_limits.to_json()
        px4 = px4_activity(out["flight_mode"], out["armed"], out["in_air"], landing_ours=self.logging_landing)
        out["phase"] = phase(out["state"], out.get("leg"), px4)  # what a pilot reads first (status_view)
        out["log_path"] = str(self.last_log_path) if self.last_log_path is not None else None
        out["frames"] = FRAMES
        out["vehicle"] = self.vehicle_info.to_json() if self.vehicle_info is not None else None
        if self.payload.configured:  # released and not grabbed since: the next mission flies without it
            out["payload"] = {"on_board": self.payload.on, "why": self.payload.why}
        return out

    # ------------------------------------------------------------------ ending a mission

    async def end_mission(self, kind: str, reason: str, *, link_down: bool = False) -> None:
        """End the current mission once (``kind``: ``abort``, ``handover`` or ``battery``) and wait for it."""
        self._request_end(kind, reason, link_down=link_down)
        if self._end_task is not None:
            await asyncio.shield(self._end_task)

    def _request_end(self, kind: str, reason: str, *, link_down: bool = False) -> None:
        """From anywhere on the loop: end the mission; the first reason wins."""
        if self._end_task is not None and not self._end_task.done():
            return
        run = self.run
        if run is None or run.outcome is not None or not self.sm.active:
            return
        self._end_task = asyncio.create_task(self._end(run, kind, reason, link_down), name="mission-end")

    async def _end(self, run: MissionRun, kind: str, reason: str, link_down: bool) -> None:
        stream = run.stream
        if kind == "handover" or link_down:
            # PX4 has the vehicle (or nobody can reach it): not one more set-point from us.
            self.setpoint = None
            if stream is not None:
                stream.silence()
        elif stream is not None:
            self.setpoint = Setpoint((0.0, 0.0, 0.0), 0.0, "stop: mission ending")
        task = self._fly_task
        if task is not None and not task.done() and task is not asyncio.current_task():
            task.cancel()
            done, _ = await asyncio.wait({task}, timeout=2.0)
            if not done:  # a bug of ours: say where it hangs, and end the mission anyway
                self.log("mission.task_stuck", level="error", stack=repr(task.get_stack(limit=3)))
        if kind in ("battery", END_HOLD) and not link_down:
            await self._brake(run)  # still streaming the stop set-point: PX4's own limits brake
        end_state = State.HANDED_OVER if kind == "handover" else State.ABORTED
        run.outcome = f"{end_state.value}: {reason}"
        self.sm.to(end_state, reason)
        landing = False
        if kind == "battery" and not link_down:
            landing = await self._battery_action(run, reason)
        elif kind == END_LAND and not link_down:
            landing = await land_if_offboard(self.link, self.log, reason, run.offboard_acked_s)
        elif kind in ("abort", END_HOLD) and not link_down:
            try:
                if run.takeoff_sent_s is not None and run.offboard_acked_s is None:
                    # Aborted during our take-off: only a heartbeat heard after PX4 acknowledged it tells
                    # its mode (before: TAKEOFF is believed); Hold over PX4's own Hold is harmless.
                    acked = run.takeoff_acked_s if run.takeoff_acked_s is not None else clock.now()
                    await self.link.hold_if_offboard(reason, ours=("TAKEOFF", "HOLD"), switched_s=acked,
                                                     switched_to="TAKEOFF")  # fmt: skip
                else:
                    await self.link.hold_if_offboard(reason, ours=("OFFBOARD", "TAKEOFF"),
                                                     switched_s=run.offboard_acked_s)  # fmt: skip
            except LinkError as exc:
                self.log("vehicle.hold_failed", level="error", reason=reason, error=str(exc))
        self.setpoint = None
        if stream is not None:
            stream.silence()
        await self._finish(run, landing=landing)

    async def _brake(self, run: MissionRun, max_s: float = 10.0) -> None:
        """Zero set-points until the vehicle is (nearly) at rest, bounded, while PX4 stays in OFFBOARD."""
        deadline = clock.now() + max_s
        while clock.now() < deadline and run.offboard_acked_s is not None:
            s, snap = self.link.sample, self.link.snapshot()
            left = snap.mode_trusted and snap.flight_mode != "OFFBOARD"
            if s is None or left or math.hypot(*s.velocity_ned_mps[:2]) < 0.3:
                return
            await asyncio.sleep(0.05)

    async def _battery_action(self, run: MissionRun, reason: str) -> bool:
        """battery.action once the transport has stopped: only while PX4 is still in OFFBOARD (its
        own battery failsafe or a pilot may have taken over: theirs stands). True: it lands."""
        action = self.cfg.battery.action
        try:
            if action == "hold":
                await self.link.hold_if_offboard(reason, switched_s=run.offboard_acked_s)
                return False
            snap = self.link.snapshot()
            if not (snap.mode_trusted and snap.flight_mode == "OFFBOARD"):
                self.log("vehicle.left_alone", level="warning", reason=reason, flight_mode=snap.flight_mode)
                return False
            self.log("vehicle.battery_action", level="warning", action=action, reason=reason)
            await (self.link.land() if action == "land" else self.link.return_to_launch())
            return True
        except LinkError as exc:
            self.log("vehicle.battery_action_failed", level="error", action=action, reason=reason, error=str(exc))
            return False

    async def _finish(self, run: MissionRun, *, landing: bool = False) -> None:
        """The summary and the flight log of a mission that has ended (once). ``landing``: the
        log stays open, logging the landing, until PX4 reports the vehicle down (bounded);
        the summary file is written then."""
        if run.summary is not None:
            return
        self._end_leg(run)
        snap = self.link.snapshot()
        summary = build_summary(run, self.cfg, battery_pct=snap.battery_pct, log_error=self.log_error)
        run.summary = summary
        self.last_summary = summary
        level = "info" if run.arrived and run.outcome == "arrived" else "warning"
        self.log("mission.summary", level=level, **{k: v for k, v in summary.items() if k != "settings"})
        if landing and run.log is not None:
            self._landing_task = asyncio.create_task(self._log_landing(run, summary), name="log-landing")
            return
        log, run.log = run.log, None
        if log is not None:
            ok = await asyncio.to_thread(log.close, summary)
            self._log_closed(log, run, ok)

    async def _log_landing(self, run: MissionRun, summary: dict[str, Any]) -> None:
        """Rows of phase ``landing`` until PX4 says landed or disarmed (at most 60 s plus 1 s per
        metre of height), then the log's end and the summary file."""
        period = 1.0 / self.cfg.service.log_rate_hz
        snap = self.link.snapshot()
        deadline = clock.now() + 60.0 + max(0.0, snap.relative_altitude_m)
        try:
            while clock.now() < deadline:
                snap = self.link.snapshot()
                if not snap.armed or not snap.in_air:
                    run.landed_s = clock.now()
                    self._log_row(f"landed: {'disarmed' if not snap.armed else 'on the ground'}", run=run,
                                  phase="landing")  # fmt: skip
                    break
                self._log_row(run=run, phase="landing")
                await asyncio.sleep(period)
        finally:
            log, run.log = run.log, None
            if log is not None:
                if run.landed_s is not None:
                    summary = {**summary, "landed_s": round(run.landed_s - run.accepted_s, 3)}
                ok = await asyncio.to_thread(log.close, summary)
                self._log_closed(log, run, ok)

    # ------------------------------------------------------------------ the flight

    def _on_transition(self, t: Transition) -> None:
        if self.run is not None:
            self._log_row(f"{t.new.value}: {t.reason}")

    def _open_log(self, run: MissionRun) -> None:
        try:
            run.log = FlightLog(self.cfg.service.log_dir, new_log_name(), on_error=self._log_failed_threadsafe)
        except RtdpdError as exc:
            self.log_error = str(exc)
            self.log("flightlog.unavailable", level="error", error=str(exc))
            return
        self.last_log_path = run.log.path

    def _log_closed(self, log: FlightLog, run: MissionRun, ok: bool) -> None:
        """The log's own figures in the last summary (status) and, when rows were lost or the
        summary file could not be written, in the journal: never only in a file that is not there."""
        figures = log.figures()
        if self.last_summary is not None and self.last_summary is run.summary:
            self.last_summary = run.summary = {**run.summary, **figures}
        if not ok:
            self.log_error = log.summary_error or self.log_error
            self.log("flightlog.summary_failed", level="error", path=str(log.summary_path), reason=log.summary_error,
                     **figures)  # fmt: skip
        elif figures["log_rows_lost"]:
            self.log("flightlog.rows_lost", level="warning", **figures)

    def _log_failed_threadsafe(self, message: str) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._log_failed, message)

    def _log_failed(self, message: str) -> None:
        self.log_error = message
        self.log("flightlog.write_failed", level="error", error=message)

    async def _fly(self, run: MissionRun) -> None:
        cfg, req = self.cfg, run.request
        executor = self._pool(1, "rtdpd-mission")
        run.executor = executor
        try:
            self._open_log(run)
            self._log_row(f"{self.sm.state.value}: {self.sm.reason}")  # the acceptance, with λ and the goal
            if req.takeoff:
                await self._takeoff(run, req.altitude_m or cfg.service.takeoff_altitude_m)
            assert self._planner is not None
            env = course_environment(cfg, req.goal_ne_m)  # the configured wind's head component on A→B
            mission = TransportMission(
                self._planner, env, self._settings, req.lam, req.goal_ne_m, plan_fn=self._plan_fn
            )
            # This journey's tables, built before the set-point stream starts.
            await bounded(executor, self._planner.replan, 0.0, math.hypot(*req.goal_ne_m), req.lam, env,
                          timeout_s=10.0, what="building the planner's tables")  # fmt: skip
            run.mission = mission
            run.model_energy = ModelEnergy(self._planner.model, env.air_density_kgm3, env.headwind_mps)
            sample = self.link.sample
            if sample is None or clock.now() - sample.t_s > 0.5 * cfg.mission.stale_after_s:
                sample = await self.link.next_sample(2.0)
            if sample is None:
                raise LinkError("no position telemetry: cannot start the transport")
            first = await self._step(run, sample)
            if mission.guard.last_good is None:
                raise LinkError(f"position telemetry cannot be trusted: {mission.guard.last_rejection}")
            run.stream = stream = self.link.open_stream(sender_settings(self.cfg))
            self.setpoint = first.setpoint
            stream.post(first.setpoint.velocity_ned_mps, first.setpoint.yaw_deg)
            await stream.wait_first_send(2.0)
            self.sm.to(State.STARTING, "first set-point sent")
            # From the first set-point on, every sample steers (and is checked), also while
            # PX4 is switching to OFFBOARD.
            worker = asyncio.create_task(self._mission_worker(run), name="mission-worker")
            try:
                # PX4's acknowledgement is the switch; its heartbeat, 1 Hz and lossy, may take
                # seconds to say so. The mode watch judges from then on (see _watch_mode).
                run.offboard_acked_s = run.transport_s = await self.link.start_offboard(stream)
                self._begin_leg(run, "outbound", mission, payload=cfg.payload.carried)
                self.sm.to(State.TRANSPORT, "offboard started")
                await worker
            finally:
                worker.cancel()
            while True:  # a goal changed while hovering at B is flown: the outbound leg goes on
                await self._at_goal(run, "B")
                holding = asyncio.create_task(self._hold_at_goal(run), name="hold-at-goal")
                back: TransportMission | None = None
                try:
                    if not await self._release(run, req):
                        return
                    await self._settle(run)
                    if req.return_home and run.pending_goal is None:
                        back = await self._prepare_return(run, req)
                finally:
                    holding.cancel()
                await asyncio.wait({holding})  # no step of the outbound mission after this
                if run.pending_goal is None:
                    break
            run.closed_for = "the return leg to A is starting" if back is not None else "the mission is ending at B"
            if back is not None:
                await self._fly_return(run, back)
            self._end_leg(run)
            self.sm.to(State.HANDBACK, "land" if req.land else "hold")
            await (self.link.land() if req.land else self.link.hold())
            self.setpoint = None
            stream.silence()
            if run.released is False:
                run.outcome = "arrived, not released: returned with the payload"
            else:
                run.outcome = "arrived"
            await self._finish(run, landing=req.land)  # idle once the summary is made, not before
            self.sm.to(State.IDLE, "mission complete")
        except asyncio.CancelledError:
            raise  # whoever cancelled ends the mission (end_mission)
        except Exception as exc:  # ours, MAVSDK's or the gripper's: end safe, say why
            self.log("mission.failed", level="error", error=str(exc))
            self._request_end("abort", f"mission failed: {exc}")
        finally:
            if run.wind_task is not None:
                run.wind_task.cancel()
            executor.shutdown(wait=False, cancel_futures=True)

    async def _takeoff(self, run: MissionRun, altitude_m: float) -> None:
        link = self.link
        self.sm.to(State.TAKEOFF, f"take-off to {altitude_m:g} m")
        self.log("mission.takeoff", altitude_m=altitude_m)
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

    async def _step(self, run: MissionRun, sample: Sample, mission: TransportMission | None = None) -> StepResult:
        """One sample through ``mission`` (the run's current one by default) on the mission's executor."""
        loop = asyncio.get_running_loop()
        self._busy_since = clock.now()
        try:
            return await loop.run_in_executor(run.executor, (mission or run.mission).step, sample)
        finally:
            self._busy_since = None

    async def _hold_at_goal(self, run: MissionRun) -> None:
        """From the arrival to the hand-back: keep flying the mission's hold at B. Its set-point
        cancels PX4's wound-up velocity integrator while that bleeds; a frozen set-point would
        let the vehicle drift off as the integrator runs down."""
        mission: TransportMission = run.mission
        stale = self.cfg.mission.stale_after_s
        try:
            while mission.phase is not Phase.FAILED:
                sample = await self.link.next_sample(stale)
                if sample is None:
                    continue
                result = await self._step(run, sample)
                self._handle_events(run, sample, result)
                if not any(isinstance(ev, TelemetryRejected) for ev in result.events):
                    self.setpoint = result.setpoint
        except Exception as exc:  # the last set-point stays; the settle wait is bounded
            self.log("mission.hold_failed", level="warning", error=str(exc))

    async def _at_goal(self, run: MissionRun, where: str) -> None:
        """Arrived at the leg's goal; a goal changed meanwhile flies on from here."""
        while True:
            run.arrived = True
            leg = run.leg
            if leg is not None:
                leg.arrived_s = clock.now()
            self.sm.to(State.AT_GOAL, f"within {run.mission.remaining_m:.2f} m of {where}")
            if run.pending_goal is None:
                return
            run.arrived = False
            self.sm.to(State.TRANSPORT, f"goal changed at {where}")
            await self._mission_worker(run)

    async def _release(self, run: MissionRun, req: MissionRequest) -> bool:
        """At B: release the payload if asked (waiting the EPM's settle time). False when the
        mission was ended instead: a failed release without ``--return`` holds at B; with it the
        vehicle comes home with the payload (and its model), and says so."""
        cfg = self.cfg
        if not req.release_at_goal or run.released is True:
            if run.released is True:
                self.log("gripper.release_skipped", reason=f"the payload was released {run.released_where}")
            return True
        leg = run.leg
        self.sm.to(State.RELEASING, "release at goal")
        try:
            async with asyncio.timeout(cfg.gripper.reply_timeout_s + 2.0):
                result = await self.gripper.release()
        except (DeviceError, TimeoutError) as exc:
            run.released = False
            if leg is not None:
                leg.released = False
            why = str(exc) or "no answer"
            if req.return_home:
                note = "not released: returning with the payload"
                if leg is not None:
                    leg.note = note
                self.log("gripper.release_failed", level="error", backend=cfg.gripper.backend, error=why,
                         remaining_m=_rounded(run.mission.remaining_m), note=note)  # fmt: skip
                self._log_row(f"release failed: {why}; {note}")
                return True
            run.outcome = None
            self.log("gripper.release_failed", level="error", backend=cfg.gripper.backend,
                     error=why, remaining_m=_rounded(run.mission.remaining_m))  # fmt: skip
            self._request_end("abort", f"arrived, not released: {why}")
            return False
        run.released, run.released_where = True, "at B"
        self.payload.released("at B")
        if leg is not None:
            leg.released = True
        self.log("gripper.released", backend=cfg.gripper.backend, reply=result.reply, settle_s=result.settle_s,
                 remaining_m=_rounded(run.mission.remaining_m))  # fmt: skip
        self._log_row(f"released: {result.reply}; waiting {result.settle_s:g} s for the EPM")
        await asyncio.sleep(result.settle_s)
        return True

    async def _settle(self, run: MissionRun) -> None:
        """Wait (bounded) until PX4 can hold the goal itself: before the hand-back, and before
        the return leg, whose PX4 lead starts from a bled integrator."""
        mission: TransportMission = run.mission
        t0 = clock.now()
        while not mission.handback_ready and clock.now() - t0 < self.cfg.mission.handback_settle_max_s:
            if run.pending_goal is not None:
                return  # a new goal: flown from here, no hand-back
            await asyncio.sleep(0.1)
        drift = mission.lead.handback_drift_m() if mission.lead is not None else 0.0
        self.log(
            "mission.settled",
            level="info" if mission.handback_ready else "warning",
            waited_s=round(clock.now() - t0, 2),
            px4_hold_drift_m=round(drift, 3),
        )

    async def _prepare_return(self, run: MissionRun, req: MissionRequest) -> TransportMission:
        """The return leg's mission, from B to A: without the payload's mass and drag once it was
        released (the payload's model otherwise), its tables built in a thread of their own while
        the vehicle holds B (the hold keeps stepping on the mission's executor)."""
        out: TransportMission = run.mission
        keep = self.cfg.payload.carried and run.released is not True
        leg_cfg, planner = self.cfg, self._planner
        if not keep:
            leg_cfg = replace_in(self.cfg, "payload", attached=False)
            planner = Planner.from_config(leg_cfg)
        assert planner is not None and out.start_ned is not None
        lam = req.lambda_return if req.lambda_return is not None else out.lam
        if run.pending_lambda is not None:  # asked while hovering at B: the return leg's λ
            lam, run.pending_lambda = run.pending_lambda, None
        here = out.guard.last_good or self.link.sample
        home_ne = (0.0, 0.0)  # B → A
        if here is not None:
            home_ne = (out.start_ned[0] - here.position_ned_m[0], out.start_ned[1] - here.position_ned_m[1])
        dist = math.hypot(*home_ne)
        env = course_environment(leg_cfg, home_ne if dist > 0 else (-out.goal_rel[0], -out.goal_rel[1]))
        self.log("leg.preparing", leg="return", **{"lambda": lam}, payload=keep,
                 mass_kg=round(planner.model.mass_kg, 4), distance_m=round(dist, 2))  # fmt: skip
        if dist > self.cfg.mission.arrival_tolerance_m:
            try:
                async with asyncio.timeout(10.0):
                    await asyncio.to_thread(planner.replan, 0.0, dist, lam, env)
            except TimeoutError as exc:
                raise MissionFailed("building the return leg's tables took more than 10 s") from exc
        back = TransportMission(planner, env, self._settings, lam, (0.0, 0.0), plan_fn=self._plan_fn)
        back.start_ned = out.start_ned  # goals stay metres from A, as on the outbound leg
        if back.lead is not None and out.lead is not None:
            # PX4's velocity integrator flies on from B: its copy does too (the bias starts
            # afresh: it absorbed the outbound model's errors, and the model has changed).
            back.lead.integral_ne = list(out.lead.integral_ne)
        return back

    async def _fly_return(self, run: MissionRun, back: TransportMission) -> None:
        """B → A on the stream that already flies (PX4 stays in OFFBOARD), then hold A until settled."""
        sample = self.link.sample
        if sample is None or clock.now() - sample.t_s > 0.5 * self.cfg.mission.stale_after_s:
            sample = await self.link.next_sample(2.0)
        if sample is None:
            raise LinkError("no position telemetry: cannot start the return leg")
        first = await self._step(run, sample, back)
        if back.guard.last_good is None:
            raise LinkError(f"position telemetry cannot be trusted: {back.guard.last_rejection}")
        self._end_leg(run)
        run.mission = back
        self.setpoint = first.setpoint
        if run.model_energy is not None:
            run.model_energy.use(back.planner.model, back.env.air_density_kgm3, back.env.headwind_mps)
        payload = self.cfg.payload.carried and run.released is not True
        run.arrived = False
        self._begin_leg(run, "return", back, payload=payload)
        what = "with the payload" if payload else "without the payload"
        self.sm.to(State.TRANSPORT, f"return leg to A: λ {back.lam:g}, {what}")
        await self._mission_worker(run)
        await self._at_goal(run, "A")
        holding = asyncio.create_task(self._hold_at_goal(run), name="hold-at-A")
        try:
            await self._settle(run)
        finally:
            holding.cancel()
        await asyncio.wait({holding})

    def _begin_leg(self, run: MissionRun, name: str, mission: TransportMission, *, payload: bool) -> None:
        mass = mission.planner.model.mass_kg
        run.legs.append(Leg.begin(run, name, mission, payload=payload, mass_kg=mass))
        self.log("leg.start", leg=name, **{"lambda": mission.lam}, payload=payload, mass_kg=round(mass, 4))
        self._log_row(f"leg.start: {name}, λ {mission.lam:g}, {'with' if payload else 'without'} the payload, "
                      f"model {mass:.3f} kg")  # fmt: skip

    def _end_leg(self, run: MissionRun) -> None:
        """Freeze the current leg's figures (once) and say so in the journal and the flight log."""
        leg = run.leg
        if leg is None or leg.ended_s is not None:
            return
        leg.end(run)
        fig = leg_figures(run, leg)
        self.log("leg.end", **{k: v for k, v in fig.items() if v is not None})
        self._log_row(f"leg.end: {leg.name}, λ {fig['lambda']:g}, {fig['time_s']:.1f} s, measured "
                      f"{_kj(fig['energy_measured_j'])}, predicted {_kj(fig['energy_predicted_j'])}")  # fmt: skip
        sensor_ok = self._power_watch is None or self._power_watch.problem is None  # not flagged implausible now
        off = energy_mismatch(fig, self.cfg.power.energy_mismatch_pct) if sensor_ok else None
        if off is not None:  # trustworthy figures only; the leg.end above stays info
            figures = {k: fig[k] for k in ("energy_measured_j", "energy_predicted_j", "payload", "mass_kg")}
            self.log("energy.mismatch", level="warning", leg=leg.name, message=off, **figures)
            self._log_row(f"energy.mismatch: {off}")

    async def _mission_worker(self, run: MissionRun) -> None:
        mission: TransportMission = run.mission
        stale = self.cfg.mission.stale_after_s
        while True:
            if run.pending_mission is not None:  # a release in flight: the rest of the leg without the payload
                mission = payload_gone.adopt(self, run)
            goal = run.pending_goal
            if goal is not None:
                run.pending_goal = None
                mission.set_goal(goal)
                self._log_row(f"goal changed to {goal[0]:g} N {goal[1]:g} E")
            lam = run.pending_lambda
            if lam is not None:
                run.pending_lambda = None
                mission.set_lambda(lam)
                if run.leg is not None:
                    run.leg.lambdas.append(lam)  # λ as flown, per leg (status, the summary)
                self._log_row(f"lambda changed to {lam:g}")
            env = run.pending_env
            if env is not None:  # a learned wind whose tables now exist: flown from the next replan
                run.pending_env = None
                mission.set_environment(env)
                if run.model_energy is not None:
                    run.model_energy.headwind_mps = env.headwind_mps
            sample = await self.link.next_sample(stale)
            if sample is None:
                continue  # the set-point loop acts on stale telemetry
            result = await self._step(run, sample)
            self._handle_events(run, sample, result)
            if not any(isinstance(ev, TelemetryRejected) for ev in result.events):
                self.setpoint = result.setpoint
            if mission.phase is Phase.ARRIVED:
                return
            if mission.phase is Phase.FAILED:
                raise MissionFailed(f"no feasible plan, stopped {mission.remaining_m:.1f} m before B")

    def _handle_events(self, run: MissionRun, sample: Sample, result: StepResult) -> None:
        for ev in result.events:
            if isinstance(ev, Replanned):
                stream = run.stream
                if stream is not None and self.sm.streaming:
                    # A new decision goes out now, not at the next tick of the set-point loop.
                    sp = result.setpoint
                    stream.post(sp.velocity_ned_mps, sp.yaw_deg)
                    run.replan_latency_ms.append((clock.now() - sample.t_s) * 1000.0)
                self._log_row(
                    f"replan at boundary {ev.boundary}",
                    decision_mps=ev.result.decision_mps,
                    sweep_ms=ev.result.sweep_s * 1000.0,
                )
            elif isinstance(ev, TelemetryRejected):
                run.rejected_samples += 1
                text = f"telemetry rejected: {ev.field} {ev.reason}"
                self._log_row(text, position=False)
                if run.rejected_samples == 1 or run.rejected_samples % 100 == 0:
                    self.log("telemetry.rejected", level="warning", field=ev.field, reason=ev.reason,
                             count=run.rejected_samples)  # fmt: skip
            elif isinstance(ev, WindLearned):
                self._wind_learned(run, ev)
            elif isinstance(ev, WindRejected):  # PX4's wind estimate refused (or taken again), and why
                self.log("wind.autopilot", level="info" if ev.used else "warning", used=ev.used, reason=ev.reason,
                         autopilot_mps=round(ev.autopilot_mps, 2),
                         tilt_mps=None if ev.tilt_mps is None else round(ev.tilt_mps, 2))  # fmt: skip
                self._log_row(f"wind: {ev.reason}")
            elif isinstance(ev, PlanFailed):
                self.log("mission.plan_failed", level="warning", error=ev.message)
                self._log_row(f"plan failed: {ev.message}")
            elif isinstance(ev, PhaseChanged):
                if ev.new is Phase.FINAL and self.sm.state is State.TRANSPORT:
                    self.sm.to(State.FINAL, ev.reason)
                elif ev.new is Phase.TRANSPORT and self.sm.state is State.FINAL:
                    self.sm.to(State.TRANSPORT, ev.reason)
                elif ev.new in (Phase.BRAKING, Phase.FAILED):
                    self.log("mission.braking" if ev.new is Phase.BRAKING else "mission.stopped",
                             level="warning", reason=ev.reason)  # fmt: skip

    def _wind_learned(self, run: MissionRun, ev: WindLearned) -> None:
        """Build the learned wind's tables in a worker thread (never on the loop); the mission
        worker hands them to the mission once built, unless a newer wind was learned meanwhile."""
        self.log("wind.learned", headwind_mps=ev.headwind_mps, step_mps=ev.step_mps, source=ev.source)
        self._log_row(f"wind learned: {ev.headwind_mps:+.1f} m/s head wind")
        run.wanted_env = env = ev.env
        planner, mission = self._planner, run.mission
        assert planner is not None
        remaining = max(mission.remaining_m, env.interval_m) if math.isfinite(mission.remaining_m) else env.interval_m

        async def build() -> None:
            try:
                await asyncio.to_thread(planner.replan, 0.0, remaining, mission.lam, env)
            except Exception as exc:  # the old environment keeps flying
                self.log("wind.tables_failed", level="warning", headwind_mps=env.headwind_mps, error=str(exc))
                return
            if run.wanted_env is env:
                run.pending_env = env

        run.wind_task = asyncio.create_task(build(), name="wind-tables")

    # ------------------------------------------------------------------ set-point loop

    async def _setpoint_loop(self) -> None:
        period = 1.0 / self.cfg.service.setpoint_rate_hz
        log_every = max(1, round(self.cfg.service.setpoint_rate_hz / self.cfg.service.log_rate_hz))
        t0 = clock.now()
        k = 0
        while True:
            k += 1
            delay = t0 + k * period - clock.now()
            if delay > 0:
                await asyncio.sleep(delay)
            else:  # late: do not burst to catch up, keep the grid
                k += int(-delay // period)
            now = clock.now()
            self._beat_s = now
            try:
                self._tick(now, k % log_every == 0)
            except Exception as exc:  # one bad tick must not end the stream; say so, rarely
                self._tick_errors += 1
                if self._tick_errors == 1 or self._tick_errors % 100 == 0:
                    self.log("setpoint_loop.error", level="error", error=repr(exc), count=self._tick_errors)

    def _tick(self, now: float, log_now: bool) -> None:
        snap = self.link.snapshot(now)
        self._watch_link(snap)
        heard = snap.sample is not None or math.isfinite(snap.mode_t_s)
        for event, fields in self._ground_watch.observe(
            heard=heard, in_air=snap.in_air, armed=snap.armed, flight_mode=snap.flight_mode,
            state=self.sm.state.value, log_path=str(self.last_log_path) if self.last_log_path else None,
        ):  # fmt: skip
            self.log(event, **fields)
        latest = self._tick_power(now, snap)  # the power sensor's reading, if plausible and fresh
        run = self.run
        if run is None or not self.sm.active:
            if self._ground_mode.due(snap, now) and (self._ground_task is None or self._ground_task.done()):
                reset = self._ground_mode.reset(self.link, self.log)
                self._ground_task = asyncio.create_task(reset, name="ground-mode")
            return
        self._watch_mode(run, snap)
        state = self.sm.state
        if state in STREAMING and run.mission is not None and run.outcome is None:
            self._check_telemetry(run, snap, now)
            if run.offboard_acked_s is not None:
                self._check_envelope(run, snap)
        if state in _COUNTED:
            if latest is not None:
                run.energy.add(latest)
            good = run.mission.guard.last_good if run.mission is not None else None
            if run.model_energy is not None and good is not None:
                run.model_energy.add(now, good)  # the same ticks and phases as the measurement
        sp, stream = self.setpoint, run.stream
        if state in STREAMING and sp is not None and stream is not None and not stream.silenced:
            stream.post(sp.velocity_ned_mps, sp.yaw_deg)
        if run.battery is not None and state in (State.TRANSPORT, State.FINAL) and run.outcome is None:
            self._check_reserve(run, snap, now)
        pct = snap.battery_pct
        if pct is not None and pct < self.cfg.mission.min_battery_percent and "battery" not in self._warned:
            self._warned.add("battery")
            self.log("battery.low", level="warning", battery_pct=pct,
                     note="PX4's battery failsafe decides; the daemon hands over when it acts")  # fmt: skip
        if log_now:
            self._log_row()

    def _check_reserve(self, run: MissionRun, snap: VehicleSnapshot, now: float) -> None:
        """The energy used plus the predicted remainder would break the reserve: end the transport."""
        used, measured = energy_used(energy_figures(run, now))
        returning = run.leg is not None and run.leg.name == "return"  # remaining_m is then to A
        watch = run.battery
        breach = watch.update(now, used, run.mission.remaining_m, snap.battery_pct, returning=returning,
                              measured=measured)  # fmt: skip
        if watch.disagreement is not None and "battery.disagree" not in self._warned:
            self._warned.add("battery.disagree")
            self.log("battery.disagree", level="warning", message=watch.disagreement, battery_pct=snap.battery_pct)
        if breach is not None:
            self.log("battery.reserve", level="warning", action=self.cfg.battery.action, battery_pct=snap.battery_pct,
                     remaining_m=_rounded(run.mission.remaining_m, 1), **breach.to_json())  # fmt: skip
            self._request_end("battery", breach.message)

    def _check_envelope(self, run: MissionRun, snap: VehicleSnapshot) -> None:
        """The vehicle is not flying what the plan commands: end the leg (brake and Hold, or Land)."""
        fault = self._envelope.check(run.mission, self.setpoint, snap.in_air if snap.alive else None)
        if fault is not None:
            self.log("envelope.fault", level="warning", kind=fault.kind, action=fault.action, message=fault.message,
                     **fault.figures)  # fmt: skip
            self._request_end(end_kind(fault), f"envelope: {fault}")

    def _check_telemetry(self, run: MissionRun, snap: VehicleSnapshot, now: float) -> None:
        """No trustworthy position for ``mission.stale_after_s``: end the mission.

        No samples at all means the link is down, and a Hold sent now could arrive over the
        Land that PX4's offboard-loss failsafe is about to begin: go silent instead. Samples
        that arrive but are rejected mean the link is up: Hold. Samples that arrive but have
        not been checked yet mean the mission worker is stuck: that is the watchdog's call.
        """
        guard = run.mission.guard
        fault = guard.fault(now)
        if fault is None:
            return
        # Samples that arrive are tens of ms apart; none for half the bound means none at all.
        down = snap.telemetry_age_s > 0.5 * self.cfg.mission.stale_after_s
        rejection = guard.last_rejection
        good = guard.last_good
        rejected = rejection is not None and (good is None or rejection.t_s > good.t_s)
        if not (down or rejected):
            return
        self.log("telemetry.fault", level="warning", fault=fault, link_down=down)
        self._request_end("abort", f"telemetry: {fault}", link_down=down)

    def _watch_link(self, snap: VehicleSnapshot) -> None:
        vanished = self.link.vanished_port()
        if vanished is not None:
            self._port_gone = vanished
        elif self._port_gone is not None and (self._reopen_task is None or self._reopen_task.done()):
            self._reopen_task = asyncio.create_task(self._reopen_port(self._port_gone), name="reopen-serial")
        up = snap.alive and vanished is None
        if up == self._link_up:
            return
        self._link_up = up
        now = clock.now()
        if not up:
            self._link_lost_s = now
            named: dict[str, Any] = {}
            if vanished is not None:  # the device node is gone: say which, not just "no telemetry"
                named = {"port": vanished, "message": f"serial port {vanished} vanished (unplugged?)"}
            self.log(
                "link.lost",
                level="warning",
                telemetry_age_s=round(snap.telemetry_age_s, 2),
                state=self.sm.state.value,
                flight_mode=snap.flight_mode,
                **named,
            )
            if vanished is not None:
                # Nothing we send can arrive: go silent at once; PX4's offboard-loss action ends the flight.
                self._request_end("abort", f"serial port {vanished} vanished (unplugged?)", link_down=True)
            return
        lost = self._link_lost_s
        if lost is not None:  # the first connection is link.connected's, not a regain
            self.log("link.regained", down_s=round(now - lost, 2), flight_mode=snap.flight_mode, in_air=snap.in_air)
        if not self.sm.active and snap.in_air and (self._aux_task is None or self._aux_task.done()):
            self._aux_task = asyncio.create_task(
                self.link.hold_if_offboard("reconnected with the vehicle in the air", wait_mode_s=3.0)
            )

    async def _reopen_port(self, port: str) -> None:
        """The serial device is back (USB re-plugged): open it again, so telemetry (and with it
        the link) can return; whatever PX4 does meanwhile stays its own decision."""
        await asyncio.sleep(0.5)  # udev creates the node before the device is ready for use
        if self.link.vanished_port() is not None:
            return  # gone again: the next tick tries once it is back
        try:
            await self.link.reopen_serial()
        except LinkError as exc:
            self.log("link.reopen_failed", level="warning", port=port, error=str(exc))
            await asyncio.sleep(2.0)  # then the next tick tries again
            return
        self._port_gone = None
        self.log("link.port_back", level="warning", port=port, message=f"serial port {port} is back; reopened")

    def _watch_mode(self, run: MissionRun, snap: VehicleSnapshot) -> None:
        """PX4 or a pilot left the mode the mission needs: hand over at once."""
        if not snap.mode_trusted or run.outcome is not None:
            return
        mode, state = snap.flight_mode, self.sm.state
        acked = run.offboard_acked_s
        if acked is not None:
            if snap.mode_t_s <= acked:
                return  # nothing heard since PX4 switched: the mode cached is the one before
            run.offboard_seen = run.offboard_seen or mode == "OFFBOARD"
            if not run.offboard_seen and snap.mode_t_s - acked < _STALE_HEARTBEAT_S:
                return  # a heartbeat sent before PX4 switched may still arrive (a slow link)
            expected: set[str] = {"OFFBOARD"}
        elif state is State.TAKEOFF and run.takeoff_seen:
            expected = {"TAKEOFF", "HOLD"}
        else:
            expected = {"OFFBOARD", "TAKEOFF", "HOLD", run.start_mode}
        if state is State.HANDBACK or mode in expected:
            return
        self.log("vehicle.taken_over", level="warning", flight_mode=mode, state=state.value)
        self._request_end("handover", f"PX4 in {mode}")

    def _log_row(
        self, event: str | None = None, *, position: bool = True, run: MissionRun | None = None, **extra: Any
    ) -> None:
        """One flight-log row; ``run`` defaults to the current mission (the landing logger passes its own)."""
        run = run or self.run
        log = run.log if run is not None else None
        if log is None or run is None:
            return
        m = run.mission
        now = clock.now()
        # While the mission flies only positions its guard accepted are logged; before it (take-off)
        # and after it (landing) the guard has no say.
        good = m.guard.last_good if m is not None and run.summary is None else self.link.sample
        row: dict[str, Any] = {
            "t_s": max(0.0, now - run.accepted_s),
            "phase": "landing" if run.summary is not None else self.sm.state.value,
            "utc": utc_iso(),
            "autopilot_time_s": self.autopilot_clock.boot_s(now),
        }
        if good is not None and position:
            row.update(zip(("north_m", "east_m", "down_m"), good.position_ned_m, strict=True))
            row.update(zip(("v_north_mps", "v_east_mps", "v_down_mps"), good.velocity_ned_mps, strict=True))
        sp = self.setpoint
        if sp is not None:
            row.update(zip(("sp_north_mps", "sp_east_mps", "sp_down_mps"), sp.velocity_ned_mps, strict=True))
        latest = self._power_watch.accepted() if self._power_watch is not None else None  # rejected: marked
        if latest is not None:
            row.update(voltage_v=latest.voltage_v, current_a=latest.current_a, power_w=latest.power_w)
        row["energy_j"] = run.energy.energy_j if run.energy.covered_s > 0 else None
        row["battery_pct"] = self.link.snapshot().battery_pct
        me = run.model_energy
        if me is not None and me.covered_s > 0:
            if run.summary is None and self.sm.state in _COUNTED:
                row["predicted_power_w"] = me.power_w  # only where it is integrated, as the measurement
            row["predicted_energy_j"] = me.energy_j
        if m is not None:
            row["lambda"] = m.lam
        if run.leg is not None:
            row["leg"] = run.leg.name
        if event is not None:
            row["event"] = event
        row.update(extra)
        log.write(row)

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
        return self.link.hold_nowait(switched_s=run.offboard_acked_s if run is not None else None)

    def _watchdog_fire(self, reason: str) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._request_end, "abort", f"watchdog: {reason}")
