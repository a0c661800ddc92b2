"""Issue 16's command rows (items 7, 8 and the MAVLink gripper of 10): each flown against the test
vehicle through the real MAVSDK, returning what was expected, what happened and a figure.

Rows the suite covers without flying them here name their stand-in in ``SIMULATED_IN_SUITE``: the
admission rules, the EPM's reply matching and the autopilot discovery are unit tests in simulated
time (test_commands.py); the rows that need a vehicle share two short flights (test_commands_flight.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from fault_scenarios import Bench, FaultResult, Scenario, bench_config, new_vehicle
from support import EventLog, free_udp_port, until

from rtdpd.config import replace_in
from rtdpd.errors import RtdpdError
from rtdpd.service import control
from rtdpd.service.daemon import Daemon
from rtdpd.service.state import State
from rtdpd.sim.epm import SimulatedEpm
from rtdpd.sim.vehicle import Mode, TestVehicle

PAYLOAD_KG = 0.586  # Table 1's cube


def _serial(port: Path) -> dict[str, Any]:
    return {"backend": "serial", "port": str(port), "reply_timeout_s": 0.5, "reopen_interval_s": 0.0}


async def _ended(b: Bench, timeout_s: float = 120.0) -> dict[str, Any]:
    await until(lambda: not b.daemon.sm.active, timeout_s, "the mission to end")
    await until(lambda: b.daemon.last_summary is not None, 10.0, "the summary")
    summary = b.daemon.last_summary
    assert summary is not None
    return summary


# --------------------------------------------------------------------------- release mid-transport


async def release_mid_transport(tmp: Path) -> FaultResult:
    """`rtdpd gripper release` 15 m into a 40 m leg with --return: refused; with --force the payload
    drops, the rest of the leg and the return leg fly payload-free, the summary says where."""
    port = tmp / "ttyACM0"
    b = Bench(tmp, overrides={"gripper": _serial(port), "payload": {"mass_kg": PAYLOAD_KG}})
    with SimulatedEpm(port, b.cfg.gripper, held=True, on_release=b.vehicle.drop_payload):
        async with b:
            await b.start((40.0, 0.0), 0.7, **{"return": True})
            await until(lambda: b.north() > 15.0 or not b.daemon.sm.active, 30.0, "15 m of the leg")
            plain = await b.request({"cmd": "gripper", "action": "release"})
            kept = b.vehicle.payload_attached
            forced = await b.request({"cmd": "gripper", "action": "release", "force": True})
            dropped_at = b.north() if not b.vehicle.payload_attached else None
            summary = await _ended(b)
    legs = summary.get("legs") or [{}]
    out, back = legs[0], legs[-1]
    where = str(summary.get("released_where") or "")
    passed = (not plain.get("ok") and "--force" in str(plain.get("error")) and kept and bool(forced.get("ok"))
              and dropped_at is not None and summary.get("released") is True and "mid-transport" in where
              and out.get("payload") is False and len(legs) == 2 and back.get("payload") is False)  # fmt: skip
    happened = (f"plain release: {'refused' if not plain.get('ok') else 'accepted'} ({plain.get('error') or 'ok'}); "
                f"forced: {'ok' if forced.get('ok') else forced.get('error')}; dropped at "
                f"{dropped_at if dropped_at is None else round(dropped_at, 1)} m; summary released "
                f"{summary.get('released')} {where!r}; outbound model payload {out.get('payload')}, "
                f"return payload {back.get('payload') if len(legs) == 2 else None}")  # fmt: skip
    return FaultResult(
        "gripper release mid-transport",
        "refused without --force; forced: the mission knows (model, summary, return leg payload-free)",
        happened, "payload dropped at north (m)", None if dropped_at is None else round(dropped_at, 1), passed,
        {"plain": plain, "forced": forced, "legs": legs},
    )  # fmt: skip


# --------------------------------------------------------------------------- the EPM's wrong answers


class _LyingEpm(SimulatedEpm):
    """An EPM that answers RELEASE with ``reply`` and keeps the payload (the magnet held)."""

    def __init__(self, path: Path, cfg: Any, reply: str) -> None:
        self._reply = reply
        super().__init__(path, cfg, held=True)

    def answer(self, line: str) -> str | None:
        if line.strip() == self.cfg.release_command.strip():
            return self._reply
        return super().answer(line)


async def _epm_reply(tmp: Path, reply: str, label: str) -> FaultResult:
    tmp.mkdir(parents=True, exist_ok=True)
    port = tmp / "ttyACM0"
    b = Bench(tmp, overrides={"gripper": _serial(port), "payload": {"mass_kg": PAYLOAD_KG}})
    with _LyingEpm(port, b.cfg.gripper, reply):
        async with b:
            await b.start((20.0, 0.0), 0.7, release_at_goal=True, **{"return": True})
            summary = await _ended(b)
            still_on = b.vehicle.payload_attached
    legs = summary.get("legs") or [{}]
    back = legs[-1] if len(legs) == 2 else {}
    passed = summary.get("released") is False and back.get("payload") is True and still_on
    return FaultResult(
        f"the EPM answers a release with {label}",
        "not released: the return leg carries the payload (its model)",
        f"summary released {summary.get('released')}, return leg payload {back.get('payload')}, "
        f"outcome {summary.get('outcome')!r}; the payload really on: {still_on}",
        "return leg model mass (kg)", back.get("mass_kg"), passed, {"legs": legs},
    )  # fmt: skip


async def epm_wrong_reply(tmp: Path) -> list[FaultResult]:
    return [
        await _epm_reply(tmp / "grabbed", "OK GRABBED\n", '"OK GRABBED"'),
        await _epm_reply(tmp / "garbage", "OK\ufffd\x7f#\n", "a garbage line that starts like an OK"),
    ]


# --------------------------------------------------------------------------- goal change at B


async def _goal_at_b(tmp: Path, back: bool) -> FaultResult:
    tmp.mkdir(parents=True, exist_ok=True)
    # A 20 m leg barely winds up PX4's velocity integrator, so the hover at B can end within the
    # tick it began: a 1 cm hand-back drift keeps it there for the 2 s dwell (mission.handback_dwell_s).
    b = Bench(tmp, overrides={"mission": {"handback_drift_m": 0.01}})
    async with b:
        await b.start((20.0, 0.0), 0.7, **({"return": True} if back else {}))
        # The hover at B may last well under a second now that the hand-back judges PX4's own hold:
        # the request goes through the control socket's handler on the daemon's loop the moment the
        # state is AT_GOAL (a round trip through a client thread could arrive after the hand-back).
        await until(lambda: b.daemon.state is State.AT_GOAL or not b.daemon.sm.active, 40.0, "hover at B", 0.002)
        run = b.daemon.run
        assert run is not None and run.mission is not None and run.mission.start_ned is not None
        a = run.mission.start_ned
        reply = await control.handle_request(
            b.daemon, json.dumps({"cmd": "mission.goal", "goal": [32.0, 0.0]}).encode()
        )
        closest = math.inf

        def near_new_goal() -> bool:
            nonlocal closest
            closest = min(closest, math.dist(b.vehicle.position_ned[:2], (a[0] + 32.0, a[1])))
            return not b.daemon.sm.active or (closest < 0.3 and b.speed() < 0.3)

        with contextlib.suppress(AssertionError):
            await until(near_new_goal, 40.0, "the new goal")
        summary = await _ended(b)
        end_from_a = math.dist(b.vehicle.position_ned[:2], a[:2])
    legs = summary.get("legs") or []
    ok = bool(reply.get("ok")) and closest <= 0.5
    if back:
        ok = ok and len(legs) == 2 and end_from_a <= 1.0
    where = f"; ended {end_from_a:.2f} m from A" if back else ""
    return FaultResult(
        "a goal change while hovering at B" + (" (--return)" if back else ""),
        "flown to the new goal" + ("; the return leg still goes to A" if back else ""),
        f"reply {reply}; closest to the new goal {closest:.2f} m{where}; outcome {summary.get('outcome')!r}",
        "closest to the new goal (m)", round(closest, 2) if math.isfinite(closest) else None, ok,
        {"end_from_a_m": round(end_from_a, 2)},
    )  # fmt: skip


async def goal_at_b(tmp: Path) -> list[FaultResult]:
    return [await _goal_at_b(tmp / "hold", False), await _goal_at_b(tmp / "return", True)]


# --------------------------------------------------------------------------- abort during take-off


async def _abort_takeoff(tmp: Path, delay_s: float) -> FaultResult:
    """Abort ``delay_s`` (simulated) after PX4 began the take-off, before or after its next
    heartbeat has told the daemon: Hold either way."""
    tmp.mkdir(parents=True, exist_ok=True)
    b = Bench(tmp)
    async with b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [20.0, 0.0], "takeoff": True,
                                 "alt": 10.0})  # fmt: skip
        assert reply.get("ok"), reply
        await until(lambda: b.vehicle.mode is Mode.TAKEOFF, 20.0, "PX4 in TAKEOFF")
        began = next(c.sim_s for c in b.vehicle.mode_log if c.mode is Mode.TAKEOFF)
        await until(lambda: b.vehicle.sim_s >= began + delay_s, 5.0, f"{delay_s:g} s of take-off")
        seen = b.daemon.link.snapshot().flight_mode
        at_abort = -b.vehicle.position_ned[2]
        t_abort = b.vehicle.sim_s
        said = await b.request({"cmd": "mission.abort"})
        top = at_abort

        def stopped() -> bool:
            nonlocal top
            top = max(top, -b.vehicle.position_ned[2])
            return b.vehicle.sim_s - t_abort > 6.0

        await until(stopped, 30.0, "6 s of flight after the abort")
        modes = [c.mode.name for c in b.vehicle.mode_log if c.sim_s >= t_abort]
    climbed = top - at_abort
    passed = "HOLD" in modes and climbed < 2.5
    return FaultResult(
        f"abort {delay_s:g} s into the take-off (to 10 m)", "Hold: the climb stops",
        f"daemon saw {seen} at the abort ({said.get('result')}); modes after: {modes}; "
        f"{at_abort:.1f} m at the abort, highest {top:.1f} m",
        "climbed after the abort (m)", round(climbed, 2), passed,
    )  # fmt: skip


async def abort_takeoff(tmp: Path) -> list[FaultResult]:
    return [await _abort_takeoff(tmp / "at_once", 0.0), await _abort_takeoff(tmp / "later", 0.9)]


# --------------------------------------------------------------------------- two autopilots


def _second_vehicle(cfg: Any, port: int, system_id: int, **kw: Any) -> TestVehicle:
    return new_vehicle(cfg, port, system_id=system_id, record_track=False, **kw)


async def _two_autopilots(tmp: Path, *, healthy_2: bool, system_id: int | None) -> FaultResult:
    tmp.mkdir(parents=True, exist_ok=True)
    port = free_udp_port()
    cfg = bench_config(tmp, port)
    if system_id is not None:
        cfg = replace_in(cfg, "link", system_id=system_id)
    log = EventLog(echo=False)
    v2 = _second_vehicle(cfg, port, 2)
    if not healthy_2:
        v2.warmup_s = 1e9  # its estimator never converges: local position not OK
    v1 = new_vehicle(cfg, port)
    v2.start()  # heard first
    await asyncio.sleep(0.3)  # scenario timing: id 2's heartbeats come first
    v1.start()
    daemon = Daemon(cfg, log=log)
    error: str | None = None
    try:
        await daemon.start()
    except RtdpdError as exc:
        error = str(exc)
    finally:
        with contextlib.suppress(Exception):
            await daemon.close()
        v1.stop()
        v2.stop()
    named = sorted({f["system_id"] for f in log.named("link.system_heard")})
    flown = daemon.link.system_id
    what = "id 2 unhealthy, heard first" if not healthy_2 else "two healthy PX4s"
    if system_id is None:
        passed = error is not None and "system ids 1, 2" in error and named == [1, 2]
        expected = "refused, listing system ids 1 and 2 (link.system_id: auto)"
    else:
        passed = error is None and flown == system_id and named == [1, 2]
        expected = f"flies id {system_id}, the other named in the journal"
    return FaultResult(
        f"{what} on one link, link.system_id {system_id or 'auto'}", expected,
        f"error {error!r}; bound to {flown}; ids named in the journal {named}",
        "system ids named", ",".join(map(str, named)) or None, passed,
    )  # fmt: skip


async def two_autopilots(tmp: Path) -> list[FaultResult]:
    return [
        await _two_autopilots(tmp / "unhealthy", healthy_2=False, system_id=None),
        await _two_autopilots(tmp / "healthy", healthy_2=True, system_id=None),
        await _two_autopilots(tmp / "chosen", healthy_2=True, system_id=1),
    ]


# --------------------------------------------------------------------------- the MAVLink gripper


async def mavlink_gripper(tmp: Path) -> FaultResult:
    """`gripper.backend: mavlink`: serve starts; a release drops the payload; a denial is a refusal."""
    b = Bench(tmp, overrides={"gripper": {"backend": "mavlink"}, "payload": {"mass_kg": PAYLOAD_KG}})
    try:
        async with b:
            released = await b.request({"cmd": "gripper", "action": "release"})
            dropped = not b.vehicle.payload_attached and any(not c.grab for c in b.vehicle.gripper_commands)
            g = b.daemon.gripper
            instance = g.cfg.mavlink_instance
            g.cfg = dataclasses.replace(g.cfg, mavlink_instance=7)  # out of MAVLink's range: PX4 denies it
            denied = await b.request({"cmd": "gripper", "action": "release"})
            g.cfg = dataclasses.replace(g.cfg, mavlink_instance=instance)
            b.vehicle.params["PD_GRIPPER_EN"].value = 0  # PX4 without a gripper: no answer
            silent = await b.request({"cmd": "gripper", "action": "release"})
    except Exception as exc:
        return FaultResult("gripper.backend: mavlink", "serve starts; release over MAVLink drops the payload",
                           f"start-up failed: {type(exc).__name__}: {exc}", "payload dropped", 0, False)  # fmt: skip
    passed = (bool(released.get("ok")) and dropped and not denied.get("ok") and "refused" in str(denied)
              and not silent.get("ok") and "PD_GRIPPER_EN" in str(silent))  # fmt: skip
    return FaultResult(
        "gripper.backend: mavlink", "serve starts; release over MAVLink drops the payload; a denial is a refusal",
        f"release {released}; payload dropped {dropped}; denied: {denied.get('error')!r}; "
        f"without a gripper: {silent.get('error')!r}",
        "payload dropped", int(dropped), passed,
    )  # fmt: skip


SCENARIOS: dict[str, Scenario] = {
    "commands_release_mid_transport": release_mid_transport,
    "commands_epm_wrong_reply": epm_wrong_reply,
    "commands_goal_at_b": goal_at_b,
    "commands_abort_takeoff": abort_takeoff,
    "commands_two_autopilots": two_autopilots,
    "commands_mavlink_gripper": mavlink_gripper,
}

_FLIGHT = "test_commands_flight.py::"
SIMULATED_IN_SUITE: dict[str, str] = {
    "commands_release_mid_transport": _FLIGHT + "test_forced_release_then_a_goal_at_b_and_home_to_a",
    "commands_epm_wrong_reply": "test_commands.py::test_anything_else_is_not_a_release",
    "commands_goal_at_b": _FLIGHT + "test_forced_release_then_a_goal_at_b_and_home_to_a",
    "commands_abort_takeoff": _FLIGHT + "test_abort_0_9_s_into_the_take_off_holds",
    "commands_two_autopilots": "test_commands.py::test_the_link_names_every_id_and_refuses_a_second_autopilot",
}
#: through the real MAVSDK: its gripper plugin (serve's start-up with it, a release on the ground), and
#: MAVSDK's discovery of several autopilots on one UDP link (test vehicles with sockets of their own)
REALTIME_ONLY = frozenset({"commands_mavlink_gripper", "commands_two_autopilots"})
