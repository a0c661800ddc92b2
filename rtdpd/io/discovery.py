"""Which autopilot on the link the daemon flies: every MAVLink system id heard is kept and named.

``link.system_id: auto`` flies the one autopilot on the link and refuses when it hears more than
one (two vehicles on one radio, a simulator left running beside a real PX4): binding to the first
heartbeat would fly whichever spoke first. A configured id flies that one and names the others.
Pure bookkeeping; :class:`rtdpd.io.link.MavsdkLink` feeds it MAVSDK's systems.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rtdpd import clock
from rtdpd.errors import LinkError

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
