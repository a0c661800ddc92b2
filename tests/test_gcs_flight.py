"""A ground station flies a mission: pymavlink on the test vehicle's GCS port, PX4's forwarding to
the companion link, ``rtdpd serve`` (in this process) answering MAV_CMD_USER_1..4 with COMMAND_ACK
and STATUSTEXT. Real MAVSDK on loopback; every wait is a bounded wait for an event."""

from __future__ import annotations

import asyncio
import contextlib
import math
from pathlib import Path
from typing import Any

import pytest
from fault_scenarios import Bench, bench_config, new_vehicle
from support import EventLog, free_udp_port, until
from test_links import Listener, listening

from rtdpd.service import control
from rtdpd.service.gcs import (
    ABORT,
    ACCEPTED,
    BAD_PARAMETER,
    DENIED,
    FLAG_TAKEOFF,
    GOAL,
    LAMBDA,
    NOT_A_GCS,
    REFUSED_NOW,
    START,
    STATUS,
    TEMPORARILY_REJECTED,
    GroundStationCommands,
)
from rtdpd.service.serve import serve
from rtdpd.sim.vehicle import Mode

pytestmark = pytest.mark.realtime  # flies the test vehicle through MAVSDK in real time

NAN = math.nan


def send(gcs: Listener, command: int, *params: float, confirmation: int = 0, component: int = 191) -> None:
    p = [*params, *([0.0] * (7 - len(params)))]
    gcs.conn.mav.command_long_send(1, component, command, confirmation, *p)


async def ack(gcs: Listener, command: int, nth: int) -> Any:
    """The ``nth`` (1-based) COMMAND_ACK for ``command`` from the daemon's component (1, 191)."""

    def acks() -> list[Any]:
        return [a for a in gcs.of("COMMAND_ACK", 1, 191) if a.command == command and a.target_system == 255]

    await until(lambda: len(acks()) >= nth, 10.0, f"ack {nth} of command {command}")
    a = acks()[nth - 1]
    assert a.target_component == 190  # back to the sender, forwarded by PX4
    return a


async def status(sock: str) -> dict[str, Any]:
    reply = await asyncio.to_thread(control.request, sock, {"cmd": "status"})
    assert reply["ok"], reply
    return dict(reply["status"])


async def test_a_ground_station_starts_changes_and_aborts_a_mission(tmp_path: Path) -> None:
    gcs_port, port = free_udp_port(), free_udp_port()
    cfg = bench_config(tmp_path, port)
    log = EventLog()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    with listening(gcs_port) as gcs:
        vehicle = new_vehicle(cfg, port, gcs_address=f"127.0.0.1:{gcs_port}").start()
        task = asyncio.create_task(serve(cfg, log, stop))
        try:
            await until(lambda: bool(log.named("service.ready")) or task.done(), 60.0, "the daemon ready")
            assert not task.done(), task.exception()
            await until(lambda: bool(gcs.of("HEARTBEAT", 1, 1)), 5.0, "PX4's heartbeat at the GCS")
            # PX4 forwards a command only to a link where its target component was heard: ours beats.
            await until(lambda: bool(gcs.of("HEARTBEAT", 1, 191)), 5.0, "the daemon's heartbeat as component 191")
            print("heartbeats", {(m.get_srcComponent(), m.type, m.autopilot) for m in gcs.of("HEARTBEAT")})
            sock = cfg.service.socket_path

            # A start without a goal is refused by parameter, with the reason as text.
            send(gcs, START, 0.5, NAN, NAN, FLAG_TAKEOFF)
            a = await ack(gcs, START, 1)
            assert (a.result, a.result_param2) == (DENIED, BAD_PARAMETER)
            await until(lambda: any("param2 and param3" in t for _, t in gcs.texts()), 5.0, "the refusal text")

            # South of A, as typed: take off, fly.
            send(gcs, START, 0.5, -60.0, 0.0, FLAG_TAKEOFF, NAN, NAN)
            a = await ack(gcs, START, 2)
            assert (a.result, a.result_param2) == (ACCEPTED, 0)
            await until(lambda: vehicle.position_ned[0] < -5.0, 40.0, "the transport under way south")
            # The mission's own texts: MAVSDK's (its companion-computer component 1/195), forwarded by PX4.
            def transport_text() -> list[Any]:
                return [m for m in gcs.of("STATUSTEXT") if m.text == "rtdpd: transport"]

            await until(lambda: bool(transport_text()), 5.0, "the mission's text from MAVSDK")
            assert {(m.get_srcSystem(), m.get_srcComponent()) for m in transport_text()} == {(1, 195)}

            # A second start while flying: the socket's refusal, as TEMPORARILY_REJECTED with its reason.
            send(gcs, START, 0.5, 100.0, 0.0, 0)
            a = await ack(gcs, START, 3)
            assert (a.result, a.result_param2) == (TEMPORARILY_REJECTED, REFUSED_NOW)
            await until(lambda: any("already running" in t for _, t in gcs.texts()), 5.0, "why it was refused")

            send(gcs, STATUS)
            assert (await ack(gcs, STATUS, 1)).result == ACCEPTED
            await until(lambda: any(t.startswith("rtdpd: transport") and ":" in t[7:] for _, t in gcs.texts()), 5.0,
                        "the status text")  # fmt: skip
            send(gcs, GOAL, -80.0, 5.0)
            assert (await ack(gcs, GOAL, 1)).result == ACCEPTED
            await until(lambda: any(e.get("goal_ne_m") == [-80.0, 5.0] for e in log.named("mission.goal")), 5.0, "goal")
            send(gcs, LAMBDA, 0.9)
            assert (await ack(gcs, LAMBDA, 1)).result == ACCEPTED
            send(gcs, LAMBDA, 1.5)  # out of range: the socket's check, named as the ground station's param1
            a = await ack(gcs, LAMBDA, 2)
            assert (a.result, a.result_param2) == (DENIED, BAD_PARAMETER)
            await until(lambda: any("param1 (lambda)" in t for _, t in gcs.texts()), 5.0, "the parameter named")

            # Another system on the link is not a ground station: refused, nothing changes.
            gcs.conn.mav.srcSystem = 42
            send(gcs, ABORT)
            await until(lambda: any(m.target_system == 42 for m in gcs.of("COMMAND_ACK", 1, 191)), 10.0, "ack to 42")
            gcs.conn.mav.srcSystem = 255
            a42 = next(m for m in gcs.of("COMMAND_ACK", 1, 191) if m.target_system == 42)
            assert (a42.result, a42.result_param2) == (DENIED, NOT_A_GCS)
            assert (await status(sock))["state"] == "transport"

            send(gcs, ABORT)
            a = await ack(gcs, ABORT, 1)
            assert a.result == ACCEPTED
            await until(lambda: vehicle.mode is Mode.HOLD, 10.0, "PX4 in Hold")
            assert (await status(sock))["state"] == "aborted"
            # QGroundControl's retransmission gets the same answer and is not carried out again.
            send(gcs, ABORT, confirmation=1)
            a = await ack(gcs, ABORT, 2)
            assert a.result == ACCEPTED
            assert len([e for e in log.named("gcs.command") if e["command"] == "abort"]) == 2  # 42's and ours
            assert any(t.startswith("rtdpd: aborted") for _, t in gcs.texts())
            assert log.tracebacks == 0
        finally:
            stop.set()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(task, 20.0)
            for sig in ("SIGTERM", "SIGINT"):
                with contextlib.suppress(Exception):
                    import signal

                    loop.remove_signal_handler(getattr(signal, sig))
            vehicle.stop()


async def test_a_ground_station_on_link_forward_url_commands_the_daemon_directly(tmp_path: Path) -> None:
    """QGroundControl sharing the autopilot link through the daemon (link.forward_url): MAVSDK hands
    its commands for 191 to the daemon without PX4 in between; the answers go back the same way."""
    fwd_port = free_udp_port()
    overrides = {"link": {"forward_url": f"udpout://127.0.0.1:{fwd_port}"}}
    with listening(fwd_port) as qgc:
        async with Bench(tmp_path, overrides=overrides) as b:
            g = GroundStationCommands(b.daemon, b.cfg.gcs, b.log)
            assert await g.start()
            try:
                await until(lambda: bool(qgc.of("HEARTBEAT", 1, 191)), 10.0, "the daemon's heartbeat on the forward")
                send(qgc, STATUS)
                assert (await ack(qgc, STATUS, 1)).result == ACCEPTED
                await until(lambda: ("rtdpd: idle: ready") in [t for _, t in qgc.texts()], 5.0, "the status text")
                send(qgc, LAMBDA, 0.5)  # no mission: the socket's refusal
                a = await ack(qgc, LAMBDA, 1)
                assert (a.result, a.result_param2) == (TEMPORARILY_REJECTED, REFUSED_NOW)
                assert not [m for m in qgc.of("COMMAND_ACK", 1, 1) if m.command in (STATUS, LAMBDA)]  # PX4 kept out
            finally:
                await g.close()
