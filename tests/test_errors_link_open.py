"""The autopilot link refused before MAVSDK gets it: one line naming the device and the fix, exit 1.

Real devices where this machine has them (pseudo-terminals, /dev/null, UDP sockets, other
processes holding them); only a missing permission is simulated when the tests run as root,
for whom every permission check passes.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from rtdpd.cli import main
from rtdpd.config import LinkConfig
from rtdpd.errors import DaemonConflict, LinkError
from rtdpd.io.link import MavsdkLink, check_link_free
from rtdpd.io.link_open import check_link_open, no_autopilot, open_failed
from rtdpd.io.mavsdk import open_checks as link_open


@pytest.fixture
def pty_port(tmp_path: Path) -> Iterator[Path]:
    """A serial port as udev names one: ``tmp/ttyACM0`` -> /dev/pts/N, served by this process."""
    master, slave = os.openpty()
    path = tmp_path / "ttyACM0"
    path.symlink_to(os.ttyname(slave))
    yield path
    os.close(master)
    os.close(slave)


def _one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert "\n" not in text and "Traceback" not in text
    return text


def _child(code: str, *args: str) -> subprocess.Popen[str]:
    """A Python process that runs ``code`` with ``args``, prints ``ready`` and waits to be killed."""
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def test_a_missing_device_lists_the_serial_devices_that_exist(
    pty_port: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(link_open, "SERIAL_GLOBS", (str(tmp_path / "ttyACM*"), str(tmp_path / "by-id" / "*")))
    (tmp_path / "by-id").mkdir()
    (tmp_path / "by-id" / "usb-Holybro_Pixhawk6C-if00").symlink_to(pty_port)
    wrong = tmp_path / "ttyACM1"
    with pytest.raises(LinkError) as err:
        check_link_open(f"serial://{wrong}:57600")
    text = _one_line(err)
    assert text.startswith(f"serial://{wrong}:57600 (link.url): {wrong} does not exist; serial devices here: ")
    assert str(pty_port) in text and "usb-Holybro_Pixhawk6C-if00" in text and "put the right one in link.url" in text


def test_a_stale_by_id_name_says_where_it_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(link_open, "SERIAL_GLOBS", (str(tmp_path / "tty*"),))
    stale = tmp_path / "usb-PX4_FMU_v6C-if00"
    stale.symlink_to(tmp_path / "ttyACM3")
    with pytest.raises(LinkError) as err:
        check_link_open(f"serial://{stale}:921600")
    text = _one_line(err)
    assert f"{stale} points to {tmp_path / 'ttyACM3'}, which does not exist (unplugged?)" in text
    assert "no serial device is present: plug in the flight controller's USB cable" in text


def test_a_file_and_a_device_that_is_no_tty_are_not_serial_ports(tmp_path: Path) -> None:
    (tmp_path / "ttyACM0").write_text("")
    with pytest.raises(LinkError, match=r"ttyACM0 is a file, not a serial device"):
        check_link_open(f"serial://{tmp_path / 'ttyACM0'}:57600")
    with pytest.raises(LinkError, match=r"/dev/null is a device but not a serial port"):
        check_link_open("serial:///dev/null:57600")


def test_no_permission_names_the_group_and_the_usermod(pty_port: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if os.geteuid() == 0:  # root passes every permission check: the kernel's answer to anyone else
        monkeypatch.setattr(os, "access", lambda *_a, **_k: False)
    else:
        os.chmod(os.path.realpath(pty_port), 0)
    with pytest.raises(LinkError) as err:
        check_link_open(f"serial://{pty_port}:921600")
    text = _one_line(err)
    assert f"no permission to open {pty_port} (c---------" in text or f"no permission to open {pty_port} (crw" in text
    assert "sudo usermod -aG " in text and "log out and in again" in text


def test_open_errors_name_the_cause(pty_port: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    where = "x (link.url)"
    for code, words in (
        (errno.EBUSY, "is busy: another program holds it exclusively"),
        (errno.ENXIO, "exists but no hardware answers"),
        (errno.EACCES, "no permission to open"),
    ):
        assert words in str(link_open._open_error(str(pty_port), where, OSError(code, os.strerror(code))))


def test_a_port_another_process_holds_is_named_but_not_its_pty_server(tmp_path: Path) -> None:
    port = tmp_path / "ttyACM0"
    server = _child(
        "import os, sys, time\n"
        "m, s = os.openpty(); os.symlink(os.ttyname(s), sys.argv[1]); print('ready', flush=True); time.sleep(60)",
        str(port),
    )
    try:
        check_link_open(f"serial://{port}:921600")  # the test vehicle holds master and slave: not a competitor
        reader = _child(
            "import os, sys, time\n"
            "fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY); print('ready', flush=True); time.sleep(60)",
            str(port),
        )
        try:
            with pytest.raises(LinkError) as err:
                check_link_open(f"serial://{port}:921600")
            text = _one_line(err)
            assert f"{port} is in use by pid {reader.pid} (python" in text
            assert "each get part of the bytes" in text and str(server.pid) not in text
        finally:
            reader.kill()
            reader.wait(10)
    finally:
        server.kill()
        server.wait(10)


def test_a_port_locked_by_a_holder_proc_does_not_show_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    port = tmp_path / "ttyACM0"
    server = _child(
        "import fcntl, os, sys, time\n"
        "m, s = os.openpty(); os.symlink(os.ttyname(s), sys.argv[1]); fcntl.flock(s, fcntl.LOCK_EX)\n"
        "print('ready', flush=True); time.sleep(60)",
        str(port),
    )
    try:
        monkeypatch.setattr(link_open, "holders", lambda *_a, **_k: [])  # another user's, under ProtectProc
        with pytest.raises(LinkError, match=rf"{port} is locked by another program \(MAVProxy"):
            check_link_open(f"serial://{port}:921600")
    finally:
        server.kill()
        server.wait(10)


def test_holder_hints_for_the_usual_suspects() -> None:
    assert "raspi-config" in link_open._hint([(612, "agetty")])
    assert "ModemManager" in link_open._hint([(7, "ModemManager")])
    assert link_open._hint([(1, "cat")]) == "stop it first"


def test_a_udp_port_in_use_names_the_program_holding_it() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", "import socket, time\n"
         "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0))\n"
         "print(s.getsockname()[1], flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        url = f"udpin://127.0.0.1:{port}"
        with pytest.raises(DaemonConflict) as err:
            check_link_open(url)
        text = _one_line(err)
        assert text.startswith(f"{url} (link.url): UDP port {port} already in use by pid {proc.pid} (python")
        with pytest.raises(DaemonConflict, match=rf"UDP port {port} already in use by pid {proc.pid}"):
            check_link_free(url)  # the daemon's own check before connecting says the same
    finally:
        proc.kill()
        proc.wait(10)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mine:  # a holder /proc does not show (here: us)
        mine.bind(("127.0.0.1", 0))
        port = mine.getsockname()[1]
        with pytest.raises(DaemonConflict, match=r"another program \(QGroundControl\? another rtdpd serve\?"):
            check_link_open(f"udpin://127.0.0.1:{port}", "link.forward_url")


def test_an_address_this_computer_does_not_have() -> None:
    with pytest.raises(LinkError, match=r"192\.0\.2\.1 is not an address of this computer; listen on 0\.0\.0\.0"):
        check_link_open("udpin://192.0.2.1:14540")


def test_mavsdk_refusals_become_our_error_with_the_next_step(pty_port: Path) -> None:
    refusal = RuntimeError("Connection failed: CONNECTION_ERROR")
    found = open_failed("serial:///dev/null:57600", "link.url", refusal)
    assert isinstance(found, LinkError) and "not a serial port" in str(found)  # looked again, found the cause
    odd = open_failed(f"serial://{pty_port}:4000000", "link.url", refusal)
    assert "MAVSDK cannot open it (Connection failed: CONNECTION_ERROR); the device may not take 4000000 baud" in str(
        odd
    )
    assert "is the simulator running?" in str(open_failed("tcpout://127.0.0.1:5760", "link.url", refusal))


def test_a_silent_serial_link_names_the_baud_and_px4s_parameter(tmp_path: Path) -> None:
    uart = no_autopilot("serial:///dev/ttyAMA0:57600", 10.0, "none")
    assert uart.startswith("no MAVLink heard on /dev/ttyAMA0 at 57600 baud in 10 s (link.url, link.connect_timeout_s)")
    assert "SER_TEL2_BAUD = 57600" in uart and "MAV_1_CONFIG = TELEM 2" in uart and "TX to RX" in uart
    usb = no_autopilot("serial:///dev/ttyACM0:921600", 5.0, "255")
    assert "USB ignores the baud" in usb and usb.endswith("; systems heard: 255")
    assert no_autopilot("udpin://0.0.0.0:14540", 3.0, "none").startswith("no autopilot answered on udpin://")


class _Talker:
    """Bytes into a pseudo-terminal's master every 20 ms, as a flight controller would send them."""

    def __init__(self, master: int, chunk: Callable[[], bytes]) -> None:
        self.master, self.chunk = master, chunk
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.wait(0.02):
            with contextlib.suppress(OSError):
                os.write(self.master, self.chunk())

    def __enter__(self) -> _Talker:
        self.thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop.set()
        self.thread.join(5)


def _heartbeat() -> Callable[[], bytes]:
    from pymavlink.dialects.v20 import common  # type: ignore[import-untyped]

    mav = common.MAVLink(None, srcSystem=255, srcComponent=190)  # a ground station, no autopilot
    return lambda: mav.heartbeat_encode(common.MAV_TYPE_GCS, common.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


def test_a_silent_uart_a_wrong_baud_and_a_non_autopilot_are_told_apart(tmp_path: Path) -> None:
    master, slave = os.openpty()
    uart = tmp_path / "ttyAMA0"  # a UART: the baud matters
    uart.symlink_to(os.ttyname(slave))
    url = f"serial://{uart}:57600"
    try:
        silent = no_autopilot(url, 5.0, "none", sniff_s=0.3)
        assert silent.startswith(f"no MAVLink heard on {uart} at 57600 baud in 5 s (link.url, link.connect_timeout_s)")
        assert ": nothing arrives: check the wiring (TX to RX, RX to TX, GND), MAV_1_CONFIG = TELEM 2" in silent
        with _Talker(master, lambda: b"\x55\xaa\x0f" * 40):  # what 921600 baud looks like read at 57600
            garbled = no_autopilot(url, 5.0, "none", sniff_s=0.3)
        assert "bytes arrived in 0.3 s but none is MAVLink, so the baud is wrong" in garbled
        assert "PX4's SER_TEL2_BAUD" in garbled
        with _Talker(master, _heartbeat()):
            other = no_autopilot(url, 5.0, "255", sniff_s=0.3)
        assert other.startswith(f"MAVLink arrives on {uart} at 57600 baud (") and "no autopilot answered" in other
        assert other.endswith("systems heard: 255")
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.realtime
def test_connect_on_a_wrong_baud_says_so(tmp_path: Path) -> None:
    """Through MAVSDK: it hears garbage for link.connect_timeout_s, and the port is listened to
    once more to say why, with no MAVSDK error line (MAVSDK keeps the port until it is destroyed)."""
    import asyncio

    master, slave = os.openpty()
    uart = tmp_path / "ttyTHS1"
    uart.symlink_to(os.ttyname(slave))
    link = MavsdkLink(LinkConfig(url=f"serial://{uart}:115200", connect_timeout_s=1.0))
    try:
        # Plenty of garbage: MAVSDK reads the same pty, and under load it can drain a trickle alone.
        with _Talker(master, lambda: b"\x55\xaa\x0f" * 1000), pytest.raises(LinkError) as err:
            asyncio.run(link.connect())
        text = _one_line(err)
        assert text.startswith(f"no MAVLink heard on {uart} at 115200 baud in 1 s") and "the baud is wrong" in text
    finally:
        asyncio.run(link.close())
        os.close(master)
        os.close(slave)


@pytest.mark.realtime
def test_the_link_checks_before_mavsdk_opens_anything(tmp_path: Path) -> None:
    import asyncio

    missing = tmp_path / "ttyACM1"
    link = MavsdkLink(LinkConfig(url=f"serial://{missing}:921600", connect_timeout_s=1.0))
    with pytest.raises(LinkError, match=rf"{missing} does not exist") as err:
        asyncio.run(link.connect())
    assert err.value.__cause__ is None  # ours, before MAVSDK: no MAVSDK error to chain
    asyncio.run(link.close())


@pytest.mark.realtime
def test_mavsdks_own_refusal_is_our_error_chained_from_it(pty_port: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A refusal only MAVSDK sees (its serial code cannot set this baud on this adapter, say):
    mavsdk.exceptions.ConnectionError is no builtin ConnectionError, and escaped as a traceback."""
    import asyncio

    import mavsdk.mavsdk
    from mavsdk.exceptions import ConnectionError as MavsdkConnectionError  # type: ignore[import-untyped]

    def refuse(*_a: object) -> None:
        raise MavsdkConnectionError("Connection failed: CONNECTION_ERROR")

    monkeypatch.setattr(mavsdk.mavsdk.Mavsdk, "add_any_connection_with_handle_and_forwarding", refuse)
    link = MavsdkLink(LinkConfig(url=f"serial://{pty_port}:3000000", connect_timeout_s=1.0))
    with pytest.raises(LinkError) as err:
        asyncio.run(link.connect())
    asyncio.run(link.close())
    assert isinstance(err.value.__cause__, MavsdkConnectionError)
    assert _one_line(err) == (
        f"serial://{pty_port}:3000000 (link.url): MAVSDK cannot open it (Connection failed: CONNECTION_ERROR); "
        "the device may not take 3000000 baud; try 57600 or 921600 (PX4's SER_TEL2_BAUD)"
    )


def test_serve_on_a_wrong_device_exits_1_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(link_open, "SERIAL_GLOBS", (str(tmp_path / "ttyACM*"),))
    master, slave = os.openpty()
    try:
        (tmp_path / "ttyACM0").symlink_to(os.ttyname(slave))
        config = tmp_path / "rtdpd.yaml"
        config.write_text(
            f"link:\n  url: serial://{tmp_path / 'ttyACM1'}:921600\n"
            f"service:\n  socket_path: {tmp_path / 'rtdpd.sock'}\n  log_dir: {tmp_path / 'flights'}\n"
        )
        assert main(["serve", "--config", str(config)]) == 1
        err = capsys.readouterr().err.splitlines()
        # The journal's start-up line (service.start) comes first; the failure is the one line after it.
        lines = [ln for ln in err if '"event": "mavsdk"' not in ln and '"event": "service.start"' not in ln]
        assert len(lines) == 1 and "Traceback" not in lines[0], err
        assert lines[0].startswith(f"rtdpd: error: serial://{tmp_path / 'ttyACM1'}:921600 (link.url): ")
        assert f"serial devices here: {tmp_path / 'ttyACM0'}" in lines[0]
    finally:
        os.close(master)
        os.close(slave)

