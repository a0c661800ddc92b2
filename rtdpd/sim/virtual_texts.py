"""STATUSTEXT to the ground station over the test vehicle's virtual port, as the MAVSDK link sends it.

The MAVSDK link (rtdpd/io/mavsdk/status_texts.py) hands each text to MAVSDK's ServerUtility: a
STATUSTEXT from MAVSDK's companion-computer component, cut to MAVLink's 50 bytes, at most
``StatusTexts.BURST`` at once and then one per second, dropped while telemetry is not alive. Here
the same STATUSTEXT goes into the vehicle's port, whose forwarding (PX4's, MAV_x_FORWARD) passes
it on to the ground station's link, in simulated time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rtdpd import clock
from rtdpd.io.mavsdk.status_texts import StatusTexts
from rtdpd.sim.vehicle.link import mavlink

#: MAVSDK's ids as a companion computer (Configuration COMPANION_COMPUTER): system 1, component 195
COMPANION_IDS = (1, 195)
#: our log levels as MAV_SEVERITY (MAVSDK's StatusTextType)
SEVERITY = {"critical": 2, "error": 3, "warning": 4, "info": 6, "debug": 7}


class VirtualTexts:
    """``post(text, level)``: one STATUSTEXT to ``deliver`` (the vehicle's port), under MAVSDK
    link's rate limit; :attr:`sent` keeps (level, text) of each one sent."""

    def __init__(self, deliver: Callable[[Any], None], alive: Callable[[], bool]) -> None:
        self._deliver = deliver
        self._alive = alive
        self._mav = mavlink.MAVLink(None, srcSystem=COMPANION_IDS[0], srcComponent=COMPANION_IDS[1])
        self._tokens = StatusTexts.BURST
        self._t_s: float | None = None
        self.sent: list[tuple[str, str]] = []
        self.dropped = 0

    def post(self, text: str, level: str = "info") -> bool:
        """Send ``text`` (cut to 50 bytes) now; False if the rate limit or a dead link dropped it."""
        now = clock.now()
        if self._t_s is not None:
            self._tokens = min(StatusTexts.BURST, self._tokens + (now - self._t_s) * StatusTexts.PER_S)
        self._t_s = now
        if self._tokens < 1.0 or not self._alive():
            self.dropped += 1
            return False
        self._tokens -= 1.0
        cut = text.encode("utf-8")[:50]
        msg = self._mav.statustext_encode(SEVERITY.get(level, 6), cut)
        msg.pack(self._mav)  # packed with MAVSDK's ids (the port packs what is not with its client's)
        self._mav.seq = (self._mav.seq + 1) % 256
        self._deliver(msg)
        self.sent.append((level, cut.decode("utf-8", "ignore")))
        return True
