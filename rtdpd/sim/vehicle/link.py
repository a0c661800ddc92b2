"""The test vehicle's MAVLink endpoint (pymavlink over UDP) with switchable link faults."""

from __future__ import annotations

import contextlib
import heapq
import ipaddress
import itertools
import os
import random
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # PX4 and MAVSDK speak MAVLink 2

from pymavlink import mavutil

from rtdpd.errors import VehicleLinkError

mavlink = mavutil.mavlink


def parse_udp_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` on loopback only (the simulator never talks to other machines)."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        raise VehicleLinkError(f"address must be HOST:PORT, got {text!r}")
    try:
        port = int(port_text)
        ip = ipaddress.ip_address(socket.gethostbyname(host or "127.0.0.1"))
    except (ValueError, OSError):
        raise VehicleLinkError(f"address must be HOST:PORT with a numeric port, got {text!r}") from None
    if not 0 < port < 65536:
        raise VehicleLinkError(f"port must be within 1..65535, got {port}")
    if not ip.is_loopback:
        raise VehicleLinkError(f"the test vehicle only talks on loopback (127.0.0.0/8); {host} is not")
    return str(ip), port


@dataclass
class LinkFaults:
    """Faults a test can switch on; all act on both directions unless named otherwise."""

    down_until: float = 0.0  # monotonic time until which nothing passes
    drop_fraction: float = 0.0  # share of packets lost at random
    delay_s: float = 0.0  # extra latency of every packet


class VehicleLink:
    """Sends to a client's UDP endpoint from an ephemeral port and answers whoever replies,
    as PX4 SITL's onboard link does (a MAVSDK client uses ``udpin://HOST:PORT``)."""

    def __init__(self, address: str, system_id: int = 1, component_id: int = 1, seed: int = 0) -> None:
        host, port = parse_udp_address(address)
        try:
            self._conn = mavutil.mavlink_connection(
                f"udpout:{host}:{port}", source_system=system_id, source_component=component_id
            )
        except OSError as exc:
            raise VehicleLinkError(f"cannot open UDP link to {host}:{port}: {exc}") from None
        self.mav = self._conn.mav
        self.faults = LinkFaults()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._outgoing: list[tuple[float, int, bytes]] = []
        self._incoming: list[tuple[float, int, Any]] = []
        self._seq = itertools.count()

    def _blocked(self, now: float) -> bool:
        f = self.faults
        return now < f.down_until or (f.drop_fraction > 0 and self._rng.random() < f.drop_fraction)

    def send(self, msg: Any) -> None:
        """Queue one message (encoded now) subject to the current faults."""
        now = time.monotonic()
        with self._lock:
            if self._blocked(now):
                return
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            heapq.heappush(self._outgoing, (now + self.faults.delay_s, next(self._seq), buf))
        self._flush(now)

    def _flush(self, now: float) -> None:
        while self._outgoing and self._outgoing[0][0] <= now:
            _, _, buf = heapq.heappop(self._outgoing)
            with contextlib.suppress(OSError):  # a client that went away: UDP has nobody to tell
                self._conn.write(buf)

    def receive(self) -> list[Any]:
        """Every message that has arrived (and survived the faults) since the last call."""
        now = time.monotonic()
        with self._lock:
            self._flush(now)
            while True:
                try:
                    msg = self._conn.recv_msg()
                except (OSError, ConnectionError):
                    msg = None
                if msg is None:
                    break
                if msg.get_type() == "BAD_DATA" or self._blocked(now):
                    continue
                heapq.heappush(self._incoming, (now + self.faults.delay_s, next(self._seq), msg))
            out = []
            while self._incoming and self._incoming[0][0] <= now:
                out.append(heapq.heappop(self._incoming)[2])
            return out

    def close(self) -> None:
        self._conn.close()


class OfflineLink:
    """No link at all: a vehicle stepped in simulated time by a program (a replay) encodes
    its messages as usual and sends them nowhere."""

    def __init__(self, system_id: int = 1, component_id: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.faults = LinkFaults()

    def send(self, msg: Any) -> None:
        return None

    def receive(self) -> list[Any]:
        return []

    def close(self) -> None:
        return None
