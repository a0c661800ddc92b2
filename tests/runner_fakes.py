"""A vehicle link the daemon's pieces can run against without a vehicle: snapshots as set by the
test, a Hold that answers (or never does), and a log that records every event. Used by the
tests/test_runner_*.py files; no flight, no MAVSDK."""

from __future__ import annotations

import asyncio
import math
from typing import Any

from rtdpd import clock
from rtdpd.config import Config, LinkConfig
from rtdpd.io.link import VehicleSnapshot
from rtdpd.mission import Sample
from rtdpd.service.daemon import Daemon
from rtdpd.service.state import State


class Heard:
    def check(self) -> None:
        return None


class FakeStream:
    def __init__(self) -> None:
        self.silenced = False
        self.posts: list[tuple[tuple[float, float, float], float]] = []
        self.send_times: list[float] = []
        self.post_times: list[float] = []
        self.repeats = 0
        self.priority = None
        self.last_send_s: float | None = None

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        self.posts.append((velocity_ned, yaw_deg))

    def silence(self) -> None:
        self.silenced = True

    async def wait_first_send(self, timeout_s: float) -> None:
        return None


class FakeLink:
    """Snapshots from the fields the test sets; ``hold_hangs``: Hold is never answered."""

    def __init__(self, cfg: LinkConfig, log: Any) -> None:
        self.cfg = cfg
        self.system = None
        self.system_id = 1
        self.heard = Heard()
        self.sample: Sample | None = None
        self.flight_mode = "HOLD"
        self.in_air = True
        self.armed = True
        self.relative_altitude_m = 10.0
        self.battery_pct: float | None = 80.0
        self.hold_hangs = False
        self.holds: list[str] = []
        self.closed = False

    def check_systems(self) -> None:
        self.heard.check()

    def place(self, north: float = 0.0, east: float = 0.0) -> Sample:
        self.sample = Sample(clock.now(), (north, east, -self.relative_altitude_m), (0.0, 0.0, 0.0))
        return self.sample

    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        now = clock.now() if now_s is None else now_s
        return VehicleSnapshot(
            now, 1.5, self.sample, self.flight_mode, now, armed=self.armed, in_air=self.in_air,
            relative_altitude_m=self.relative_altitude_m, battery_pct=self.battery_pct,
        )  # fmt: skip

    async def next_sample(self, timeout_s: float) -> Sample | None:
        await asyncio.sleep(min(timeout_s, 0.02))
        if self.sample is not None:
            self.place(*self.sample.position_ned_m[:2])
        return self.sample

    async def hold_if_offboard(self, reason: str, **kw: Any) -> str:
        self.holds.append(reason)
        if self.hold_hangs:
            await asyncio.Event().wait()
        return "sent"

    def hold_nowait(self, on_result: Any = None, *, switched_s: float | None = None) -> bool:
        return True

    def open_stream(self, sender: object | None = None) -> FakeStream:
        return FakeStream()

    def status_text(self, text: str, level: str = "info") -> None:
        return None

    def vanished_port(self) -> str | None:
        return None

    async def close(self) -> None:
        self.closed = True


class Events(list[tuple[str, dict[str, Any]]]):
    """Every journal event, in order (truthy even when empty: the daemon takes ``log or quiet``)."""

    def __bool__(self) -> bool:
        return True

    def __call__(self, event: str, **kw: Any) -> None:
        self.append((event, kw))

    def named(self, name: str) -> list[dict[str, Any]]:
        return [kw for event, kw in self if event == name]


def daemon(cfg: Config | None = None) -> tuple[Daemon, FakeLink, Events]:
    """A daemon on a FakeLink, its state machine bound to this thread and ready (no start())."""
    events = Events()
    made: list[FakeLink] = []

    def factory(link_cfg: LinkConfig, log: Any) -> FakeLink:
        made.append(FakeLink(link_cfg, log))
        return made[0]

    d = Daemon(cfg or Config(), log=events, link=factory)  # type: ignore[arg-type]
    d.sm.bind_to_this_thread()
    d.sm.to(State.IDLE, "ready")
    return d, made[0], events


def finite(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)
