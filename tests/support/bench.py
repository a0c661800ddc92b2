"""The bench: a test vehicle, the daemon and its commands in this process — in real time through
the real MAVSDK over loopback, or in simulated time through the virtual link.

Which one is decided by the loop the bench is entered on: on rtdpd.sim.virtual_time's loop
(``run_virtual``) it is virtual (the vehicle on its virtual port, stepped by the loop; the
daemon's link a :class:`rtdpd.sim.virtual_link.VirtualLink`, its executors inline; requests
carried out in the loop by ``handle_request``), on any other loop it is the real thing (UDP,
MAVSDK, the control socket). The surface is the same, so a scenario flies either way.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import math
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import pytest

from rtdpd.config import Config, config_from_dict
from rtdpd.service import control
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon
from rtdpd.service.process import configure_process
from rtdpd.service.state import State
from rtdpd.sim.vehicle import Mode, TestVehicle
from rtdpd.sim.virtual_link import VirtualLink
from rtdpd.sim.virtual_time import InlineExecutor, VirtualTimeLoop, in_real_thread, run_virtual
from rtdpd.sim.virtual_vehicle import VirtualVehicle
from support.capture import EventLog
from support.ports import free_udp_port
from support.waiting import until

TAKEOFF_M = 5.0


def simulated_time(test: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """An ``async def`` test run on a virtual-time loop (``run_virtual``), marked ``virtual``: a
    Bench inside it is virtual. Its fixtures are the test's own (the signature is kept)."""

    @functools.wraps(test)
    def run(*args: Any, **kwargs: Any) -> None:
        run_virtual(test(*args, **kwargs), start_s=1000.0)

    return pytest.mark.virtual(run)  # type: ignore[no-any-return]


def in_virtual_time() -> bool:
    """The running loop is a simulated-time loop."""
    try:
        return isinstance(asyncio.get_running_loop(), VirtualTimeLoop)
    except RuntimeError:
        return False


def bench_config(tmp: Path, port: int, overrides: dict[str, dict[str, Any]] | None = None) -> Config:
    data: dict[str, dict[str, Any]] = {
        "link": {"url": f"udpin://127.0.0.1:{port}", "health_timeout_s": 20.0, "connect_timeout_s": 10.0},
        "service": {
            "socket_path": str(tmp / "rtdpd.sock"),
            "log_dir": str(tmp / "flights"),
            "takeoff_altitude_m": TAKEOFF_M,
            # The bench's vehicle shares this process: on a loaded 2-core machine the whole process
            # stops for ~1 s at times, which the 0.5 s default rightly calls a stall. The watchdog's
            # own tests set their bound; the rest test what they name, not the machine's load.
            "watchdog_s": 2.0,
        },
        "payload": {"attached": True},  # the paper's weightless cube with its drag, as the rows were measured
    }
    for section, values in (overrides or {}).items():
        data.setdefault(section, {}).update(values)
    return config_from_dict(data)


def _px4_for_the_bench(vehicle: TestVehicle) -> TestVehicle:
    vehicle.params["COM_OBL_RC_ACT"].value = 4  # Land: the daemon refuses PX4's default (hover)
    vehicle.params["MPC_TKO_SPEED"].value = 3.0  # shorter tests; PX4 allows it
    return vehicle


def new_vehicle(cfg: Config, port: int, **kw: Any) -> TestVehicle:
    """The test vehicle on UDP ``port`` (started by the caller)."""
    kw.setdefault("record_track", True)  # arrival figures come from the vehicle's own track
    return _px4_for_the_bench(TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.5, report_current=True, **kw))


def new_virtual_vehicle(cfg: Config, **kw: Any) -> TestVehicle:
    """The same vehicle on its virtual port (stepped by a :class:`VirtualVehicle`)."""
    kw.setdefault("record_track", True)
    return _px4_for_the_bench(TestVehicle.virtual(cfg, warmup_s=0.5, report_current=True, **kw))


class Bench:
    """A test vehicle, the daemon and its commands in this process; see the module docstring."""

    def __init__(
        self,
        tmp: Path,
        *,
        overrides: dict[str, dict[str, Any]] | None = None,
        plan_fn: Any = None,
        vehicle_setup: Callable[[TestVehicle], None] | None = None,
        echo: bool = True,
        vehicle_kw: dict[str, Any] | None = None,
        virtual: bool | None = None,
    ) -> None:
        self.tmp = tmp
        self.virtual = in_virtual_time() if virtual is None else virtual
        self.port = free_udp_port()
        self.cfg = bench_config(tmp, self.port, overrides)
        self.log = EventLog(echo)
        kw = vehicle_kw or {}  # e.g. serial=, gcs_address=
        self.sim: VirtualVehicle | None = None
        if self.virtual:
            self.vehicle = new_virtual_vehicle(self.cfg, **kw)
            self.sim = VirtualVehicle(self.vehicle)
        else:
            self.vehicle = new_vehicle(self.cfg, self.port, **kw)
        self.use_config(self.cfg, plan_fn=plan_fn)
        if vehicle_setup is not None:
            vehicle_setup(self.vehicle)

    def use_config(self, cfg: Config, *, plan_fn: Any = None) -> None:
        """A daemon with ``cfg`` instead (before entering): the vehicle keeps the bench's config."""
        self.cfg = cfg
        if self.sim is not None:
            link = VirtualLink.factory(self.sim)
            # No watchdog thread: it reads the clock to catch a stuck loop, but in simulated time the
            # loop's clock jumps while the thread sleeps (a loop that runs every callback in order is
            # never late; the watchdog's row flies in real time).
            self.daemon = Daemon(
                cfg, log=self.log, plan_fn=plan_fn, link=link, pool=InlineExecutor.factory, watchdog=False
            )
        else:
            self.daemon = Daemon(cfg, log=self.log, plan_fn=plan_fn)
        self.server = ControlServer(self.daemon, cfg.service.socket_path, log=self.log)

    async def __aenter__(self) -> Bench:
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(self.log.loop_handler)
        try:
            if self.sim is not None:
                self.sim.start()
                await self.server.start()
                await self.daemon.start()
            else:
                configure_process(loop)
                self.vehicle.start()
                await self.server.start()
                await self.daemon.start()
        except BaseException:
            await self.__aexit__(None, None, None)
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            await self.daemon.close()
        with contextlib.suppress(Exception):
            await self.server.close()
        if self.sim is not None:
            await self.sim.stop()
        else:
            self.vehicle.stop()

    @property
    def socket(self) -> str:
        return self.cfg.service.socket_path

    async def cli(self, *args: str) -> int:
        """``rtdpd COMMAND --socket S ARGS...`` on a thread, as a pilot's terminal would run it
        (in simulated time the loop follows the wall clock meanwhile: rtdpd.sim.virtual_time.in_real_thread)."""
        from rtdpd.cli import main

        return await in_real_thread(main, [*args[:1], "--socket", self.socket, *args[1:]])

    async def request(self, payload: dict[str, Any]) -> dict[str, Any]:
        """One request as the control socket carries it out (in the loop when virtual)."""
        if self.virtual:
            return await control.handle_request(self.daemon, json.dumps(payload).encode() + b"\n", log=self.log)
        return await asyncio.to_thread(control.request, self.socket, payload)

    async def start(self, goal: tuple[float, float], lam: float = 0.5, *, takeoff: bool = True, **kw: Any) -> None:
        reply = await self.request(
            {"cmd": "mission.start", "lambda": lam, "goal": list(goal), "takeoff": takeoff, **kw}
        )
        assert reply.get("ok"), reply
        await until(lambda: self.daemon.state is State.TRANSPORT or not self.daemon.sm.active, 60.0, "the transport")
        assert self.daemon.state is State.TRANSPORT, self.daemon.reason

    def north(self) -> float:
        return self.vehicle.position_ned[0]

    def speed(self) -> float:
        v = self.vehicle.velocity_ned
        return math.hypot(v[0], v[1])

    async def settle(self) -> None:
        await until(lambda: self.speed() < 0.3, 30.0, "the vehicle to come to rest")

    async def telemetry_true(self) -> None:
        """After a telemetry fault is switched off: wait until the daemon sees the true position."""

        def agrees() -> bool:
            s = self.daemon.link.sample
            return s is not None and math.dist(s.position_ned_m, self.vehicle.position_ned) < 0.5

        await until(agrees, 5.0, "telemetry to agree with the vehicle again")

    def setpoints_after(self, wall_s: float) -> list[Any]:
        return self.vehicle.setpoints_since(wall_s)

    def modes_after(self, wall_s: float) -> list[Mode]:
        return [c.mode for c in self.vehicle.mode_log if c.wall_s > wall_s]

    def sim_time_of_mode(self, mode: Mode, after_wall_s: float) -> float | None:
        return next((c.sim_s for c in self.vehicle.mode_log if c.mode is mode and c.wall_s > after_wall_s), None)
