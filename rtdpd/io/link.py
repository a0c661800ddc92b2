"""The daemon's link to PX4 through MAVSDK (``mavsdk`` ≥ 4, the native binding).

What this module guarantees the daemon:

* **Every call that waits on the vehicle has a timeout** (``link.call_timeout_s``) and runs
  on daemon threads (:mod:`rtdpd.io.calls`), so neither a stuck call nor shutdown can hang.
* **Commands that need an acknowledgement are retried within a bound** (arm, take-off,
  offboard start, Hold, land: ``link.command_retry_s``), stopping as soon as the vehicle shows
  the effect, because at 50 % packet loss one command in four loses its ACK.
* **The link is judged by the age of telemetry**, not MAVSDK's heartbeat flag, which flaps
  under packet loss. MAVSDK's callbacks write the newest telemetry into a
  :class:`VehicleCache` from its own threads; the loop and the watchdog read consistent
  :class:`VehicleSnapshot` objects, so a stuck event loop cannot make the watchdog blind.
* **The flight mode is trusted only when fresh**: reported by a heartbeat received since
  telemetry last resumed after an outage. A Hold commanded on a stale belief would cancel
  the Land or Return that PX4 began while the link was down.
* **A serial port that vanishes is named** (:meth:`MavsdkLink.vanished_port`): a USB cable pulled
  mid-flight leaves MAVSDK writing into nothing; the daemon says which device went away.
* **The ground station hears the mission** (:class:`StatusTexts`): short STATUSTEXT messages,
  queued without blocking, rate-limited, dropped while the link is down.
* **One mission, one set-point stream** (:class:`OffboardStream`): its own MAVSDK Offboard
  plugin and its own sender thread. Destroying the plugin ends MAVSDK's automatic 20 Hz
  re-send without any mode command — the only way to go silent without overriding PX4 —
  and a stream once silenced can never speak again, so an old mission cannot reach PX4.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import math
import os
import socket
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, replace
from typing import Any

from rtdpd import clock
from rtdpd.config import LinkConfig, parse_link_url
from rtdpd.errors import ConfigError, DaemonConflict, LinkError, LinkTimeout, UnsafeVehicleConfig
from rtdpd.io import stamps
from rtdpd.io.calls import DaemonThreadPool, bounded
from rtdpd.io.discovery import LISTEN_S, WATCH_S, Heard
from rtdpd.io.link_open import check_link_open, no_autopilot, open_failed, port_in_use
from rtdpd.io.px4_values import px4_float
from rtdpd.io.realtime import Priority, SenderClock, SenderSettings, raise_this_thread
from rtdpd.io.vehicle_link import SetpointStream
from rtdpd.logtypes import Log
from rtdpd.mission import Sample

OBL_ACTIONS = {
    0: "Position",
    1: "Altitude",
    2: "Manual",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}

#: MAVSDK results that mean PX4 (or MAVSDK's own checks) refused: retrying will not help.
_FINAL_RESULTS = {"COMMAND_DENIED", "COMMAND_DENIED_NOT_LANDED", "COMMAND_DENIED_LANDED_STATE_UNKNOWN",
                  "NO_SETPOINT_SET", "UNSUPPORTED", "INVALID_ARGUMENT", "PARAMETER_ERROR"}  # fmt: skip

#: Oldest attitude attached to a position sample (s): older says nothing of this sample's tilt.
ATTITUDE_FRESH_S = 0.2
#: Oldest autopilot wind estimate attached (s): PX4 sends WIND_COV at a few Hz, and wind is slow.
WIND_FRESH_S = 3.0


def _quiet(event: str, **kw: Any) -> None:
    return None


# --------------------------------------------------------------------------- telemetry cache


@dataclass(frozen=True)
class VehicleSnapshot:
    """The vehicle as last reported, read at ``now_s`` (monotonic)."""

    now_s: float
    lost_after_s: float
    sample: Sample | None = None
    flight_mode: str = "UNKNOWN"
    mode_t_s: float = -math.inf  # when a heartbeat last reported the mode
    regained_t_s: float = -math.inf  # when telemetry last resumed after an outage
    outage_t_s: float = -math.inf  # an outage known for certain (a vanished port) began; nothing before counts
    armed: bool = False
    in_air: bool = False
    relative_altitude_m: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    battery_pct: float | None = None
    battery_v: float | None = None
    battery_a: float | None = None  # PX4's own current (None: PX4 reports none, -1)
    battery_t_s: float | None = None  # when that BATTERY_STATUS arrived (monotonic)

    @property
    def telemetry_age_s(self) -> float:
        return math.inf if self.sample is None else self.now_s - self.sample.t_s

    @property
    def alive(self) -> bool:
        """Telemetry is arriving (the only honest test of a link under packet loss)."""
        fresh = self.sample is not None and self.sample.t_s > self.outage_t_s
        return fresh and self.telemetry_age_s <= self.lost_after_s

    @property
    def mode_trusted(self) -> bool:
        """The mode comes from a heartbeat received since the link last came back."""
        return self.alive and self.mode_t_s >= self.regained_t_s and math.isfinite(self.mode_t_s)

    def in_mode(self, *names: str) -> bool:
        return self.mode_trusted and self.flight_mode in names

    def reports(self, name: str, since_s: float) -> bool:
        """A heartbeat received after ``since_s`` (a command's start) says ``name``: the cached
        mode from before the command proves nothing (at 50 % loss heartbeats go missing for
        seconds)."""
        return self.mode_trusted and self.mode_t_s > since_s and self.flight_mode == name


class VehicleCache:
    """Newest telemetry, written by MAVSDK's callback threads, read by anyone."""

    def __init__(self, lost_after_s: float, on_sample: Callable[[], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._snap = VehicleSnapshot(0.0, lost_after_s)
        self._on_sample = on_sample
        self.samples = 0
        self._attitude: tuple[float, tuple[float, float, float]] | None = None  # (when, roll/pitch/yaw rad)
        self._wind: tuple[float, tuple[float, float]] | None = None  # (when, air velocity N/E m/s)
        self.reports = stamps.EstimatorReports()  # PX4's reset counter, global altitude, estimator flags

    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        with self._lock:
            snap = self._snap
        return replace(snap, now_s=clock.now() if now_s is None else now_s)

    def _update(self, **fields: Any) -> None:
        with self._lock:
            self._snap = replace(self._snap, **fields)

    def position_velocity(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        self._store((p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s), None)

    def local_position(self, lp: stamps.LocalPosition) -> None:
        """LOCAL_POSITION_NED with PX4's stamp (MavlinkDirect), and PX4's estimator reports with it."""
        boot_s, pos, vel = lp
        self._store(pos, vel, boot_s)

    def _store(self, pos: tuple[float, float, float], vel: tuple[float, float, float], boot_s: float | None) -> None:
        now = clock.now()
        att = self._attitude
        attitude = att[1] if att is not None and now - att[0] <= ATTITUDE_FRESH_S else None
        w = self._wind
        wind = w[1] if w is not None and now - w[0] <= WIND_FRESH_S else None
        sample = Sample(now, pos, vel, attitude, wind)
        if boot_s is not None:
            r = self.reports
            sample = replace(sample, autopilot_t_s=boot_s, reset_counter=r.reset_counter,
                             height_alt_m=r.height_at(boot_s, vel[2]), estimator_flags=r.flags_at(boot_s))  # fmt: skip
        with self._lock:
            old = self._snap
            fields: dict[str, Any] = {"sample": sample}
            if old.sample is not None and (now - old.sample.t_s > old.lost_after_s or old.sample.t_s <= old.outage_t_s):
                fields["regained_t_s"] = now  # an outage ended: modes heard before it are stale
            self._snap = replace(old, **fields)
            self.samples += 1
        if self._on_sample is not None:
            self._on_sample()

    def outage(self) -> None:
        """The link is known to be cut (its serial device vanished): what was heard before
        proves nothing, so the link is lost until new telemetry comes, and the flight mode
        untrusted until a heartbeat after that — however young the last sample is."""
        self._update(outage_t_s=clock.now())

    def attitude_euler(self, e: Any) -> None:
        """The newest attitude, attached to the next position sample (wind learning reads it)."""
        self._attitude = (
            clock.now(),
            (math.radians(e.roll_deg), math.radians(e.pitch_deg), math.radians(e.yaw_deg)),
        )

    def wind(self, w: Any) -> None:
        """PX4's wind estimate (WIND_COV; sent only while its EKF2 estimates the wind)."""
        x, y = float(w.wind_x_ned_m_s), float(w.wind_y_ned_m_s)
        if math.isfinite(x) and math.isfinite(y):
            self._wind = (clock.now(), (x, y))

    def flight_mode(self, mode: Any) -> None:
        self._update(flight_mode=getattr(mode, "name", str(mode)), mode_t_s=clock.now())

    def armed(self, value: Any) -> None:
        self._update(armed=bool(value))

    def in_air(self, value: Any) -> None:
        self._update(in_air=bool(value))

    def position(self, pos: Any) -> None:
        self._update(relative_altitude_m=pos.relative_altitude_m, lat_deg=pos.latitude_deg, lon_deg=pos.longitude_deg)

    def battery(self, b: Any) -> None:
        pct = b.remaining_percent
        volts = b.voltage_v
        self._update(
            battery_pct=float(pct) if pct is not None and math.isfinite(pct) and pct >= 0 else None,
            battery_v=float(volts) if volts is not None and math.isfinite(volts) and volts > 0 else None,
            battery_a=_current(getattr(b, "current_battery_a", None)),
            battery_t_s=clock.now(),
        )


def _current(amps: Any) -> float | None:
    """BATTERY_STATUS current: None where PX4 reports none (-1, NaN)."""
    return float(amps) if amps is not None and math.isfinite(amps) and amps >= 0 else None


# --------------------------------------------------------------------------- set-point stream


class OffboardStream:
    """One mission's velocity set-points to PX4.

    :meth:`post` never blocks: the newest set-point wins and a sender thread of its own hands
    it to MAVSDK, so a slow serial port or a stuck MAVSDK call delays only that thread (the
    watchdog sees its :attr:`last_send_s` age). While the loop is late the thread repeats the
    newest set-point on its own clock, at a priority of its own (:mod:`rtdpd.io.realtime`).
    :meth:`silence` destroys the MAVSDK Offboard plugin, which ends MAVSDK's 20 Hz re-send of
    the last set-point, and stops the thread.
    """

    def __init__(
        self,
        system: Any,
        name: str = "rtdpd-setpoints",
        *,
        sender: SenderSettings | None = None,
        log: Log | None = None,
        plugin: Any = None,
        clock: Callable[[], float] = time.monotonic,
        wait: Callable[[threading.Condition, float | None], object] | None = None,
    ) -> None:
        """``sender``: its rate, priority and repeat bound (:mod:`rtdpd.io.realtime`); ``plugin``,
        ``clock`` and ``wait`` (how the thread waits on its condition) are for tests."""
        if plugin is None:
            from mavsdk.plugins.offboard import Offboard

            plugin = Offboard(system)
        self._plugin: Any = plugin
        self._cond = threading.Condition()
        self._pending: tuple[tuple[float, float, float], float] | None = None
        self._silenced = False
        self._sender = sender or SenderSettings()
        self._log = log or _quiet
        self._clock = clock
        self._wait = wait or (lambda cond, timeout: cond.wait(timeout))
        self._sched = SenderClock(self._sender.period_s, self._sender.repeat_for_s)
        self._newest: tuple[tuple[float, float, float], float] | None = None  # the last one handed over
        self.priority: Priority | None = None  # what the sender thread got, once it runs
        self.post_times: list[float] = []  # the loop's posts (fresh set-points), monotonic
        self.repeats = 0  # sends that repeated the newest set-point while the loop was late
        self.send_times: list[float] = []  # completed sends (monotonic), appended by the sender thread
        self.last_send_s: float | None = None
        self.errors = 0
        self.last_error: str | None = None
        self._first_sent = threading.Event()
        self.destroyed = threading.Event()  # MAVSDK's plugin (and its re-send) is gone
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def silenced(self) -> bool:
        return self._silenced

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        with self._cond:
            if self._silenced:
                return
            self._pending = (velocity_ned, yaw_deg)
            now = self._clock()
            self._sched.posted(now)
            self.post_times.append(now)
            self._cond.notify()

    def _next(self) -> tuple[tuple[tuple[float, float, float], float], bool] | None:
        """Wait (holding the condition) for what to send next and whether it is fresh; None: silenced."""
        while not self._silenced:
            wait = self._sched.wait_s(self._clock(), self._pending is not None)
            if wait is not None and wait <= 0.0:
                fresh = self._pending is not None
                item = self._pending if fresh else self._newest
                self._pending = None
                if item is not None:
                    self._newest = item
                    return item, fresh
                wait = None
            self._wait(self._cond, wait)
        return None

    def _run(self) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        # Once, before the first send: the priority this thread may have, and the log line saying so.
        self.priority = raise_this_thread(self._sender)
        self._log("setpoints.sender", level="info" if self.priority.refused is None else "warning",
                  priority=self.priority.got, refused=self.priority.refused)  # fmt: skip
        while True:
            with self._cond:
                nxt = self._next()
                if nxt is None:
                    return
                plugin = self._plugin
                ((vn, ve, vd), yaw), fresh = nxt
                self._sched.sent(self._clock(), fresh)  # the grid follows send attempts, failed ones too
            try:
                plugin.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw))
            except Exception as exc:  # a MAVSDK error or a destroyed plugin: counted, never fatal here
                self.errors += 1
                self.last_error = str(exc)
                continue
            now = self._clock()
            self.repeats += not fresh
            self.last_send_s = now
            self.send_times.append(now)
            self._first_sent.set()

    async def wait_first_send(self, timeout_s: float) -> None:
        ok = await asyncio.to_thread(self._first_sent.wait, timeout_s)
        if not ok:
            raise LinkTimeout(
                f"the first set-point did not go out within {timeout_s:g} s ({self.last_error or 'no error'})"
            )

    def start_call(self) -> Callable[[], Any]:
        """The blocking ``offboard.start()`` of this stream's plugin (for :meth:`MavsdkLink.command`)."""
        return self._plugin.start

    def silence(self) -> None:
        """Stop for good, from any thread, without waiting: our sender stops at once, and MAVSDK's
        re-send stops when the plugin is destroyed — by a thread of its own, after the sender's
        last call has returned (destroying it under a call in flight would free what that call
        uses), so a sender stuck on a serial port never holds up the caller."""
        with self._cond:
            if self._silenced:
                return
            self._silenced = True
            self._cond.notify()

        def destroy() -> None:
            self._thread.join()
            with contextlib.suppress(Exception):
                self._plugin.destroy()
            self.destroyed.set()

        threading.Thread(target=destroy, name="rtdpd-setpoints-end", daemon=True).start()


# --------------------------------------------------------------------------- the link


def check_link_free(url: str) -> None:
    """Refuse a ``udpin://HOST:PORT`` link another process already listens on.

    MAVSDK would share the port and two daemons would both command the vehicle; a second
    ``serve`` must stop here and say so. Serial ports (and TCP, udpout) are left to the
    control-socket lock.
    """
    try:
        parsed = parse_link_url("link.url", url)
    except ConfigError:
        return
    if parsed.scheme != "udpin":
        return
    host, port = parsed.host, parsed.port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host or "0.0.0.0", port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise DaemonConflict(port_in_use(url, "link.url", port)) from exc


#: Our log levels as MAVSDK's StatusTextType names (MAVSDK sends MAV_SEVERITY_ERROR 3, WARNING 4, INFO 6).
_TEXT_TYPES = {"critical": "CRITICAL", "error": "ERROR", "warning": "WARNING", "info": "INFO", "debug": "DEBUG"}


class StatusTexts:
    """STATUSTEXT to the ground station without ever blocking the caller.

    :meth:`post` (any thread) queues at most :attr:`QUEUE` texts and at most :attr:`BURST` at once,
    then one per second (a token bucket: a failing mission must not flood a 57600-baud radio); a
    text posted while ``alive()`` is false is dropped, since a text queued in an outage would
    arrive stale. One thread of its own hands them to MAVSDK's ServerUtility plugin.
    """

    QUEUE = 8
    BURST = 5.0
    PER_S = 1.0

    def __init__(self, system: Any, alive: Callable[[], bool]) -> None:
        from mavsdk.plugins.server_utility import ServerUtility

        self._plugin: Any = ServerUtility(system)
        self._alive = alive
        self._cond = threading.Condition()
        self._queue: deque[tuple[str, str]] = deque(maxlen=self.QUEUE)
        self._tokens = self.BURST
        self._t_s = clock.now()
        self._closed = False
        self.sent: list[tuple[str, str]] = []  # (level, text), appended by the sender thread
        self.dropped = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="rtdpd-statustext", daemon=True)
        self._thread.start()

    def post(self, text: str, level: str = "info") -> bool:
        """Queue ``text`` (cut to MAVLink's 50 bytes); False if it was dropped."""
        now = clock.now()
        with self._cond:
            self._tokens = min(self.BURST, self._tokens + (now - self._t_s) * self.PER_S)
            self._t_s = now
            if self._closed or self._tokens < 1.0 or not self._alive():
                self.dropped += 1
                return False
            self._tokens -= 1.0
            self._queue.append((level, text.encode("utf-8")[:50].decode("utf-8", "ignore")))
            self._cond.notify()
        return True

    def _run(self) -> None:
        from mavsdk.plugins.server_utility import StatusTextType

        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                level, text = self._queue.popleft()
            try:
                self._plugin.send_status_text(StatusTextType[_TEXT_TYPES.get(level, "INFO")], text)
                self.sent.append((level, text))
            except Exception:  # a link error: the text is lost, the flight is not affected
                self.errors += 1

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(1.0)


class MavsdkLink:
    """Connection, health, safety checks and commands; see the module docstring."""

    def __init__(self, cfg: LinkConfig, log: Log | None = None) -> None:
        self.cfg = cfg
        self.log = log or _quiet
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sample_event: asyncio.Event | None = None
        self._wake_pending = threading.Event()
        self.cache = VehicleCache(cfg.lost_after_s, self._wake_loop)
        self._pool = DaemonThreadPool(4, "rtdpd-mavsdk")
        self._mavsdk: Any = None
        self.system: Any = None
        self.system_id: int | None = None  # the autopilot's MAVLink system id, once chosen
        self.telemetry: Any = None
        self.action: Any = None
        self.param: Any = None
        self._subscriptions: list[tuple[Any, Any]] = []
        self._unsubscribe_stamped: Callable[[], None] | None = None
        self._hold_results: list[str] = []
        self.texts: StatusTexts | None = None
        url = parse_link_url("link.url", cfg.url)
        self._serial_path = url.path if url.serial else None
        self._handle: Any = None  # MAVSDK's handle of the link.url connection
        self._forwarding: Any = None
        self.heard = Heard(cfg.url, cfg.system_id)  # every system id heard on the link
        self._systems_seen = 0  # MAVSDK's system count at the last look

    def vanished_port(self) -> str | None:
        """The serial device of ``link.url`` if its node is gone (USB unplugged), else None; a
        vanished port is an outage (:meth:`VehicleCache.outage`) from the moment it is seen."""
        path = self._serial_path
        if path is None or os.path.exists(path):
            return None
        self.cache.outage()
        return path

    async def reopen_serial(self) -> None:
        """Open ``link.url`` again after its device came back (USB re-plugged).

        MAVSDK keeps reading the old, dead file descriptor and never reopens the port itself, so
        without this the link would stay lost until the daemon restarts. The system and its
        subscriptions survive: telemetry resumes on the same plugins."""
        if self._mavsdk is None or self._serial_path is None:
            return
        mavsdk, old = self._mavsdk, self._handle
        forwarding = self._forwarding

        def reopen() -> Any:
            if old is not None:
                with contextlib.suppress(Exception):
                    mavsdk.remove_connection(old)
            return mavsdk.add_any_connection_with_handle_and_forwarding(self.cfg.url, forwarding)

        from mavsdk.exceptions import MavsdkError

        self._handle = None
        try:
            self._handle = await self.call(reopen, what=f"reopening {self.cfg.url}")
        except (ConnectionError, MavsdkError) as exc:
            raise LinkError(f"cannot reopen {self.cfg.url} (link.url): {exc}") from exc

    @property
    def mavsdk(self) -> Any:
        """MAVSDK itself once connected (None before and after): its server components for rtdpd.io.gcs_link."""
        return self._mavsdk

    def status_text(self, text: str, level: str = "info") -> None:
        """A STATUSTEXT for the ground station, from any thread, never blocking (dropped when not connected)."""
        if self.texts is not None:
            self.texts.post(text, level)

    # ------------------------------------------------------------------ reading

    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        return self.cache.snapshot(now_s)

    @property
    def sample(self) -> Sample | None:
        return self.cache.snapshot().sample

    def _wake_loop(self) -> None:
        loop = self._loop
        if loop is None or self._wake_pending.is_set():
            return
        self._wake_pending.set()
        with contextlib.suppress(RuntimeError):  # the loop is closing: nobody waits any more
            loop.call_soon_threadsafe(self._set_sample_event)

    def _set_sample_event(self) -> None:
        self._wake_pending.clear()
        if self._sample_event is not None:
            self._sample_event.set()

    async def next_sample(self, timeout_s: float) -> Sample | None:
        """Wait for a sample newer than the one seen when called (None on timeout)."""
        assert self._sample_event is not None
        before = self.cache.samples
        self._sample_event.clear()
        if self.cache.samples != before:
            return self.sample
        try:
            # asyncio.timeout, not wait_for: Python 3.11's wait_for loses a cancellation that
            # arrives as the event fires, which would leave a mission worker uncancellable.
            async with asyncio.timeout(timeout_s):
                await self._sample_event.wait()
        except TimeoutError:
            return None
        return self.sample

    # ------------------------------------------------------------------ calls

    async def call(self, fn: Callable[..., Any], *args: Any, what: str, timeout_s: float | None = None) -> Any:
        """A blocking MAVSDK call on the link's threads, bounded by ``link.call_timeout_s``."""
        return await bounded(self._pool, fn, *args, timeout_s=timeout_s or self.cfg.call_timeout_s, what=what)

    async def command(
        self,
        what: str,
        fn: Callable[..., Any],
        *args: Any,
        done: Callable[[VehicleSnapshot], bool] | None = None,
        still_wanted: Callable[[VehicleSnapshot], bool] | None = None,
        budget_s: float | None = None,
        retry_refusals: bool = False,
    ) -> None:
        """A command that needs PX4's acknowledgement, retried within ``link.command_retry_s``.

        Stops at once when ``done`` shows the effect (the ACK may be lost while the command
        was carried out) or when ``still_wanted`` says it no longer applies; a refusal by PX4
        is final and raised as :class:`LinkError`, unless ``retry_refusals`` (a refusal whose
        cause passes, such as OFFBOARD before PX4 has seen a set-point).
        """
        budget = self.cfg.command_retry_s if budget_s is None else budget_s
        deadline = clock.now() + budget
        attempts, last = 0, "no attempt"
        while True:
            snap = self.snapshot()
            if done is not None and done(snap):
                return
            if still_wanted is not None and not still_wanted(snap):
                return
            attempts += 1
            remaining = deadline - clock.now()
            try:
                await self.call(fn, *args, what=what, timeout_s=max(0.2, min(self.cfg.call_timeout_s, remaining)))
                return
            except LinkTimeout as exc:
                last = str(exc)
            except Exception as exc:  # MAVSDK's ActionError / OffboardError carry a result name
                name = getattr(getattr(exc, "result", None), "name", type(exc).__name__)
                if name in _FINAL_RESULTS and not (retry_refusals and name == "COMMAND_DENIED"):
                    raise LinkError(f"{what}: PX4 refused ({name})") from exc
                last = name
            if done is not None and done(self.snapshot()):
                return
            if clock.now() >= deadline:
                raise LinkError(f"{what}: no success after {attempts} attempts in {budget:g} s (last: {last})")
            self.log("link.retry", level="warning", what=what, attempt=attempts, error=last)
            await asyncio.sleep(min(0.2, max(0.0, deadline - clock.now())))

    # ------------------------------------------------------------------ connection

    async def connect(self) -> None:
        from mavsdk.component_type import ComponentType
        from mavsdk.enums import ForwardingOption
        from mavsdk.exceptions import MavsdkError
        from mavsdk.mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self._loop = asyncio.get_running_loop()
        self._sample_event = asyncio.Event()
        cfg = self.cfg
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        # With link.forward_url both connections forward (MAVSDK passes what one receives to the
        # other), so QGroundControl or a log recorder shares the autopilot link through us.
        forwarding = ForwardingOption.ON if cfg.forward_url else ForwardingOption.OFF
        self._forwarding = forwarding
        for key, url in (("link.url", cfg.url), ("link.forward_url", cfg.forward_url)):
            if not url:
                continue
            check_link_open(url, key)  # a missing device, no permission, a busy port: one line naming the fix
            try:
                handle = await self.call(
                    self._mavsdk.add_any_connection_with_handle_and_forwarding, url, forwarding, what=f"opening {url}"
                )
            except (ConnectionError, MavsdkError) as exc:
                raise open_failed(url, key, exc) from exc
            if key == "link.url":
                self._handle = handle
        system = await self._autopilot(cfg.connect_timeout_s)
        if system is None:  # a serial link is listened to once more (1.5 s) to say why
            raise LinkError(await asyncio.to_thread(no_autopilot, cfg.url, cfg.connect_timeout_s, self.heard.named()))
        self.system = system
        self.texts = StatusTexts(system, lambda: self.cache.snapshot().alive)
        self.telemetry = Telemetry(system)
        self.action = Action(system)
        self.param = Param(system)
        tel, cache = self.telemetry, self.cache
        try:  # samples on PX4's clock; MAVSDK's PositionVelocityNed (arrival time only) where that fails
            self._unsubscribe_stamped = await self.call(
                stamps.subscribe, system, cache.local_position, cache.reports, what="subscribing to LOCAL_POSITION_NED"
            )
        except Exception as exc:
            self.log("link.no_autopilot_stamps", level="warning", error=str(exc))
            on_pv = _drop_user_data(cache.position_velocity)
            handle = await self.call(tel.subscribe_position_velocity_ned, on_pv, what="subscribing to telemetry")
            self._subscriptions.append((tel.unsubscribe_position_velocity_ned, handle))
        for sub, unsub, cb in (
            (tel.subscribe_flight_mode, tel.unsubscribe_flight_mode, cache.flight_mode),
            (tel.subscribe_armed, tel.unsubscribe_armed, cache.armed),
            (tel.subscribe_in_air, tel.unsubscribe_in_air, cache.in_air),
            (tel.subscribe_position, tel.unsubscribe_position, cache.position),
            (tel.subscribe_battery, tel.unsubscribe_battery, cache.battery),
            (tel.subscribe_attitude_euler, tel.unsubscribe_attitude_euler, cache.attitude_euler),
            (tel.subscribe_wind, tel.unsubscribe_wind, cache.wind),
        ):
            handle = await self.call(sub, _drop_user_data(cb), what="subscribing to telemetry")
            self._subscriptions.append((unsub, handle))

    async def _listen(self) -> list[Any]:
        """MAVSDK's systems now; every id not heard before is named in the journal."""
        mavsdk = self._mavsdk

        def systems_now() -> list[tuple[Any, int, bool]]:  # C calls: on the link's threads, not the loop
            return [(s, s.get_system_id(), s.has_autopilot()) for s in mavsdk.get_systems()]

        found = await self.call(systems_now, what="listing the systems on the link")
        self._systems_seen = len(found)
        for _, sid, autopilot in found:
            if self.heard.add(sid, autopilot):
                chosen = self.system_id if self.system_id is not None else self.heard.wanted
                other = autopilot and chosen is not None and sid != chosen  # an autopilot we do not fly
                self.log("link.system_heard", level="warning" if other else "info", system_id=sid, autopilot=autopilot,
                         systems=self.heard.named(), link_system_id=self.heard.wanted or "auto")  # fmt: skip
        return [s for s, _, _ in found]

    async def _autopilot(self, timeout_s: float) -> Any:
        """The autopilot to fly (``link.system_id``, or with ``auto`` the only one heard); None on
        timeout. With ``auto`` a second autopilot heard refuses (LinkError listing them), now or
        while the daemon gets ready (:meth:`check_autopilots`)."""
        deadline = clock.now() + timeout_s
        wanted = self.cfg.system_id
        while clock.now() < deadline:
            systems = await self._listen()
            self.heard.check()
            sid = self.heard.choice()
            if sid is not None:
                chosen = next(s for s in systems if s.get_system_id() == sid)
                self.system_id = sid
                self.log("link.autopilot", system_id=sid, link_system_id=wanted or "auto", systems=self.heard.named())
                return chosen
            await asyncio.sleep(0.1)
        if wanted is None:
            return None
        raise LinkError(
            f"no autopilot with system id {wanted} (link.system_id) answered on {self.cfg.url} within "
            f"{timeout_s:g} s; system ids seen: {self.heard.named()}"
        )

    async def check_autopilots(self, listen_s: float = 0.0) -> None:
        """Listen until ``listen_s`` after the first autopilot was heard, naming every new id;
        with ``link.system_id: auto`` raise :class:`LinkError` once a second autopilot answers."""
        while True:
            await self._listen()
            self.heard.check()
            if self.heard.listened_s() >= listen_s:
                return
            await asyncio.sleep(0.1)

    async def settle_discovery(self) -> None:
        """Before the daemon is ready: heard the link long enough for any other autopilot's heartbeat."""
        await self.check_autopilots(LISTEN_S)

    async def watch_systems(self) -> None:
        """While the daemon runs: name every system id that appears later (a warning; nothing
        changes in flight, the autopilot flown stays the one chosen at start)."""
        while True:
            await asyncio.sleep(WATCH_S)
            with contextlib.suppress(Exception):
                count = await self.call(self._mavsdk.system_count, what="counting the systems on the link")
                if count != self._systems_seen:  # a new one (or one known as an autopilot only now: rare)
                    await self._listen()

    async def close(self) -> None:
        """Unsubscribe and destroy MAVSDK, never waiting more than about 2 s in all."""
        subs, self._subscriptions = self._subscriptions, []
        mavsdk, self._mavsdk = self._mavsdk, None
        texts, self.texts = self.texts, None
        stamped, self._unsubscribe_stamped = self._unsubscribe_stamped, None

        def teardown() -> None:
            if texts is not None:
                texts.close()
            if stamped is not None:
                stamped()
            for unsub, handle in subs:
                with contextlib.suppress(Exception):
                    unsub(handle)
            if mavsdk is not None:
                with contextlib.suppress(Exception):
                    mavsdk.destroy()

        thread = threading.Thread(target=teardown, name="rtdpd-mavsdk-teardown", daemon=True)
        thread.start()
        await asyncio.to_thread(thread.join, 2.0)
        self._pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ readiness

    async def wait_healthy(self, timeout_s: float, on_wait: Callable[[str], None] | None = None) -> None:
        deadline = clock.now() + timeout_s
        who = f"autopilot system id {self.system_id}"
        why = f"no health report from {who} yet"
        while clock.now() < deadline:
            await self.check_autopilots()  # a second autopilot on the link refuses (link.system_id: auto)
            try:
                h = await self.call(self.telemetry.health, what="reading health")
            except LinkTimeout:
                h = None
            if h is not None:
                checks = {
                    "local position": h.is_local_position_ok,
                    "global position": h.is_global_position_ok,
                    "home position": h.is_home_position_ok,
                    "armable": h.is_armable,
                }
                failing = [name for name, ok in checks.items() if not ok]
                if not failing:
                    return
                why = f"{who}: " + ", ".join(failing) + " not OK"
            if on_wait is not None:
                on_wait(why)
            await asyncio.sleep(0.2)
        raise LinkError(f"the vehicle is not ready after {timeout_s:g} s: {why} (link.health_timeout_s)")

    async def check_offboard_safety(self) -> dict[str, float | int]:
        """Read COM_OF_LOSS_T and COM_OBL_RC_ACT; raise :class:`UnsafeVehicleConfig` if a lost
        companion would leave the vehicle flying."""
        loss_t = await self._param("COM_OF_LOSS_T", self.param.get_param_float, "a lost companion is not detected")
        action = await self._param("COM_OBL_RC_ACT", self.param.get_param_int, "the offboard-loss action is unknown")
        if not math.isfinite(loss_t) or loss_t <= 0 or loss_t > self.cfg.max_offboard_loss_s:
            raise UnsafeVehicleConfig(
                f"PX4 COM_OF_LOSS_T is {loss_t:g} s; set it to at most {self.cfg.max_offboard_loss_s:g} s "
                "(link.max_offboard_loss_s) so a lost companion is noticed quickly"
            )
        if action not in self.cfg.safe_offboard_loss_actions:
            safe = ", ".join(f"{a} ({OBL_ACTIONS.get(a, '?')})" for a in self.cfg.safe_offboard_loss_actions)
            fix = min(self.cfg.safe_offboard_loss_actions, key=lambda a: a != 4, default=4)  # Land if allowed
            raise UnsafeVehicleConfig(
                f"PX4 COM_OBL_RC_ACT is {action} ({OBL_ACTIONS.get(action, 'unknown')}): on offboard loss the vehicle "
                f"would not end the flight; set COM_OBL_RC_ACT to one of {safe} (link.safe_offboard_loss_actions), "
                f"e.g. `param set COM_OBL_RC_ACT {fix}` in PX4's shell, "
                f"`rtdpd sim-vehicle --param COM_OBL_RC_ACT={fix}` on the test vehicle"
            )
        return {"COM_OF_LOSS_T": px4_float(loss_t), "COM_OBL_RC_ACT": action}

    async def read_floats(self, names: tuple[str, ...]) -> dict[str, float]:
        """Parameters that tune the flight but do not gate it: each read once within the call
        timeout; those that do not answer (or are not finite) are left out for the caller's defaults."""
        out: dict[str, float] = {}
        for name in names:
            try:
                value = await self.call(
                    self.param.get_param_float,
                    name,
                    what=f"reading PX4 parameter {name}",
                    timeout_s=self.cfg.call_timeout_s,
                )
            except Exception:
                continue
            if isinstance(value, (int, float)) and math.isfinite(value):
                out[name] = px4_float(value)  # PX4's float32 as set (1.8, not 1.7999999523162842)
        return out

    async def _param(self, name: str, getter: Callable[[str], Any], why: str) -> Any:
        """A parameter read at start-up. MAVSDK retries the parameter protocol itself for several
        seconds on a lossy link, so each call gets that long and the reads get the connection's
        budget (``link.connect_timeout_s``): nothing flies before they have answered."""
        deadline = clock.now() + max(self.cfg.command_retry_s, self.cfg.connect_timeout_s)
        while True:
            try:
                return await self.call(
                    getter, name, what=f"reading PX4 parameter {name}", timeout_s=max(10.0, self.cfg.call_timeout_s)
                )
            except Exception as exc:
                if clock.now() >= deadline:
                    raise UnsafeVehicleConfig(f"cannot read PX4 parameter {name} ({exc}); without it {why}") from exc
            await asyncio.sleep(0.2)

    async def set_rates(self, rate_hz: float) -> None:
        for setter in (self.telemetry.set_rate_position_velocity_ned, self.telemetry.set_rate_position):
            with contextlib.suppress(Exception):  # a vehicle that refuses keeps its default rate
                await self.call(setter, rate_hz, what="setting a telemetry rate")

    # ------------------------------------------------------------------ commands

    def battery_source(self) -> _BatterySource:
        """BATTERY_STATUS for the ``mavlink`` power backend, on this link's bounded threads."""
        return _BatterySource(self)

    def open_stream(self, sender: SenderSettings | None = None) -> OffboardStream:
        if self.system is None:
            raise LinkError("not connected to the autopilot")
        return OffboardStream(self.system, sender=sender, log=self.log)

    async def hold_if_offboard(
        self,
        reason: str,
        *,
        wait_mode_s: float | None = None,
        ours: tuple[str, ...] = ("OFFBOARD",),
        switched_s: float | None = None,
        switched_to: str = "OFFBOARD",
    ) -> str:
        """Command Hold only while PX4 is (freshly known to be) in a mode we put it in —
        OFFBOARD, or TAKEOFF while our take-off climbs; say what was done.

        A vehicle in Land, Return or any mode PX4 or a pilot chose is left alone, and no
        command goes out on a belief older than the last outage: the autopilot has the last word.
        ``switched_s``: when PX4 acknowledged our switch to OFFBOARD; a mode heard before then
        is the one PX4 has left, so OFFBOARD (``switched_to``: TAKEOFF after our take-off) is believed instead.
        """
        deadline = clock.now() + (self.cfg.lost_after_s + 1.5 if wait_mode_s is None else wait_mode_s)
        snap = self.snapshot()
        while not snap.mode_trusted and clock.now() < deadline:
            await asyncio.sleep(0.05)
            snap = self.snapshot()
        if not snap.mode_trusted:
            why = "no fresh flight mode from PX4 (link down): its offboard-loss action ends the flight"
            self.log("vehicle.hold_skipped", level="warning", reason=reason, why=why)
            return "not sent: link down"
        mode = snap.flight_mode
        if switched_s is not None and snap.mode_t_s <= switched_s:
            mode = switched_to
        if mode not in ours:
            self.log("vehicle.left_alone", level="warning", reason=reason, flight_mode=mode)
            return f"not sent: PX4 in {mode}"
        self.log("vehicle.hold", level="warning", reason=reason)
        t0 = clock.now()
        await self.command(
            "Hold",
            self.action.hold,
            done=lambda s: s.reports("HOLD", t0),
            still_wanted=lambda s: not s.mode_trusted or s.mode_t_s <= t0 or s.flight_mode in ours,
        )
        return "sent"

    def hold_nowait(self, on_result: Callable[[str], None] | None = None, *, switched_s: float | None = None) -> bool:
        """Hold from any thread without waiting (the watchdog's call, which must not block),
        only if PX4 is freshly known to be in OFFBOARD (``switched_s`` as for
        :meth:`hold_if_offboard`). True if the command went out."""
        snap = self.snapshot()
        believed = snap.mode_trusted and switched_s is not None and snap.mode_t_s <= switched_s
        if self.action is None or not (snap.in_mode("OFFBOARD") or believed):
            return False

        def done(result: Any, _user_data: Any = None) -> None:
            if on_result is not None:
                on_result(getattr(result, "name", str(result)))

        self.action.hold_async(done)
        return True


    # ------------------------------------------------------------------ intentions (VehicleLink)

    def _plugin(self, name: str) -> Any:
        plugin = getattr(self, name)
        if plugin is None:
            raise LinkError("not connected to the autopilot")
        return plugin

    async def arm(self) -> None:
        await self.command("arm", self._plugin("action").arm, done=lambda s: s.armed)

    async def takeoff(self, altitude_m: float) -> float:
        act = self._plugin("action")
        await self.command("set take-off altitude", act.set_takeoff_altitude, altitude_m)
        t0 = clock.now()
        await self.command(
            "take-off",
            act.takeoff,
            done=lambda s: s.reports("TAKEOFF", t0) or (s.in_air and s.relative_altitude_m > altitude_m - 0.5),
        )
        return t0

    async def hold(self, what: str = "Hold", still_wanted: Callable[[Any], bool] | None = None) -> None:
        t0 = clock.now()
        await self.command(what, self._plugin("action").hold, done=lambda s: s.reports("HOLD", t0),
                           still_wanted=still_wanted)  # fmt: skip

    async def land(self) -> None:
        t0 = clock.now()
        await self.command("land", self._plugin("action").land, done=lambda s: s.reports("LAND", t0))

    async def return_to_launch(self) -> None:
        t0 = clock.now()
        # PX4's Return ends in Land: either mode proves the command was carried out.
        await self.command(
            "return",
            self._plugin("action").return_to_launch,
            done=lambda s: s.reports("RETURN_TO_LAUNCH", t0) or s.reports("LAND", t0),
        )

    async def start_offboard(self, stream: SetpointStream) -> float:
        if not isinstance(stream, OffboardStream):
            raise LinkError("offboard start: the stream is not this link's")
        # PX4 accepts OFFBOARD only with a recent set-point: stream half a second first (a lossy
        # link loses some), and retry a refusal within the bound, since it is transient.
        deadline = clock.now() + 3.0
        while len(stream.send_times) < 10 and clock.now() < deadline:
            await asyncio.sleep(0.05)
        t0 = clock.now()
        await self.command("offboard start", stream.start_call(), done=lambda s: s.reports("OFFBOARD", t0),
                           retry_refusals=True)  # fmt: skip
        return clock.now()

    async def watch_autopilot_clock(self, on_boot_s: Callable[[float], None]) -> None:
        def on_attitude(euler: Any, _user_data: Any = None) -> None:
            with contextlib.suppress(Exception):
                on_boot_s(float(euler.timestamp_us) * 1e-6)

        tel = self._plugin("telemetry")
        handle = await self.call(tel.subscribe_attitude_euler, on_attitude, what="subscribing to the attitude")
        self._subscriptions.append((tel.unsubscribe_attitude_euler, handle))


def _drop_user_data(cb: Callable[[Any], None]) -> Callable[[Any, Any], None]:
    """MAVSDK's callbacks take (data, user_data); ours take the data alone."""

    def wrapped(data: Any, _user_data: Any = None) -> None:
        cb(data)

    return wrapped


class _BatterySource:
    """The two calls the mavlink power backend makes (``set_rate_battery``,
    ``subscribe_battery``), served without the event loop's default executor."""

    def __init__(self, link: MavsdkLink) -> None:
        self._link = link

    async def set_rate_battery(self, rate_hz: float) -> None:
        link = self._link
        await link.call(link.telemetry.set_rate_battery, rate_hz, what="setting the battery telemetry rate")

    async def subscribe_battery(self) -> AsyncIterator[Any]:
        link = self._link
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=100)

        def on_battery(data: Any, _user_data: Any = None) -> None:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                loop.call_soon_threadsafe(_put_newest, queue, data)

        handle = await link.call(link.telemetry.subscribe_battery, on_battery, what="subscribing to the battery")
        try:
            while True:
                yield await queue.get()
        finally:
            with contextlib.suppress(Exception):
                link.telemetry.unsubscribe_battery(handle)


def _put_newest(queue: asyncio.Queue[Any], item: Any) -> None:
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(item)
