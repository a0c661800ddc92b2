"""The autopilot link checked before MAVSDK gets it: one line naming the device and the fix.

MAVSDK answers every serial or UDP open failure with ``Connection failed: CONNECTION_ERROR``
(and its own log line); a pilot who typed ``ttyACM1`` for ``ttyACM0`` needs to hear which
devices do exist. :func:`check_link_open` looks at the device or port first — ``stat``, the
permission bits, an ``O_NONBLOCK|O_NOCTTY`` open and ``tcgetattr``, the other processes that
hold the device (``/proc/*/fd``), a test bind for ``udpin``/``tcpin`` — and raises
:class:`~rtdpd.errors.LinkError` (:class:`~rtdpd.errors.DaemonConflict` for a port another
program owns) with what to do. :func:`open_failed` turns MAVSDK's own refusal into the same
kind of message, and :func:`no_autopilot` says what a silent link most likely means.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import grp
import os
import select
import socket
import stat
import termios
import time

from rtdpd.config import LinkUrl, parse_link_url
from rtdpd.errors import ConfigError, DaemonConflict, LinkError

#: Where Linux puts the serial ports a flight controller or companion UART appears as.
SERIAL_GLOBS = (
    "/dev/ttyACM*",  # USB CDC: Pixhawk, Cube
    "/dev/ttyUSB*",  # USB-serial adapters (FTDI, CP210x, CH340)
    "/dev/ttyAMA*",  # Raspberry Pi PL011
    "/dev/ttyTHS*",  # Jetson high-speed UARTs
    "/dev/serial0",  # Raspberry Pi's primary UART alias
    "/dev/serial1",
    "/dev/serial/by-id/*",  # udev's stable names
)
#: Programs that open serial ports by themselves, and what to do about each.
_HOLDER_HINTS = {
    "ModemManager": "sudo systemctl disable --now ModemManager (it probes every new ttyACM)",
    "agetty": "the serial console runs on this UART: turn the login shell off (Raspberry Pi: raspi-config, "
    "Interface Options, Serial Port: login shell no, hardware yes)",
    "getty": "the serial console runs on this UART: disable its getty",
    "mavproxy.py": "stop MAVProxy or let it share the link (link.forward_url)",
    "QGroundControl": "close QGroundControl or point it at link.forward_url",
}
#: At most this many /proc/<pid> directories are looked at (a bound on a computer with many processes).
_MAX_PROCS = 4096


def _where(raw: str, key: str) -> str:
    return f"{raw} ({key})"


def serial_devices() -> list[str]:
    """The serial ports present, by-id names last (``/dev/ttyS*``: x86 always has 4-32, so left out)."""
    found: list[str] = []
    for pattern in SERIAL_GLOBS:
        found.extend(p for p in sorted(glob.glob(pattern)) if os.path.exists(p) and p not in found)
    return found


def _comm(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/comm", encoding="utf-8", errors="replace") as f:
            return f.read().strip() or "?"
    except OSError:
        return "?"


def holders(targets: set[str], *, skip_pty_servers: bool = False) -> list[tuple[int, str]]:
    """Other processes with one of ``targets`` (``/dev/ttyACM0``, ``socket:[123]``) open, as (pid, name).

    ``skip_pty_servers``: leave out processes that also hold ``/dev/ptmx``, a pseudo-terminal's
    server (the test vehicle holds its port's slave as well). Only the processes this user may
    look at (under systemd's ProtectProc=invisible, its own)."""
    me = os.getpid()
    found: list[tuple[int, str]] = []
    try:
        pids = [int(d) for d in os.listdir("/proc") if d.isdigit()][:_MAX_PROCS]
    except OSError:
        return found
    for pid in pids:
        if pid == me:
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        links: set[str] = set()
        for fd in fds:
            with contextlib.suppress(OSError):
                links.add(os.readlink(f"/proc/{pid}/fd/{fd}"))
        if links & targets and not (skip_pty_servers and links & {"/dev/ptmx", "/dev/pts/ptmx"}):
            found.append((pid, _comm(pid)))
    return found


def _named(procs: list[tuple[int, str]]) -> str:
    return ", ".join(f"pid {pid} ({name})" for pid, name in procs)


def _hint(procs: list[tuple[int, str]]) -> str:
    for _, name in procs:
        for prog, hint in _HOLDER_HINTS.items():
            if name.startswith(prog[:15]):  # /proc/<pid>/comm is cut at 15 characters
                return hint
    return "stop it first"


# --------------------------------------------------------------------------- serial


def _missing(path: str, where: str) -> LinkError:
    present = [p for p in serial_devices() if os.path.realpath(p) != os.path.realpath(path)]
    if os.path.islink(path):
        what = f"{path} points to {os.path.realpath(path)}, which does not exist (unplugged?)"
    else:
        what = f"{path} does not exist"
    if present:
        return LinkError(f"{where}: {what}; serial devices here: {', '.join(present)}; put the right one in link.url")
    return LinkError(
        f"{where}: {what} and no serial device is present: plug in the flight controller's USB cable "
        "(it appears as /dev/ttyACM0) or enable the UART (Raspberry Pi: /dev/serial0, Jetson: /dev/ttyTHS1)"
    )


def _no_permission(path: str, where: str) -> LinkError:
    try:
        st = os.stat(path)
        group = grp.getgrgid(st.st_gid).gr_name
        mode = stat.filemode(st.st_mode)
    except (OSError, KeyError):
        group, mode = "dialout", "?"
    return LinkError(
        f"{where}: no permission to open {path} ({mode}, group {group}): add the user to that group "
        f"(sudo usermod -aG {group} $USER, then log out and in again; the rtdpd unit has SupplementaryGroups=dialout)"
    )


def _open_error(path: str, where: str, exc: OSError) -> LinkError:
    if exc.errno == errno.ENOENT:
        return _missing(path, where)
    if exc.errno in (errno.EACCES, errno.EPERM):
        return _no_permission(path, where)
    if exc.errno == errno.EBUSY:
        return LinkError(f"{where}: {path} is busy: another program holds it exclusively; stop it first")
    if exc.errno in (errno.ENXIO, errno.ENODEV, errno.EIO):
        return LinkError(
            f"{where}: {path} exists but no hardware answers ({exc.strerror}): the adapter was unplugged "
            "or the UART is disabled"
        )
    return LinkError(f"{where}: cannot open {path}: {exc.strerror or exc}")


def check_serial(url: LinkUrl, raw: str, key: str = "link.url") -> None:
    """Raise :class:`LinkError` unless ``url.path`` is a serial port this process can open and no
    other process holds (but a pseudo-terminal's own server)."""
    path, where = url.path, _where(raw, key)
    if not os.path.exists(path):
        raise _missing(path, where)
    if not stat.S_ISCHR(os.stat(path).st_mode):
        kind = "a directory" if os.path.isdir(path) else "a file"
        raise LinkError(f"{where}: {path} is {kind}, not a serial device; serial devices here: "
                        f"{', '.join(serial_devices()) or 'none'}")  # fmt: skip
    if not os.access(path, os.R_OK | os.W_OK):
        raise _no_permission(path, where)
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise _open_error(path, where, exc) from exc
    try:
        termios.tcgetattr(fd)
        real = os.path.realpath(path)
        procs = holders({real, path}, skip_pty_servers=real.startswith("/dev/pts/"))
        if procs:
            raise LinkError(
                f"{where}: {path} is in use by {_named(procs)}: two programs on one serial port each get part of "
                f"the bytes; {_hint(procs)}"
            )
        try:  # a holder /proc does not show (another user's, under ProtectProc) may still lock it
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise LinkError(
                f"{where}: {path} is locked by another program (MAVProxy, QGroundControl, another rtdpd?); "
                "stop it first"
            ) from exc
    except termios.error as exc:
        raise LinkError(f"{where}: {path} is a device but not a serial port") from exc
    finally:
        os.close(fd)  # the lock goes with it: MAVSDK opens the port next


# --------------------------------------------------------------------------- UDP and TCP


def _socket_inodes(port: int, proto: str) -> set[str]:
    """``socket:[inode]`` of every socket bound to local ``port`` (from /proc/net/udp, udp6, tcp, tcp6)."""
    found: set[str] = set()
    for table in (f"/proc/net/{proto}", f"/proc/net/{proto}6"):
        try:
            with open(table, encoding="ascii", errors="replace") as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) > 9 and cols[1].rpartition(":")[2] == f"{port:04X}":
                found.add(f"socket:[{cols[9]}]")
    return found


def port_in_use(raw: str, key: str, port: int, proto: str = "udp") -> str:
    """``udpin://0.0.0.0:14540 (link.url): port 14540 already in use by pid 812 (QGroundControl); ...``"""
    inodes = _socket_inodes(port, proto)
    procs = holders(inodes) if inodes else []
    who = _named(procs) if procs else "another program (QGroundControl? another rtdpd serve? MAVProxy?)"
    return (
        f"{_where(raw, key)}: {proto.upper()} port {port} already in use by {who}; stop it (QGroundControl "
        "can share the link through link.forward_url) or choose another port"
    )


def check_bind(url: LinkUrl, raw: str, key: str = "link.url") -> None:
    """A test bind of ``udpin``/``tcpin``: a port another program owns (DaemonConflict), an
    address this computer does not have, a privileged port."""
    kind = socket.SOCK_DGRAM if url.scheme == "udpin" else socket.SOCK_STREAM
    proto = "udp" if url.scheme == "udpin" else "tcp"
    host = url.host or "0.0.0.0"
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, kind) as s:
        try:
            s.bind((host, url.port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise DaemonConflict(port_in_use(raw, key, url.port, proto)) from exc
            if exc.errno == errno.EADDRNOTAVAIL:
                raise LinkError(f"{_where(raw, key)}: {host} is not an address of this computer; listen on "
                                "0.0.0.0 or one of its own addresses") from exc  # fmt: skip
            if exc.errno == errno.EACCES:
                raise LinkError(f"{_where(raw, key)}: port {url.port} is privileged (below 1024); use a port "
                                "above 1023, e.g. 14540") from exc  # fmt: skip
            raise LinkError(f"{_where(raw, key)}: cannot listen on {host}:{url.port}: {exc.strerror or exc}") from exc


# --------------------------------------------------------------------------- entry points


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


def check_link_open(raw: str, key: str = "link.url") -> None:
    """Raise :class:`LinkError` (or :class:`DaemonConflict`) if ``raw`` cannot be opened; checks
    nothing for URLs that only send (udpout, tcpout: MAVSDK's own answer is mapped by :func:`open_failed`)."""
    try:
        url = parse_link_url(key, raw)
    except ConfigError:
        return  # the configuration check names it; MAVSDK's refusal is mapped in open_failed
    if url.serial:
        check_serial(url, raw, key)
    elif url.scheme in ("udpin", "tcpin"):
        check_bind(url, raw, key)


def open_failed(raw: str, key: str, exc: BaseException) -> LinkError:
    """MAVSDK refused ``raw``: the reason found by looking again, or MAVSDK's own words with the next step."""
    try:
        check_link_open(raw, key)
    except LinkError as found:
        return found
    except DaemonConflict as found:
        return LinkError(str(found))
    try:
        url = parse_link_url(key, raw)
    except ConfigError as bad:
        return LinkError(f"{_where(raw, key)}: MAVSDK cannot use it ({exc}): {bad.problem}")
    if url.serial:
        fix = f"the device may not take {url.baud} baud; try 57600 or 921600 (PX4's SER_TEL2_BAUD)"
    elif url.scheme == "tcpout":
        fix = f"nothing accepts TCP on {url.host}:{url.port}: is the simulator running?"
    else:
        fix = f"check that {url.host} is reachable from here"
    return LinkError(f"{_where(raw, key)}: MAVSDK cannot open it ({exc}); {fix}")


#: How long a silent serial link is listened to, to tell a wrong baud from no signal.
SNIFF_S = 1.5
_SNIFF_MAX_BYTES = 65536


def sniff_serial(path: str, baud: int, seconds: float = SNIFF_S) -> tuple[int, int]:
    """(bytes received, MAVLink messages decoded) on ``path`` at ``baud`` within ``seconds``;
    (-1, 0) when it cannot be opened. Bounded in time and in bytes."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError:
        return -1, 0
    got = bytearray()
    try:
        with contextlib.suppress(termios.error, AttributeError):
            attrs = termios.tcgetattr(fd)
            attrs[0] = attrs[1] = attrs[3] = 0  # raw: no line discipline between the bytes and us
            attrs[2] = (attrs[2] & ~termios.CSIZE) | termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[4] = attrs[5] = getattr(termios, f"B{baud}")
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0 and len(got) < _SNIFF_MAX_BYTES:
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                try:
                    got += os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    break
    finally:
        os.close(fd)
    return len(got), _mavlink_messages(bytes(got))


def _mavlink_messages(data: bytes) -> int:
    """How many whole MAVLink (v1 or v2) messages with a valid checksum ``data`` holds."""
    from pymavlink.dialects.v20 import common

    parser = common.MAVLink(None)
    parser.robust_parsing = True
    try:
        messages = parser.parse_buffer(data) or []
    except Exception:  # pymavlink raises its own MAVError on what robust parsing still cannot take
        return 0
    return sum(1 for m in messages if m.get_type() != "BAD_DATA")


def no_autopilot(raw: str, timeout_s: float, heard: str, sniff_s: float = SNIFF_S) -> str:
    """Why no autopilot answered in ``timeout_s``. A serial link is listened to for ``sniff_s``
    beside MAVSDK, which still reads it (a share of the bytes tells; removing MAVSDK's connection
    first would make it log a spurious read error): nothing at all, bytes that are no MAVLink
    (the baud), or MAVLink from something that is no autopilot."""
    try:
        url = parse_link_url("link.url", raw)
    except ConfigError:
        url = None
    seen = f"; systems heard: {heard}" if heard != "none" else ""
    if url is None or not url.serial:
        return (
            f"no autopilot answered on {raw} within {timeout_s:g} s (link.url, link.connect_timeout_s): "
            f"check the cable or that PX4 is running{seen}"
        )
    head = f"no MAVLink heard on {url.path} at {url.baud} baud in {timeout_s:g} s (link.url, link.connect_timeout_s)"
    usb = os.path.basename(os.path.realpath(url.path)).startswith("ttyACM")
    wiring = (
        "check that PX4 has booted and this is its USB port (USB ignores the baud)"
        if usb
        else f"check the wiring (TX to RX, RX to TX, GND), MAV_1_CONFIG = TELEM 2 and SER_TEL2_BAUD = {url.baud}"
    )
    count, messages = sniff_serial(url.path, url.baud, sniff_s) if sniff_s > 0 else (-1, 0)
    if count == 0:
        return f"{head}: nothing arrives: {wiring}{seen}"
    if count > 0 and messages == 0:
        return (
            f"{head}: {count} bytes arrived in {sniff_s:g} s but none is MAVLink, so the baud is wrong: set "
            f"link.url's baud to PX4's SER_TEL2_BAUD (57600 and 921600 are usual){seen}"
        )
    if messages > 0:
        return (
            f"MAVLink arrives on {url.path} at {url.baud} baud ({messages} messages in {sniff_s:g} s) but no "
            f"autopilot answered in {timeout_s:g} s (link.connect_timeout_s): is this the flight controller's "
            f"port, not a radio's or another computer's?{seen}"
        )
    return f"{head}: {wiring}{seen}"
