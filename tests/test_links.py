"""The links a drone really uses: a serial port (a pty at a baud rate), a ground station beside the
daemon on PX4's GCS link, MAVSDK's forwarding, the autopilot's system id, STATUSTEXT to the ground.

End to end with the real MAVSDK against the test vehicle on loopback; waits are bounded waits for
events, figures are positions, orders and simulated times.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fault_scenarios import Bench, bench_config
from support import free_udp_port, until
from support.bench import simulated_time

from rtdpd.config import config_from_dict, parse_link_url, replace_in
from rtdpd.errors import ConfigError, LinkError
from rtdpd.io.link import check_link_free
from rtdpd.service.daemon import Daemon, State
from rtdpd.service.ground import mission_text
from rtdpd.sim.vehicle import Mode, SerialEndpoint, SerialLink, TestVehicle, parse_serial_address
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.track import transport_figures

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil


class Listener:
    """A pymavlink client on ``udpin:127.0.0.1:PORT`` (QGroundControl's side of PX4's GCS link, or
    whatever listens on link.forward_url), keeping every message it receives in order."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.messages: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.messages.append(msg)

    def of(self, kind: str, system: int | None = None, component: int | None = None) -> list[Any]:
        return [
            m
            for m in list(self.messages)
            if m.get_type() == kind
            and (system is None or m.get_srcSystem() == system)
            and (component is None or m.get_srcComponent() == component)
        ]

    def texts(self) -> list[tuple[int, str]]:
        return [(m.severity, m.text) for m in self.of("STATUSTEXT") if m.text.startswith("rtdpd:")]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@contextlib.contextmanager
def listening(port: int) -> Iterator[Listener]:
    lst = Listener(port)
    try:
        yield lst
    finally:
        lst.close()


def serial_overrides(path: Path, baud: int = 921600) -> dict[str, dict[str, Any]]:
    return {"link": {"url": f"serial://{path}:{baud}"}}


# --------------------------------------------------------------------------- end to end


class VirtualGcs:
    """A ground station on the test vehicle's virtual GCS port (``gcs_virtual=True``), as
    :class:`Listener` on UDP: every message it receives, in order (system 255, component 190)."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.port = vehicle.gcs_port
        self.messages: list[Any] = []
        self.port.on_message = self.messages.append
        self.mav = self.port.client

    def send(self, msg: Any) -> None:
        self.port.deliver(msg)

    of = Listener.of
    texts = Listener.texts


@simulated_time
async def test_ground_station_alongside_sees_the_mission_and_takes_over(tmp_path: Path) -> None:
    b = Bench(tmp_path, vehicle_kw={"gcs_virtual": True})
    gcs = VirtualGcs(b.vehicle)
    async with b:
        await b.start((60.0, 0.0), 0.5)
        await until(lambda: any(t == "rtdpd: transport" for _, t in gcs.texts()), 10.0, "the text at the GCS")
        # The ground station hears the autopilot beside the daemon: heartbeat, position.
        assert any(h.autopilot == 12 for h in gcs.of("HEARTBEAT", 1, 1))
        assert gcs.of("GLOBAL_POSITION_INT", 1, 1) and gcs.of("LOCAL_POSITION_NED", 1, 1)
        assert not gcs.of("SET_POSITION_TARGET_LOCAL_NED")  # addressed to the autopilot: not forwarded
        # A pilot's Hold from the ground station (QGroundControl's DO_SET_MODE) wins.
        main, sub = Mode.HOLD.value
        gcs.send(gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0))
        await until(lambda: b.daemon.state is State.HANDED_OVER, 10.0, "the daemon to hand over")
        assert b.vehicle.mode is Mode.HOLD and b.vehicle.mode_log[-1].reason == "commanded"
        acks = [a for a in gcs.of("COMMAND_ACK", 1, 1) if a.command == mavlink.MAV_CMD_DO_SET_MODE]
        assert acks and acks[0].result == 0 and acks[0].target_system == 255
        await until(lambda: any(t.startswith("rtdpd: handed over") for _, t in gcs.texts()), 5.0, "handover text")
    texts = gcs.texts()
    order = [t for _, t in texts]
    assert order[0] == "rtdpd: mission lambda 0.5, goal 60 N 0 E", order
    assert order.index("rtdpd: take-off to 5 m") < order.index("rtdpd: transport") < len(order) - 1
    assert order[-1] == "rtdpd: handed over: PX4 in HOLD"
    severity = dict((t, s) for s, t in texts)
    assert severity["rtdpd: transport"] == mavlink.MAV_SEVERITY_INFO
    assert severity["rtdpd: handed over: PX4 in HOLD"] == mavlink.MAV_SEVERITY_WARNING
    assert all(len(t) <= 50 for t in order)
    # The companion's texts came from the daemon's link (MAVSDK's ids, 1/195), forwarded by the vehicle.
    sources = {(m.get_srcSystem(), m.get_srcComponent()) for m in gcs.of("STATUSTEXT") if m.text.startswith("rtdpd")}
    assert sources == {(1, 195)}


@pytest.mark.realtime
async def test_a_mission_through_a_serial_link_at_921600_then_the_port_vanishing_mid_flight(tmp_path: Path) -> None:
    """One bench on a pty at 921600 baud: a whole mission to B, then a second one from B during
    which the port vanishes (the daemon names it, PX4 lands alone) and comes back."""
    tty = tmp_path / "ttyACM0"
    async with Bench(tmp_path, overrides=serial_overrides(tty), vehicle_kw={"serial": SerialEndpoint(str(tty))}) as b:
        assert isinstance(b.vehicle.link, SerialLink) and tty.is_symlink()
        await b.start((30.0, 0.0), 0.5)
        await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
        assert b.daemon.state is State.IDLE, b.daemon.reason
        summary = b.daemon.last_summary
        assert summary is not None and summary["outcome"] == "arrived"
        n, e, _ = b.vehicle.position_ned
        assert abs(n - 30.0) < 0.5 and abs(e) < 0.5 and b.vehicle.mode is Mode.HOLD
        fig = transport_figures(b.vehicle.track, (30.0, 0.0))
        assert fig["overshoot_m"] <= 0.5
        print(f"serial 921600: {fig}, bytes {b.vehicle.link.sent_bytes}, shed {b.vehicle.link.shed}")
        assert b.vehicle.link.shed == 0  # 921600 baud carries PX4's onboard streams whole
        assert b.log.tracebacks == 0
        # From B, on: the port vanishes mid-flight (once the daemon has heard PX4's Hold).
        await until(lambda: b.daemon.link.snapshot().flight_mode == "HOLD", 5.0, "the daemon to hear Hold")
        await b.start((40.0, 0.0), 0.5, takeoff=False)
        await until(lambda: b.north() > 40.0, 30.0, "the transport under way")
        unplugged = time.monotonic()
        b.vehicle.unplug()
        assert not tty.exists()
        await until(lambda: b.daemon.state is State.ABORTED, 5.0, "the daemon to stop")
        lost = b.log.named("link.lost")
        assert lost and lost[-1]["port"] == str(tty)
        assert lost[-1]["message"] == f"serial port {tty} vanished (unplugged?)"
        assert b.daemon.reason == f"serial port {tty} vanished (unplugged?)"
        await until(lambda: b.vehicle.mode is Mode.LAND, 10.0, "PX4's offboard-loss Land")
        await until(lambda: b.vehicle.velocity_ned[2] > 0.3, 10.0, "the descent")
        # PX4 acted alone, after COM_OF_LOSS_T of simulated time without a set-point; the daemon sent
        # no Hold (it cannot reach the vehicle) and never took control back.
        changes = [c for c in b.vehicle.mode_log if c.wall_s > unplugged]
        assert [c.mode for c in changes] == [Mode.LAND] and changes[0].reason == "offboard loss, COM_OBL_RC_ACT=4"
        last_sp = b.vehicle.setpoints[-1].sim_s
        assert 1.0 <= changes[0].sim_s - last_sp <= 1.2
        assert not b.log.named("vehicle.hold")
        # Plugged back in (a new device node under the same name): the daemon reopens it and
        # hears the vehicle again, and leaves PX4's Land alone.
        regained = len(b.log.named("link.regained"))  # none from the start-up (link.connected)
        b.vehicle.replug()
        await until(lambda: len(b.log.named("link.regained")) > regained, 15.0, "telemetry through the reopened port")
        await until(lambda: bool(b.log.named("link.port_back")), 5.0, "the reopen to be reported")
        assert b.log.named("link.port_back")[-1]["port"] == str(tty)
        assert b.daemon.status()["connected"] is True
        after = [(c.mode, c.reason) for c in b.vehicle.mode_log if c.wall_s > unplugged]
        # Land, and (if it has touched down by now) PX4's OFFBOARD once disarmed, which the daemon
        # switches to Hold on the ground: nothing of ours in the air.
        assert after[0] == (Mode.LAND, "offboard loss, COM_OBL_RC_ACT=4")
        down = [(Mode.OFFBOARD, "disarmed (landed)")]
        assert after[1:] in ([], down, [*down, (Mode.HOLD, "commanded")]), after
        assert not b.log.named("vehicle.hold")  # telemetry from before the unplug proved nothing


@pytest.mark.realtime
async def test_forward_url_shares_the_autopilot_link_and_system_id_picks_it(tmp_path: Path) -> None:
    fwd_port = free_udp_port()
    overrides = {"link": {"forward_url": f"udpout://127.0.0.1:{fwd_port}", "system_id": 1}}
    with listening(fwd_port) as recorder:
        async with Bench(tmp_path, overrides=overrides) as b:
            await until(lambda: bool(recorder.of("HEARTBEAT", 1, 1)), 10.0, "PX4's heartbeat through the daemon")
            assert recorder.of("HEARTBEAT", 1, 1)[0].autopilot == 12
            await until(lambda: bool(recorder.of("LOCAL_POSITION_NED", 1, 1)), 5.0, "telemetry through the daemon")
            assert b.daemon.state is State.IDLE


@pytest.mark.realtime
async def test_wrong_system_id_is_refused_naming_the_ids_seen(tmp_path: Path) -> None:
    port = free_udp_port()
    cfg = replace_in(bench_config(tmp_path, port), "link", system_id=7, connect_timeout_s=2.0)
    with TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.3):
        daemon = Daemon(cfg)
        with pytest.raises(LinkError, match=r"system id 7 \(link\.system_id\).*seen: 1 \(autopilot\)"):
            await daemon.start()
        await daemon.close()


# --------------------------------------------------------------------------- units


@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("url", "udp://0.0.0.0:14540", "deprecated in MAVSDK"),
        ("url", "mavlink://x", "must start with one of udpin://"),
        ("url", "udpin://0.0.0.0:0", "port must be a number within 1..65535"),
        ("url", "udpin://0.0.0.0", "must be udpin://HOST:PORT"),
        ("url", "udpout://0.0.0.0:14550", "needs the address to send to"),
        ("url", "serial:///dev/ttyACM0", "serial:///path/to/device:BAUD"),
        ("url", "serial://dev/ttyACM0:57600", "serial:///path/to/device:BAUD"),
        ("url", "serial:///dev/ttyACM0:56000", "baud rate must be one of"),
        ("forward_url", "udpout://192.168.1.10:14550", "192.168.1.10 is not loopback"),
        ("forward_url", "udpin://0.0.0.0:14550", "0.0.0.0 is not loopback"),
        ("forward_url", "udpin://0.0.0.0:14540", "0.0.0.0 is not loopback"),
        ("forward_url", "udpin://127.0.0.1:14540x", "port must be"),
        ("system_id", 0, "must be within [1, 255]"),
        ("system_id", 256, "must be within [1, 255]"),
        ("system_id", "one", "must be an integer or auto"),
    ],
)
def test_link_config_is_checked_naming_the_key(key: str, value: Any, problem: str) -> None:
    with pytest.raises(ConfigError, match=f"^link.{key}: ") as err:
        config_from_dict({"link": {key: value}})
    assert problem in err.value.problem, err.value.problem


def test_link_config_accepts_what_mavsdk_accepts() -> None:
    for url in ("serial:///dev/ttyACM0:921600", "serial_flowcontrol:///dev/ttyAMA0:57600", "tcpout://127.0.0.1:5760"):
        assert config_from_dict({"link": {"url": url}}).link.url == url
    link = config_from_dict({"link": {"forward_url": "udpout://127.0.0.1:14550", "system_id": 3}}).link
    assert link.forward_url == "udpout://127.0.0.1:14550" and link.system_id == 3
    assert config_from_dict({"link": {"forward_url": "serial:///dev/ttyUSB1:57600"}}).link.forward_url
    assert config_from_dict({"link": {"system_id": "auto"}}).link.system_id is None
    with pytest.raises(ConfigError, match=r"must differ from link\.url"):
        config_from_dict({"link": {"url": "udpin://127.0.0.1:14540", "forward_url": "udpin://127.0.0.1:14540"}})
    u = parse_link_url("link.url", "serial:///dev/serial/by-id/usb-PX4:921600")
    assert u.serial and u.path == "/dev/serial/by-id/usb-PX4" and u.baud == 921600
    check_link_free("serial:///dev/ttyACM0:921600")  # never treated as UDP


def test_mission_texts_are_short_ascii_and_only_milestones() -> None:
    accepted = {"old": "idle", "new": "takeoff", "reason": "mission accepted: λ 0.7, goal 250 N -3.5 E"}
    assert mission_text("mission.state", accepted) == "rtdpd: mission lambda 0.7, goal 250 N -3.5 E"
    assert mission_text("mission.state", {"old": "transport", "new": "final horizon", "reason": "x"}) is None
    assert mission_text("mission.goal", {"goal_ne_m": [30.0, 20.0]}) == "rtdpd: goal 30 N 20 E"
    assert mission_text("mission.lambda", {"lambda": 0.25}) == "rtdpd: lambda 0.25"
    long = mission_text("mission.failed", {"error": "x" * 200})
    assert long is not None and len(long) == 50 and long.endswith("...")
    assert mission_text("replan", {}) is None and mission_text("link.lost", {}) is None
    assert mission_text("link.regained", {"down_s": None}) is None  # the first connection
    assert mission_text("link.regained", {"down_s": 2.51}) == "rtdpd: link regained after 2.51 s"


def test_serial_link_is_throttled_to_its_baud_and_sheds_telemetry(tmp_path: Path) -> None:
    """At 9600 baud the vehicle's streams do not fit: bytes leave at no more than baud/10 per second
    (plus one 10 ms burst), telemetry is shed, and what waits stays bounded."""
    endpoint = parse_serial_address(f"serial:{tmp_path / 'ttyS0'}:9600")
    assert endpoint.baud == 9600
    link = SerialLink(endpoint)
    reader = os.open(str(tmp_path / "ttyS0"), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        t0 = time.monotonic()
        mav = link.mav
        for i in range(2000):
            link.send(mav.attitude_encode(i, 0, 0, 0, 0, 0, 0), stream=True)
            if i % 50 == 0:
                link.receive()  # flushes what the baud rate allows
                with contextlib.suppress(BlockingIOError):
                    os.read(reader, 65536)
        elapsed = time.monotonic() - t0
        assert link.sent_bytes <= elapsed * 960 + 0.01 * 960 + 280
        assert link.shed > 0 and len(link._out) <= link.SHED_AFTER_S * 960
        link.unplug()
        assert not (tmp_path / "ttyS0").exists() and link.receive() == []
    finally:
        os.close(reader)
        link.close()
