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
import os
import socket
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from typing import Any

from rtdpd import clock
from rtdpd.config import LinkConfig, parse_link_url
from rtdpd.errors import CommandFailed, ConfigError, DaemonConflict, LinkError, LinkTimeout
from rtdpd.io import stamps
from rtdpd.io.calls import DaemonThreadPool, bounded
from rtdpd.io.discovery import LISTEN_S, WATCH_S, Heard
from rtdpd.io.link_open import check_link_open, no_autopilot, open_failed, port_in_use
from rtdpd.io.link_policy import OBL_ACTIONS, LinkPolicy, ParamKind, VehicleAction
from rtdpd.io.realtime import Priority, SenderClock, SenderSettings, raise_this_thread
from rtdpd.io.vehicle_cache import ATTITUDE_FRESH_S, WIND_FRESH_S, VehicleCache, VehicleSnapshot
from rtdpd.logtypes import Log
from rtdpd.mission import Sample

__all__ = [
    "ATTITUDE_FRESH_S",
    "OBL_ACTIONS",
    "WIND_FRESH_S",
    "LinkPolicy",
    "MavsdkLink",
    "OffboardStream",
    "StatusTexts",
    "VehicleAction",
    "VehicleCache",
    "VehicleSnapshot",
    "check_link_free",
]

def _quiet(event: str, **kw: Any) -> None:
    return None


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

    @property
    def sent(self) -> int:
        return len(self.send_times)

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


class MavsdkLink(LinkPolicy):
    """Connection, health and the link policy's primitives over MAVSDK; see the module docstring."""

    def __init__(self, cfg: LinkConfig, log: Log | None = None) -> None:
        super().__init__(cfg, log, VehicleCache(cfg.lost_after_s, self._wake_loop))
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sample_event: asyncio.Event | None = None
        self._wake_pending = threading.Event()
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

    # ------------------------------------------------------------------ primitives (LinkPolicy)

    def _plugin(self, name: str) -> Any:
        plugin = getattr(self, name)
        if plugin is None:
            raise LinkError("not connected to the autopilot")
        return plugin

    def _action_call(self, action: VehicleAction) -> tuple[Callable[..., Any], tuple[Any, ...]]:
        """The blocking MAVSDK call (and its arguments) that carries ``action``."""
        if action.name == "offboard_start":
            if not isinstance(action.stream, OffboardStream):
                raise LinkError("offboard start: the stream is not this link's")
            return action.stream.start_call(), ()
        act = self._plugin("action")
        if action.name == "set_takeoff_altitude":
            return act.set_takeoff_altitude, (action.value,)
        return getattr(act, action.name), ()

    async def send_action(self, action: VehicleAction, *, what: str, timeout_s: float) -> None:
        fn, args = self._action_call(action)
        try:
            await self.call(fn, *args, what=what, timeout_s=timeout_s)
        except LinkTimeout:
            raise
        except Exception as exc:  # MAVSDK's ActionError / OffboardError carry a result name
            raise CommandFailed(what, getattr(getattr(exc, "result", None), "name", type(exc).__name__)) from exc

    def send_action_nowait(self, action: VehicleAction, on_result: Callable[[str], None] | None) -> bool:
        if self.action is None or action.name in ("offboard_start", "set_takeoff_altitude"):
            return False

        def done(result: Any, _user_data: Any = None) -> None:
            if on_result is not None:
                on_result(getattr(result, "name", str(result)))

        getattr(self.action, f"{action.name}_async")(done)
        return True

    async def read_param(self, name: str, kind: ParamKind, *, timeout_s: float) -> float | int:
        param = self._plugin("param")
        getter = param.get_param_float if kind == "float" else param.get_param_int
        what = f"reading PX4 parameter {name}"
        try:
            value = await self.call(getter, name, what=what, timeout_s=timeout_s)
        except LinkError:
            raise
        except Exception as exc:  # MAVSDK's ParamError
            raise CommandFailed(what, getattr(getattr(exc, "result", None), "name", str(exc))) from exc
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CommandFailed(what, f"not a number: {value!r}")
        return value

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
