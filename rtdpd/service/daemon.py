"""``rtdpd serve``: the onboard daemon wiring the mission logic to PX4.

Tasks on one asyncio loop: the vehicle link's telemetry, the mission worker (each sample goes
through :class:`TransportMission` in a one-thread executor, so a sweep or a table build never
runs on the loop), the set-point loop (a deadline clock: it always sends the newest set-point
and records its own send times), the flight log, and the control socket. A watchdog *thread*
commands Hold through a synchronous MAVSDK call when the loop, the planner or telemetry has
stalled beyond ``service.watchdog_s`` — MAVSDK's own 20 Hz re-send of a stale set-point would
otherwise hide the stall from PX4.

Mission state machine: idle → (arm, take-off) → offboard → transport → hover at B →
(gripper release, settle) → Hold or land → idle; abort from any state → Hold.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import enum
import math
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rtdpd.config import Config
from rtdpd.errors import MissionRefused, RtdpdError
from rtdpd.io.flightlog import FlightLog, new_log_name
from rtdpd.io.gripper import Gripper, open_gripper
from rtdpd.io.link import MavsdkLink
from rtdpd.io.power import EnergyCounter, open_power
from rtdpd.mission import MissionSettings, Phase, PhaseChanged, PlanFailed, Replanned, Setpoint, TransportMission
from rtdpd.physics.geo import GeoReference
from rtdpd.planner import Planner, environment_from_config


class State(enum.Enum):
    IDLE = "idle"
    TAKEOFF = "takeoff"
    STARTING = "starting offboard"
    TRANSPORT = "transport"
    FINAL = "final horizon"
    AT_GOAL = "hover at B"
    RELEASING = "releasing payload"
    HANDBACK = "handing back"
    ABORTED = "aborted"


@dataclass(frozen=True)
class MissionRequest:
    lam: float
    goal_ne_m: tuple[float, float]
    altitude_m: float | None = None
    takeoff: bool = False
    release_at_goal: bool = False
    land: bool = False


@dataclass
class SendStats:
    """The daemon's own set-point sends (not MAVSDK's automatic re-sends)."""

    times: list[float] = field(default_factory=list)

    def gaps_ms(self) -> list[float]:
        return [(b - a) * 1000.0 for a, b in zip(self.times, self.times[1:], strict=False)]

    def summary(self) -> dict[str, float]:
        gaps = sorted(self.gaps_ms())
        if not gaps:
            return {"sends": len(self.times)}
        p99 = gaps[min(len(gaps) - 1, math.ceil(0.99 * len(gaps)) - 1)]
        return {
            "sends": len(self.times),
            "gap_ms_max": gaps[-1],
            "gap_ms_p99": p99,
            "gap_ms_median": statistics.median(gaps),
        }


Log = Callable[..., None]


def _quiet_log(event: str, **kw: Any) -> None:
    return None


class Daemon:
    def __init__(self, cfg: Config, *, log: Log | None = None, plan_fn: Any = None) -> None:
        self.cfg = cfg
        self.log = log or _quiet_log
        self.link = MavsdkLink(cfg.link)
        self.state = State.IDLE
        self.reason = "started"
        self.request: MissionRequest | None = None
        self.mission: TransportMission | None = None
        self.setpoint: Setpoint | None = None
        self.sends = SendStats()
        self.last_summary: dict[str, Any] | None = None
        self.flight_log: FlightLog | None = None
        self.last_log_path: Any = None
        self.gripper: Gripper | None = None
        self._plan_fn = plan_fn
        self._fly_task: asyncio.Task[None] | None = None
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="rtdpd-mission")
        self._stop = threading.Event()
        self._beats = {"loop": time.monotonic()}
        self._mission_busy_since: float | None = None
        self._watchdog_thread: threading.Thread | None = None
        self._watchdog_fired: str | None = None
        self._energy = EnergyCounter()
        self._power: Any = None
        self._t_transport: float | None = None
        self._replan_latency_ms: list[float] = []
        self._mission_lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        """Connect, check the vehicle, and start the background tasks."""
        # The mission worker and MAVSDK's callbacks are Python threads: hand the GIL over
        # every millisecond (not every 5) so the set-point loop is never kept waiting long.
        sys.setswitchinterval(0.001)
        await self.link.connect()
        self.log("link.connected", url=self.cfg.link.url)
        await self.link.wait_healthy(self.cfg.link.health_timeout_s)
        params = await self.link.check_offboard_safety()
        self.log("link.params_ok", **params)
        await self.link.set_rates(self.cfg.link.telemetry_rate_hz)
        if self.link.state.in_air:
            # Never resume an old mission: PX4 would go back to OFFBOARD by itself.
            await self._safe_hold("started with the vehicle in the air")
        self.gripper = open_gripper(self.cfg.gripper, self.link.system)
        self._power = open_power(self.cfg.power, self.link.telemetry)
        await self._power.start()
        self._tasks = [
            asyncio.create_task(self._setpoint_loop(), name="setpoint-loop"),
            asyncio.create_task(self._reconnect_guard(), name="reconnect-guard"),
        ]
        self._loop = asyncio.get_running_loop()
        self._watchdog_thread = threading.Thread(target=self._watchdog, name="rtdpd-watchdog", daemon=True)
        self._watchdog_thread.start()

    async def close(self) -> None:
        self._stop.set()
        if self._fly_task is not None:
            self._fly_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._fly_task
        for task in getattr(self, "_tasks", []):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if self._power is not None:
            await self._power.close()
        if self.gripper is not None:
            await self.gripper.close()
        self._close_log()
        await self.link.close()
        self._executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ commands

    def start_mission(self, req: MissionRequest) -> None:
        if self.state not in (State.IDLE, State.ABORTED):
            raise MissionRefused(f"a mission is already running ({self.state.value}); abort it first")
        if self._mission_busy_since is not None:
            raise MissionRefused("the planner of the last mission is still busy; restart the daemon")
        if not (math.isfinite(req.lam) and 0.0 <= req.lam <= 1.0):
            raise MissionRefused(f"lambda must be within [0, 1], got {req.lam!r}")
        if not all(math.isfinite(g) for g in req.goal_ne_m):
            raise MissionRefused(f"goal must be finite metres north, east; got {req.goal_ne_m!r}")
        if math.hypot(*req.goal_ne_m) < self.cfg.mission.arrival_tolerance_m:
            raise MissionRefused("goal is where the vehicle already is")
        sample = self.link.sample
        if sample is None or time.monotonic() - sample.t_s > self.cfg.link.lost_after_s:
            raise MissionRefused("no position telemetry from the vehicle: check the link before starting")
        if not req.takeoff and not self.link.state.in_air:
            raise MissionRefused("the vehicle is on the ground: take off first or pass --takeoff")
        self.request = req
        self._watchdog_fired = None
        self.mission = None
        self._set_state(State.TAKEOFF if req.takeoff else State.STARTING, "mission accepted")
        self._fly_task = asyncio.create_task(self._fly(req), name="mission")

    def goal_from_gps(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """A WGS-84 goal as metres north, east of the mission start (or of here, before one)."""
        st, s = self.link.state, self.link.sample
        if not (math.isfinite(st.lat_deg) and math.isfinite(st.lon_deg)) or s is None:
            raise MissionRefused("no global position from the vehicle yet: give the goal as north,east metres")
        here = GeoReference(st.lat_deg, st.lon_deg, 0.0)
        north, east, _ = here.to_local(lat_deg, lon_deg, 0.0)
        m = self.mission
        if m is not None and m.start_ned is not None and self.state not in (State.IDLE, State.ABORTED):
            north += s.position_ned_m[0] - m.start_ned[0]
            east += s.position_ned_m[1] - m.start_ned[1]
        return north, east

    def set_goal(self, goal_ne_m: tuple[float, float]) -> None:
        if self.mission is None or self.state not in (State.TRANSPORT, State.FINAL, State.AT_GOAL):
            raise MissionRefused(f"no transport in flight ({self.state.value})")
        with self._mission_lock:
            self.mission.set_goal(goal_ne_m)
        if self.state is State.AT_GOAL:
            self._set_state(State.TRANSPORT, "goal changed")

    def set_lambda(self, lam: float) -> None:
        if self.mission is None or self.state not in (State.TRANSPORT, State.FINAL):
            raise MissionRefused(f"no transport in flight ({self.state.value})")
        with self._mission_lock:
            self.mission.set_lambda(lam)

    async def abort(self, reason: str = "abort requested") -> None:
        task = self._fly_task
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await self._safe_hold(reason)
        self._set_state(State.ABORTED, reason)

    async def gripper_command(self, action: str) -> dict[str, Any]:
        """``grab``, ``release`` or ``status`` on the configured gripper (GripperError on failure)."""
        if self.gripper is None:
            raise MissionRefused("the daemon is not connected yet: no gripper")
        result = await getattr(self.gripper, action)()
        return {"gripper": result.state.value, "reply": result.reply, "settle_s": result.settle_s}

    def status(self) -> dict[str, Any]:
        s = self.link.sample
        m = self.mission
        out: dict[str, Any] = {
            "state": self.state.value,
            "reason": self.reason,
            "connected": self.link.state.connected,
            "flight_mode": self.link.state.flight_mode,
            "armed": self.link.state.armed,
        }
        if s is not None:
            out["position_ned_m"] = [round(v, 3) for v in s.position_ned_m]
            out["speed_mps"] = round(math.hypot(*s.velocity_ned_mps[:2]), 3)
        if self.setpoint is not None:
            out["setpoint_ned_mps"] = [round(v, 3) for v in self.setpoint.velocity_ned_mps]
        if m is not None:
            out["lambda"] = m.lam
            out["remaining_m"] = round(m.remaining_m, 2)
            speed = out.get("speed_mps", 0.0)
            out["eta_s"] = round(m.remaining_m / speed, 1) if speed and speed > 0.3 else None
            out["replans"] = m.replans
        out["energy_j"] = round(self._energy.energy_j, 1)
        if self.last_summary is not None:
            out["last_flight"] = self.last_summary
        return out

    # ------------------------------------------------------------------ the flight

    def _set_state(self, state: State, reason: str) -> None:
        if state is not self.state:
            self.log("mission.state", old=self.state.value, new=state.value, reason=reason)
        self.state, self.reason = state, reason
        if self.flight_log is not None:
            self._log_row(event=f"{state.value}: {reason}")

    async def _fly(self, req: MissionRequest) -> None:
        cfg = self.cfg
        try:
            self.flight_log = FlightLog(cfg.service.log_dir, new_log_name())
            self.last_log_path = self.flight_log.path
            self._energy = EnergyCounter()
            self.sends = SendStats()
            self._replan_latency_ms = []
            if req.takeoff:
                await self._takeoff(req.altitude_m or cfg.service.takeoff_altitude_m)
            planner = Planner.from_config(cfg)
            env = environment_from_config(cfg)
            # Build the tables this transport needs before the set-point stream starts.
            distance = math.hypot(*req.goal_ne_m)
            loop = asyncio.get_running_loop()
            await loop.run_in_executor(self._executor, planner.replan, 0.0, distance, req.lam, env)
            mission = TransportMission(
                planner, env, MissionSettings.from_config(cfg), req.lam, req.goal_ne_m, plan_fn=self._plan_fn
            )
            self._set_state(State.STARTING, "first set-point")
            sample = self.link.sample or await self.link.next_sample(2.0)
            if sample is None:
                raise RtdpdError("no position telemetry: cannot start the transport")
            first = await asyncio.get_running_loop().run_in_executor(self._executor, mission.step, sample)
            self.mission = mission
            self.setpoint = first.setpoint
            await self.link.send_velocity(first.setpoint.velocity_ned_mps, first.setpoint.yaw_deg)
            await self.link.offboard.start()
            self._t_transport = time.monotonic()
            self._set_state(State.TRANSPORT, "offboard started")
            await self._mission_worker(mission)
            self._set_state(State.AT_GOAL, f"within {mission.remaining_m:.2f} m of B")
            if req.release_at_goal:
                self._set_state(State.RELEASING, "release at goal")
                assert self.gripper is not None
                result = await self.gripper.release()
                await asyncio.sleep(result.settle_s)
            self._set_state(State.HANDBACK, "land" if req.land else "hold")
            self._summary(mission, arrived=True)
            await self.link.offboard.stop()  # leaves PX4 in Hold
            if req.land:
                await self.link.action.land()
            self.setpoint = None
            self._set_state(State.IDLE, "mission complete")
        except asyncio.CancelledError:
            if self.mission is not None:
                self._summary(self.mission, arrived=False)
            raise
        except Exception as exc:  # any failure, ours or MAVSDK's or the gripper's: end safe
            self.log("mission.failed", error=str(exc))
            if self.mission is not None:
                self._summary(self.mission, arrived=False)
            await self._safe_hold(f"mission failed: {exc}")
            self._set_state(State.ABORTED, f"mission failed: {exc}")
        finally:
            self._mission_busy_since = None
            self._close_log()

    async def _takeoff(self, altitude_m: float) -> None:
        self._set_state(State.TAKEOFF, f"take-off to {altitude_m:g} m")
        await self.link.action.set_takeoff_altitude(altitude_m)
        await self.link.action.arm()
        await self.link.action.takeoff()
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            alt = self.link.state.relative_altitude_m
            if alt > altitude_m - 0.5 and self.link.state.flight_mode == "HOLD":
                return
            await asyncio.sleep(0.1)
        raise RtdpdError(f"take-off to {altitude_m:g} m did not complete within 60 s")

    async def _mission_worker(self, mission: TransportMission) -> None:
        loop = asyncio.get_running_loop()
        while True:
            sample = await self.link.next_sample(self.cfg.service.watchdog_s)
            if sample is None:
                continue  # the watchdog acts on stale telemetry
            self._mission_busy_since = time.monotonic()
            result = await loop.run_in_executor(self._executor, self._locked_step, mission, sample)
            self._mission_busy_since = None
            if self._watchdog_fired:
                raise RtdpdError(f"watchdog: {self._watchdog_fired}")
            self.setpoint = result.setpoint
            if any(isinstance(ev, Replanned) for ev in result.events):
                # A new decision goes out now, not at the next tick of the set-point loop.
                await self.link.send_velocity(result.setpoint.velocity_ned_mps, result.setpoint.yaw_deg)
                sent = time.monotonic()
                self.sends.times.append(sent)
                self._replan_latency_ms.append((sent - sample.t_s) * 1000.0)
            for ev in result.events:
                if isinstance(ev, Replanned):
                    self._log_row(
                        event=f"replan at boundary {ev.boundary}",
                        decision_mps=ev.result.decision_mps,
                        sweep_ms=ev.result.sweep_s * 1000.0,
                    )
                elif isinstance(ev, PlanFailed):
                    self._log_row(event=f"plan failed: {ev.message}")
                elif isinstance(ev, PhaseChanged) and ev.new is Phase.FINAL:
                    self._set_state(State.FINAL, ev.reason)
            if mission.phase is Phase.ARRIVED:
                return

    def _locked_step(self, mission: TransportMission, sample: Any) -> Any:
        with self._mission_lock:
            return mission.step(sample)

    # ------------------------------------------------------------------ set-point loop

    async def _setpoint_loop(self) -> None:
        period = 1.0 / self.cfg.service.setpoint_rate_hz
        log_every = max(1, round(self.cfg.service.setpoint_rate_hz / self.cfg.service.log_rate_hz))
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + k * period
            delay = deadline - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:  # late: do not burst to catch up, keep the grid
                k += int(-delay // period)
            now = time.monotonic()
            self._beats["loop"] = now
            self._sample_power(now)
            sp = self.setpoint
            if sp is not None and self.state in (
                State.STARTING,
                State.TRANSPORT,
                State.FINAL,
                State.AT_GOAL,
                State.RELEASING,
            ):
                await self.link.send_velocity(sp.velocity_ned_mps, sp.yaw_deg)
                sent = time.monotonic()
                self.sends.times.append(sent)
                if k % log_every == 0:
                    self._log_row()

    def _sample_power(self, now: float) -> None:
        latest = getattr(self._power, "latest", None)
        if latest is not None and self.state in (State.TRANSPORT, State.FINAL, State.AT_GOAL):
            self._energy.add(latest)

    def _log_row(self, **extra: Any) -> None:
        log = self.flight_log
        if log is None:
            return
        s = self.link.sample
        sp = self.setpoint
        m = self.mission
        latest = getattr(self._power, "latest", None)
        row: dict[str, Any] = {
            "t_s": time.monotonic() - (self._t_transport or time.monotonic()),
            "phase": self.state.value,
        }
        if s is not None:
            row.update(zip(("north_m", "east_m", "down_m"), s.position_ned_m, strict=True))
            row.update(zip(("v_north_mps", "v_east_mps", "v_down_mps"), s.velocity_ned_mps, strict=True))
        if sp is not None:
            row.update(zip(("sp_north_mps", "sp_east_mps", "sp_down_mps"), sp.velocity_ned_mps, strict=True))
        if latest is not None:
            row.update(voltage_v=latest.voltage_v, current_a=latest.current_a, power_w=latest.power_w)
        row["energy_j"] = self._energy.energy_j if self._energy.covered_s > 0 else None
        if m is not None:
            row["predicted_power_w"] = m.predicted_power_w
            row["lambda"] = m.lam
        row.update(extra)
        log.write(row)

    def _summary(self, mission: TransportMission, *, arrived: bool) -> None:
        t = time.monotonic() - self._t_transport if self._t_transport else 0.0
        measured_ok = self._energy.covered_s >= 0.9 * t if t > 0 else False
        summary: dict[str, Any] = {
            "arrived": arrived,
            "time_s": round(t, 3),
            "lambda": mission.lam,
            "goal_ne_m": list(mission.goal_rel),
            "remaining_m": round(mission.remaining_m, 3),
            "replans": mission.replans,
            "energy_measured_j": round(self._energy.energy_j, 1) if measured_ok else None,
            "energy_predicted_j": round(mission.predicted_energy_j, 1),
            "energy_source": "measured" if measured_ok else "predicted: the power sensor gave no current",
            "setpoints": self.sends.summary(),
            "replan_latency_ms_max": round(max(self._replan_latency_ms), 2) if self._replan_latency_ms else None,
            "settings": {
                "interval_m": self.cfg.planner.interval_m,
                "horizon_stages": self.cfg.planner.horizon_stages,
                "dv_mps": self.cfg.planner.dv_mps,
                "setpoint_rate_hz": self.cfg.service.setpoint_rate_hz,
            },
        }
        summary["energy_j"] = summary["energy_measured_j"] if measured_ok else summary["energy_predicted_j"]
        self.last_summary = summary
        self._pending_summary = summary
        self.log("mission.summary", **{k: v for k, v in summary.items() if k != "settings"})

    def _close_log(self) -> None:
        log, self.flight_log = self.flight_log, None
        if log is not None:
            log.close(getattr(self, "_pending_summary", None))
            self._pending_summary = None

    # ------------------------------------------------------------------ safety

    async def _safe_hold(self, reason: str) -> None:
        self.setpoint = None
        self.log("vehicle.hold", reason=reason)
        with contextlib.suppress(Exception):
            await self.link.offboard.stop()
        with contextlib.suppress(Exception):
            await self.link.action.hold()

    async def _reconnect_guard(self) -> None:
        was = self.link.state.connected
        while not self._stop.is_set():
            now = self.link.state.connected
            if now and not was:
                self.log("link.reconnected")
                if self.state not in (State.IDLE, State.ABORTED):
                    await self.abort("link lost and regained: not resuming the old set-points")
                elif self.link.state.in_air:
                    await self._safe_hold("reconnected with the vehicle in the air")
            was = now
            await asyncio.sleep(0.2)

    def _watchdog(self) -> None:
        bound = self.cfg.service.watchdog_s
        while not self._stop.wait(bound / 5):
            if self.state not in (State.TRANSPORT, State.FINAL, State.AT_GOAL, State.STARTING):
                continue
            now = time.monotonic()
            stalled = None
            if now - self._beats["loop"] > bound:
                stalled = f"set-point loop stalled {now - self._beats['loop']:.2f} s"
            elif self._mission_busy_since is not None and now - self._mission_busy_since > bound:
                stalled = f"planner stalled {now - self._mission_busy_since:.2f} s"
            elif (sample := self.link.sample) is None or now - sample.t_s > bound:
                age = math.inf if sample is None else now - sample.t_s
                stalled = f"telemetry stale {age:.2f} s"
            if stalled is None or self._watchdog_fired:
                continue
            self._watchdog_fired = stalled
            self.setpoint = None
            self.state, self.reason = State.ABORTED, f"watchdog: {stalled}"
            self.log("watchdog.hold", reason=stalled)
            # Stop MAVSDK's automatic re-send as soon as the loop can run (it may be the stuck
            # part): a stale set-point reaching PX4 later would put it back in OFFBOARD.
            asyncio.run_coroutine_threadsafe(self._safe_hold(f"watchdog: {stalled}"), self._loop)
            try:
                self.link.hold_now()
            except Exception as exc:  # any failure: nothing else is left to try from here
                self.log("watchdog.hold_failed", error=str(exc))
