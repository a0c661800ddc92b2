"""The daemon's link to PX4 through MAVSDK (``mavsdk`` ≥ 4, the native binding): :class:`MavsdkLink`.

The policy (retries, may-we-Hold, the offboard-safety check) is :class:`rtdpd.io.link_policy.LinkPolicy`,
shared with the simulator's virtual link; this class gives it MAVSDK's primitives and adds what
only a wire has:

* **Every call that waits on the vehicle has a timeout** (``link.call_timeout_s``) and runs
  on daemon threads (:mod:`rtdpd.io.calls`), so neither a stuck call nor shutdown can hang.
* **MAVSDK's callbacks feed the shared cache** (:mod:`.telemetry`) from its own threads; the
  loop and the watchdog read consistent snapshots, so a stuck event loop cannot make the watchdog blind.
* **The autopilot flown is chosen, and others named** (:mod:`.discovery`).
* **A serial port that vanishes is named** (:meth:`MavsdkLink.vanished_port`): a USB cable pulled
  mid-flight leaves MAVSDK writing into nothing; the daemon says which device went away.
* **The ground station hears the mission** (:class:`.status_texts.StatusTexts`).
* **One mission, one set-point stream** (:class:`.stream.OffboardStream`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
from collections.abc import Callable
from typing import Any

from rtdpd import clock
from rtdpd.config import LinkConfig, parse_link_url
from rtdpd.errors import CommandFailed, LinkError, LinkTimeout
from rtdpd.io.calls import DaemonThreadPool, bounded
from rtdpd.io.link_policy import LinkPolicy, ParamKind, VehicleAction
from rtdpd.io.mavsdk.battery import BatterySource
from rtdpd.io.mavsdk.discovery import LISTEN_S, Discovery, Heard
from rtdpd.io.mavsdk.open_checks import check_link_open, no_autopilot, open_failed
from rtdpd.io.mavsdk.status_texts import StatusTexts
from rtdpd.io.mavsdk.stream import OffboardStream
from rtdpd.io.mavsdk.telemetry import Subscription, health_failing, subscribe_cache
from rtdpd.io.realtime import SenderSettings
from rtdpd.io.vehicle_cache import VehicleCache
from rtdpd.logtypes import Log


class MavsdkLink(LinkPolicy):
    """Connection, health and the link policy's primitives over MAVSDK; see the module docstring."""

    def __init__(self, cfg: LinkConfig, log: Log | None = None) -> None:
        super().__init__(cfg, log, VehicleCache(cfg.lost_after_s, self._wake_loop))
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake_pending = threading.Event()
        self._pool = DaemonThreadPool(4, "rtdpd-mavsdk")
        self._mavsdk: Any = None
        self.system: Any = None
        self.system_id: int | None = None  # the autopilot's MAVLink system id, once chosen
        self.telemetry: Any = None
        self.action: Any = None
        self.param: Any = None
        self._subscriptions: list[Subscription] = []
        self._unsubscribe_stamped: Callable[[], None] | None = None
        self.texts: StatusTexts | None = None
        url = parse_link_url("link.url", cfg.url)
        self._serial_path = url.path if url.serial else None
        self._handle: Any = None  # MAVSDK's handle of the link.url connection
        self._forwarding: Any = None
        self.discovery = Discovery(cfg.url, cfg.system_id, self.log, self.call)

    @property
    def heard(self) -> Heard:
        """Every system id heard on the link."""
        return self.discovery.heard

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

    # ------------------------------------------------------------------ calls

    async def call(self, fn: Callable[..., Any], *args: Any, what: str, timeout_s: float | None = None) -> Any:
        """A blocking MAVSDK call on the link's threads, bounded by ``link.call_timeout_s``."""
        return await bounded(self._pool, fn, *args, timeout_s=timeout_s or self.cfg.call_timeout_s, what=what)

    # ------------------------------------------------------------------ connection

    async def connect(self) -> None:
        from mavsdk.component_type import ComponentType
        from mavsdk.mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self._loop = asyncio.get_running_loop()
        self._sample_event = asyncio.Event()
        cfg = self.cfg
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        await self._open_connections()
        system = await self._autopilot(cfg.connect_timeout_s)
        if system is None:  # a serial link is listened to once more (1.5 s) to say why
            raise LinkError(await asyncio.to_thread(no_autopilot, cfg.url, cfg.connect_timeout_s, self.heard.named()))
        self.system = system
        self.texts = StatusTexts(system, lambda: self.cache.snapshot().alive)
        self.telemetry = Telemetry(system)
        self.action = Action(system)
        self.param = Param(system)
        subs, self._unsubscribe_stamped = await subscribe_cache(self.call, system, self.telemetry, self.cache, self.log)
        self._subscriptions.extend(subs)

    async def _open_connections(self) -> None:
        """``link.url`` (and ``link.forward_url``), each checked first so a failure names the fix.

        With link.forward_url both connections forward (MAVSDK passes what one receives to the
        other), so QGroundControl or a log recorder shares the autopilot link through us."""
        from mavsdk.enums import ForwardingOption
        from mavsdk.exceptions import MavsdkError

        cfg = self.cfg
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

    async def _autopilot(self, timeout_s: float) -> Any:
        """MAVSDK's System of the autopilot to fly, and its id (:meth:`Discovery.autopilot`); None on timeout."""
        system = await self.discovery.autopilot(self._mavsdk, timeout_s)
        if system is not None:
            self.system_id = self.discovery.chosen
        return system

    async def check_autopilots(self, listen_s: float = 0.0) -> None:
        """Listen until ``listen_s`` after the first autopilot was heard, naming every new id;
        with ``link.system_id: auto`` raise :class:`LinkError` once a second autopilot answers."""
        await self.discovery.check(self._mavsdk, listen_s)

    def check_systems(self) -> None:
        """Raise :class:`LinkError` if ``link.system_id: auto`` heard a second autopilot since start."""
        self.heard.check()

    async def settle_discovery(self) -> None:
        """Before the daemon is ready: heard the link long enough for any other autopilot's heartbeat."""
        await self.check_autopilots(LISTEN_S)

    async def watch_systems(self) -> None:
        """While the daemon runs: name every system id that appears later (see :meth:`Discovery.watch`)."""
        await self.discovery.watch(self._mavsdk)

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
                failing = health_failing(h)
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


    # ------------------------------------------------------------------ more of MAVSDK

    def battery_source(self) -> BatterySource:
        """BATTERY_STATUS for the ``mavlink`` power backend, on this link's bounded threads."""
        return BatterySource(self)

    async def watch_autopilot_clock(self, on_boot_s: Callable[[float], None]) -> None:
        def on_attitude(euler: Any, _user_data: Any = None) -> None:
            with contextlib.suppress(Exception):
                on_boot_s(float(euler.timestamp_us) * 1e-6)

        tel = self._plugin("telemetry")
        handle = await self.call(tel.subscribe_attitude_euler, on_attitude, what="subscribing to the attitude")
        self._subscriptions.append((tel.unsubscribe_attitude_euler, handle))
