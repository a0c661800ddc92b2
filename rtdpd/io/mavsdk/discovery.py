"""Which autopilot on the link the daemon flies: every MAVLink system id heard is kept and named.

``link.system_id: auto`` flies the one autopilot on the link and refuses when it hears more than
one (two vehicles on one radio, a simulator left running beside a real PX4): binding to the first
heartbeat would fly whichever spoke first. A configured id flies that one and names the others.
:class:`Heard` is pure bookkeeping; :class:`Discovery` feeds it MAVSDK's systems for
:class:`rtdpd.io.mavsdk.link.MavsdkLink`.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from rtdpd import clock
from rtdpd.errors import LinkError
from rtdpd.logtypes import Log

#: The link's bounded call (``MavsdkLink.call``): ``call(fn, *args, what=...)``.
Call = Callable[..., Awaitable[Any]]

#: How long after the first autopilot is heard the link is listened to for others before the
#: daemon is ready: every autopilot sends HEARTBEAT at 1 Hz, so any 1 s holds one, plus latency.
#: One lost on a lossy radio is caught by the watch (WATCH_S) and refuses the next mission start.
LISTEN_S = 1.2
#: Once ready, the link's systems are looked at this often: a system that appears later is named too.
WATCH_S = 2.0


@dataclass
class Heard:
    """The systems heard on one link: id -> whether it is an autopilot, and when each was first heard."""

    url: str
    wanted: int | None = None  # link.system_id (None: auto)
    systems: dict[int, bool] = field(default_factory=dict)
    first_s: dict[int, float] = field(default_factory=dict)

    def add(self, system_id: int, autopilot: bool, now: float | None = None) -> bool:
        """Record one system; True if it is news (a new id, or an id now known to be an autopilot)."""
        before = self.systems.get(system_id)
        self.systems[system_id] = bool(before) or autopilot
        self.first_s.setdefault(system_id, clock.now() if now is None else now)
        return before is None or (autopilot and not before)

    @property
    def autopilots(self) -> list[int]:
        return sorted(sid for sid, ap in self.systems.items() if ap)

    def named(self) -> str:
        """``1 (autopilot), 255`` — every id heard."""
        return ", ".join(f"{sid}{' (autopilot)' if ap else ''}" for sid, ap in sorted(self.systems.items())) or "none"

    def choice(self) -> int | None:
        """The autopilot to fly, if it is known yet (see :meth:`check` for the refusal)."""
        if self.wanted is not None:
            return self.wanted if self.systems.get(self.wanted) else None
        aps = self.autopilots
        return aps[0] if len(aps) == 1 else None

    def check(self) -> None:
        """Raise :class:`LinkError` when ``auto`` hears more than one autopilot: which to fly is the user's choice."""
        aps = self.autopilots
        if self.wanted is None and len(aps) > 1:
            ids = ", ".join(str(a) for a in aps)
            raise LinkError(
                f"{len(aps)} autopilots answer on {self.url}: system ids {ids} (link.system_id: auto flies only "
                f"a single one); set link.system_id to the one to fly (systems heard: {self.named()})"
            )

    def listened_s(self, now: float | None = None) -> float:
        """Seconds since the first autopilot was heard (0 before)."""
        times = [self.first_s[s] for s in self.autopilots]
        return (clock.now() if now is None else now) - min(times) if times else 0.0


class Discovery:
    """MAVSDK's systems on one link, listened to on the link's bounded threads (MAVSDK's calls
    are C calls that may block); every id not heard before is named in the journal."""

    def __init__(self, url: str, wanted: int | None, log: Log, call: Call) -> None:
        self.heard = Heard(url, wanted)  # every system id heard on the link
        self.chosen: int | None = None  # the autopilot flown, once chosen
        self._log = log
        self._call = call
        self._systems_seen = 0  # MAVSDK's system count at the last look

    async def listen(self, mavsdk: Any) -> list[Any]:
        """MAVSDK's systems now."""

        def systems_now() -> list[tuple[Any, int, bool]]:
            return [(s, s.get_system_id(), s.has_autopilot()) for s in mavsdk.get_systems()]

        found: list[tuple[Any, int, bool]] = await self._call(systems_now, what="listing the systems on the link")
        self._systems_seen = len(found)
        heard = self.heard
        for _, sid, autopilot in found:
            if heard.add(sid, autopilot):
                chosen = self.chosen if self.chosen is not None else heard.wanted
                other = autopilot and chosen is not None and sid != chosen  # an autopilot we do not fly
                level = "warning" if other else "info"
                self._log("link.system_heard", level=level, system_id=sid, autopilot=autopilot,
                          systems=heard.named(), link_system_id=heard.wanted or "auto")  # fmt: skip
        return [s for s, _, _ in found]

    async def autopilot(self, mavsdk: Any, timeout_s: float) -> Any:
        """The autopilot to fly (``link.system_id``, or with ``auto`` the only one heard); None on
        timeout. With ``auto`` a second autopilot heard refuses (LinkError listing them), now or
        while the daemon gets ready (:meth:`check`)."""
        deadline = clock.now() + timeout_s
        heard = self.heard
        while clock.now() < deadline:
            systems = await self.listen(mavsdk)
            heard.check()
            sid = heard.choice()
            if sid is not None:
                chosen = next(s for s in systems if s.get_system_id() == sid)
                self.chosen = sid
                self._log("link.autopilot", system_id=sid, link_system_id=heard.wanted or "auto", systems=heard.named())
                return chosen
            await asyncio.sleep(0.1)
        if heard.wanted is None:
            return None
        raise LinkError(
            f"no autopilot with system id {heard.wanted} (link.system_id) answered on {heard.url} within "
            f"{timeout_s:g} s; system ids seen: {heard.named()}"
        )

    async def check(self, mavsdk: Any, listen_s: float = 0.0) -> None:
        """Listen until ``listen_s`` after the first autopilot was heard, naming every new id;
        with ``link.system_id: auto`` raise :class:`LinkError` once a second autopilot answers."""
        while True:
            await self.listen(mavsdk)
            self.heard.check()
            if self.heard.listened_s() >= listen_s:
                return
            await asyncio.sleep(0.1)

    async def watch(self, mavsdk: Any) -> None:
        """While the daemon runs: name every system id that appears later (a warning; nothing
        changes in flight, the autopilot flown stays the one chosen at start)."""
        while True:
            await asyncio.sleep(WATCH_S)
            with contextlib.suppress(Exception):
                count = await self._call(mavsdk.system_count, what="counting the systems on the link")
                if count != self._systems_seen:  # a new one (or one known as an autopilot only now: rare)
                    await self.listen(mavsdk)
