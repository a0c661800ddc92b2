"""The test vehicle's MAVLink endpoints with switchable link faults: UDP (PX4 SITL's offboard and GCS
links), a pseudo-terminal that behaves like a USB/UART link at a given baud rate, a virtual port
(message objects in the same process, no wire) or none at all (offline replays)."""

from __future__ import annotations

import contextlib
import heapq
import ipaddress
import itertools
import os
import random
import socket
import termios
import threading
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # PX4 and MAVSDK speak MAVLink 2

from pymavlink import mavutil

from rtdpd import clock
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
    except (ValueError, OSError) as exc:
        raise VehicleLinkError(f"address must be HOST:PORT with a numeric port, got {text!r}") from exc
    if not 0 < port < 65536:
        raise VehicleLinkError(f"port must be within 1..65535, got {port}")
    if not ip.is_loopback:
        raise VehicleLinkError(f"the test vehicle only talks on loopback (127.0.0.0/8); {host} is not")
    return str(ip), port


@dataclass(frozen=True)
class SerialEndpoint:
    """A serial link served on a pseudo-terminal whose slave is reachable at ``path`` (a symlink the
    caller chooses, like ``/dev/ttyACM0`` or a udev name), throttled to ``baud``."""

    path: str
    baud: int = 921600

    def __post_init__(self) -> None:
        if not self.path or "\x00" in self.path:
            raise VehicleLinkError(f"serial path must be a file name, got {self.path!r}")
        if not 1200 <= self.baud <= 4_000_000:
            raise VehicleLinkError(f"baud rate must be within 1200..4000000, got {self.baud}")


def parse_serial_address(text: str) -> SerialEndpoint:
    """``serial:PATH:BAUD`` (``serial:/tmp/x/ttyACM0:921600``); the baud rate defaults to 921600."""
    if not text.startswith("serial:"):
        raise VehicleLinkError(f"serial address must be serial:PATH[:BAUD], got {text!r}")
    rest = text[len("serial:") :].removeprefix("//")
    path, sep, baud_text = rest.rpartition(":")
    if not sep or not baud_text.isdigit():
        return SerialEndpoint(rest)
    return SerialEndpoint(path, int(baud_text))


@dataclass
class LinkFaults:
    """Faults a test can switch on; all act on both directions unless named otherwise."""

    down_until: float = 0.0  # monotonic time until which nothing passes
    drop_fraction: float = 0.0  # share of packets lost at random
    delay_s: float = 0.0  # extra latency of every packet


class UdpLink:
    """Sends to a client's UDP endpoint from an ephemeral port and answers whoever replies,
    as PX4 SITL's onboard link does (a MAVSDK client uses ``udpin://HOST:PORT``)."""

    def __init__(self, address: str, system_id: int = 1, component_id: int = 1, seed: int = 0) -> None:
        host, port = parse_udp_address(address)
        try:
            self._conn = mavutil.mavlink_connection(
                f"udpout:{host}:{port}", source_system=system_id, source_component=component_id
            )
        except OSError as exc:
            raise VehicleLinkError(f"cannot open UDP link to {host}:{port}: {exc}") from exc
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

    def send(self, msg: Any, *, stream: bool = False) -> None:
        """Queue one message (encoded now) subject to the current faults; ``stream`` marks telemetry
        a full link may shed (UDP is never full here)."""
        now = clock.now()
        with self._lock:
            if self._blocked(now):
                return
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            heapq.heappush(self._outgoing, (now + self.faults.delay_s, next(self._seq), buf))
        self._flush(now)

    def send_raw(self, buf: bytes) -> None:
        """A message another link received, forwarded as it came (its sender's ids and sequence)."""
        now = clock.now()
        with self._lock:
            if self._blocked(now):
                return
            heapq.heappush(self._outgoing, (now + self.faults.delay_s, next(self._seq), bytes(buf)))
        self._flush(now)

    def _flush(self, now: float) -> None:
        while self._outgoing and self._outgoing[0][0] <= now:
            _, _, buf = heapq.heappop(self._outgoing)
            with contextlib.suppress(OSError):  # a client that went away: UDP has nobody to tell
                self._conn.write(buf)

    def receive(self) -> list[Any]:
        """Every message that has arrived (and survived the faults) since the last call."""
        now = clock.now()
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


#: The old name of :class:`UdpLink` (it clashed with :class:`rtdpd.io.vehicle_link.VehicleLink`).
VehicleLink = UdpLink


class SerialLink:
    """A serial port on a pseudo-terminal: the vehicle owns the master, the client opens the slave
    through ``endpoint.path`` (a symlink, as udev gives a flight controller a stable name).

    Bytes leave at most at ``baud / 10`` bytes per second (8N1), so a slow link really limits the
    stream. Like PX4's MAVLink instances on a full UART, telemetry is shed when more than
    :data:`SHED_AFTER_S` of bytes wait, and nothing queues beyond :data:`MAX_QUEUE_S`
    (:attr:`shed` counts what was dropped). :meth:`unplug` makes the port vanish, as a USB cable
    pulled mid-flight. Faults: ``down_until`` and ``drop_fraction`` as for UDP; ``delay_s`` is ignored.
    """

    SHED_AFTER_S = 0.05
    MAX_QUEUE_S = 0.5

    def __init__(self, endpoint: SerialEndpoint, system_id: int = 1, component_id: int = 1, seed: int = 0) -> None:
        self.endpoint = endpoint
        self.path = Path(endpoint.path)
        self.bytes_per_s = endpoint.baud / 10.0
        try:
            if self.path.exists() and not self.path.is_symlink():
                raise VehicleLinkError(
                    f"{self.path} exists and is not a symlink: choose a free name for the serial port"
                )
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            os.symlink(os.ttyname(self._slave), self.path)
        except OSError as exc:
            raise VehicleLinkError(f"cannot open a pseudo-terminal at {self.path}: {exc}") from exc
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.faults = LinkFaults()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._out = bytearray()
        self._credit = 0.0
        self._last_s = clock.now()
        self.shed = 0
        self.sent_bytes = 0
        self.unplugged = False

    def _blocked(self, now: float) -> bool:
        f = self.faults
        return now < f.down_until or (f.drop_fraction > 0 and self._rng.random() < f.drop_fraction)

    def send(self, msg: Any, *, stream: bool = False) -> None:
        """Queue one message unless the link is down, lossy, or (telemetry) full."""
        now = clock.now()
        with self._lock:
            if self.unplugged or self._blocked(now):
                return
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self._queue(buf, stream)
            self._flush(now)

    def send_raw(self, buf: bytes) -> None:
        now = clock.now()
        with self._lock:
            if self.unplugged or self._blocked(now):
                return
            self._queue(bytes(buf), True)
            self._flush(now)

    def _queue(self, buf: bytes, stream: bool) -> None:
        waiting = len(self._out)
        limit = self.SHED_AFTER_S if stream else self.MAX_QUEUE_S
        if waiting + len(buf) > limit * self.bytes_per_s:
            self.shed += 1
            return
        self._out += buf

    def _flush(self, now: float) -> None:
        """Write what the baud rate allows since the last call (a burst of at most 10 ms)."""
        self._credit = min(self._credit + (now - self._last_s) * self.bytes_per_s, 0.01 * self.bytes_per_s + 280)
        self._last_s = now
        n = min(int(self._credit), len(self._out))
        if n <= 0:
            return
        try:
            written = os.write(self._master, self._out[:n])
        except BlockingIOError:
            # Nobody reads the port: a UART's bytes would be gone, so are these (no stale backlog).
            with contextlib.suppress(OSError):
                termios.tcflush(self._slave, termios.TCIFLUSH)
            written = n
        except OSError:
            written = n
        del self._out[:written]
        self._credit -= written
        self.sent_bytes += written

    def receive(self) -> list[Any]:
        """Every message that has arrived (and survived the faults) since the last call."""
        now = clock.now()
        with self._lock:
            if self.unplugged:
                return []
            self._flush(now)
            data = bytearray()
            while True:
                try:
                    chunk = os.read(self._master, 4096)
                except (BlockingIOError, OSError):
                    break
                if not chunk:
                    break
                data += chunk
            if not data:
                return []
            msgs = self._parser.parse_buffer(data) or []
            return [m for m in msgs if m.get_type() != "BAD_DATA" and not self._blocked(now)]

    def unplug(self) -> None:
        """The port vanishes (USB unplugged): the pty is closed and its name removed."""
        with self._lock:
            if self.unplugged:
                return
            self.unplugged = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
            with contextlib.suppress(OSError):
                if self.path.is_symlink():
                    self.path.unlink()

    def close(self) -> None:
        self.unplug()


class OfflineLink:
    """No link at all: a vehicle stepped in simulated time by a program (a replay) encodes
    its messages as usual and sends them nowhere."""

    def __init__(self, system_id: int = 1, component_id: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.faults = LinkFaults()

    def send(self, msg: Any, *, stream: bool = False) -> None:
        return None

    def send_raw(self, buf: bytes) -> None:
        return None

    def receive(self) -> list[Any]:
        return []

    def close(self) -> None:
        return None


#: What a virtual port hands each message the vehicle sends to (instead of a wire).
MessageSink = Callable[[Any], None]


class VirtualPort:
    """A MAVLink port with no wire, for a vehicle stepped in simulated time in the caller's process.

    Vehicle → caller: every message the vehicle sends is packed (its header, sequence and ids set as
    on a wire) and decoded again, so the caller gets the pymavlink object a receiver would parse; it
    goes to :attr:`on_message` when set, else into a queue :meth:`drain` empties. Caller → vehicle:
    :meth:`deliver` a message (encoded with :attr:`client` when it was never packed, so the vehicle
    sees a sender's ids); the vehicle handles it at its next step. :attr:`faults` apply as on the UDP
    port, on :func:`rtdpd.clock.now`: nothing passes either way before ``down_until``, each message is
    lost with ``drop_fraction``, and arrives ``delay_s`` later (at the first step or delivery from then
    on). :meth:`unplug` cuts the port until :meth:`replug`, as a pulled cable.
    """

    def __init__(
        self,
        system_id: int = 1,
        component_id: int = 1,
        seed: int = 0,
        *,
        on_message: MessageSink | None = None,
        client_system: int = 245,
        client_component: int = 190,
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        #: Encodes what the caller delivers (MAVSDK's ids by default: system 245, component 190).
        self.client = mavlink.MAVLink(None, srcSystem=client_system, srcComponent=client_component)
        self._parser = mavlink.MAVLink(None)
        self.on_message = on_message
        self.faults = LinkFaults()
        self.unplugged = False
        self.sent = 0  # messages that reached the caller
        self.delivered = 0  # messages that reached the vehicle
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._outgoing: list[tuple[float, int, Any]] = []
        self._incoming: list[tuple[float, int, Any]] = []
        self._outbox: deque[Any] = deque()
        self._seq = itertools.count()

    def _blocked(self, now: float) -> bool:
        f = self.faults
        return self.unplugged or now < f.down_until or (f.drop_fraction > 0 and self._rng.random() < f.drop_fraction)

    # ---------------------------------------------------------------- the vehicle's side

    def send(self, msg: Any, *, stream: bool = False) -> None:
        """The vehicle sends ``msg`` (subject to the faults); ``stream`` is telemetry (never shed here)."""
        now = clock.now()
        with self._lock:
            if self._blocked(now):
                return
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            heapq.heappush(self._outgoing, (now + self.faults.delay_s, next(self._seq), bytes(buf)))
        self._flush(now)

    def send_raw(self, buf: bytes) -> None:
        """A message another port received, forwarded as it came (its sender's ids and sequence)."""
        now = clock.now()
        with self._lock:
            if self._blocked(now):
                return
            heapq.heappush(self._outgoing, (now + self.faults.delay_s, next(self._seq), bytes(buf)))
        self._flush(now)

    def receive(self) -> list[Any]:
        """What the caller delivered that is due now (the vehicle's loop or step calls this)."""
        now = clock.now()
        self._flush(now)
        with self._lock:
            out = []
            while self._incoming and self._incoming[0][0] <= now:
                out.append(heapq.heappop(self._incoming)[2])
            self.delivered += len(out)
            return out

    def _flush(self, now: float) -> None:
        """Hand the caller what is due: outside the lock, so a sink may deliver in turn."""
        with self._lock:
            due = []
            while self._outgoing and self._outgoing[0][0] <= now:
                due.append(heapq.heappop(self._outgoing)[2])
        for buf in due:
            msg = self._parser.decode(bytearray(buf))
            self.sent += 1
            sink = self.on_message
            if sink is None:
                self._outbox.append(msg)
            else:
                sink(msg)

    # ---------------------------------------------------------------- the caller's side

    def deliver(self, msg: Any) -> None:
        """Give the vehicle ``msg`` (a pymavlink message, e.g. ``port.client.command_long_encode(...)``)."""
        buf = msg.get_msgbuf()
        if not buf:
            buf = msg.pack(self.client)
            self.client.seq = (self.client.seq + 1) % 256
        now = clock.now()
        with self._lock:
            if self._blocked(now):
                return
            parsed = self._parser.decode(bytearray(buf))
            heapq.heappush(self._incoming, (now + self.faults.delay_s, next(self._seq), parsed))

    def drain(self) -> list[Any]:
        """Every message the vehicle sent since the last call that is due (when no sink is set)."""
        self._flush(clock.now())
        out = list(self._outbox)
        self._outbox.clear()
        return out

    def unplug(self) -> None:
        """Nothing passes either way until :meth:`replug`; what was in flight is lost."""
        with self._lock:
            self.unplugged = True
            self._outgoing.clear()
            self._incoming.clear()

    def replug(self) -> None:
        with self._lock:
            self.unplugged = False

    def close(self) -> None:
        self.unplug()
