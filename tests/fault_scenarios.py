"""The fault matrix: every hostile-field fault of the safety-core issue, flown against the
test vehicle through the real MAVSDK, each returning what was expected, what happened and a
figure. ``tests/test_faults.py`` asserts on them; ``tools/fault_matrix.py`` prints them.

Every wait here waits for an event (a state, a mode, a position) with a bound; figures are
distances, counts and simulated seconds, never wall-clock durations asserted on.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml
from support import free_udp_port, until
from support.bench import TAKEOFF_M, Bench, bench_config, new_vehicle  # noqa: F401  (the rows import them from here)
from support.serve import wait_status

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.errors import ControlError
from rtdpd.io.flightlog import read_flight_log
from rtdpd.paper import paper_config
from rtdpd.service import control
from rtdpd.service.state import State
from rtdpd.sim.vehicle import Mode, TestVehicle

# --------------------------------------------------------------------------- results and logs


@dataclass
class FaultResult:
    fault: str
    expected: str
    happened: str
    figure: str
    value: float | int | str | None
    passed: bool
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def write_config(tmp: Path, cfg: Config) -> Path:
    """The YAML a separate ``rtdpd serve`` process reads for this bench."""
    path = tmp / "rtdpd.yaml"
    link = {"url": cfg.link.url, "health_timeout_s": cfg.link.health_timeout_s, "connect_timeout_s": 10.0}
    service = {
        "socket_path": cfg.service.socket_path,
        "log_dir": cfg.service.log_dir,
        "takeoff_altitude_m": cfg.service.takeoff_altitude_m,
    }
    path.write_text(yaml.safe_dump({"link": link, "service": service}))
    return path


# --------------------------------------------------------------------------- telemetry


async def telemetry_faults(tmp: Path) -> list[FaultResult]:
    """Frozen position, a +50 m jump, NaN then +500 m: each ends in PX4 Hold, none is flown on."""
    results = []
    async with Bench(tmp) as b:
        v = b.vehicle
        # 1. Frozen for 5 s, 30 m before B.
        await b.start((60.0, 0.0), lam=0.2)
        await until(lambda: b.north() > 30.0, 40.0, "30 m flown")
        onset_wall, onset_sim, n0 = clock.now(), v.sim_s, b.north()
        v.faults.freeze_position = True
        await until(lambda: b.daemon.state is State.ABORTED, 5.0, "the daemon to end the mission")
        await until(lambda: v.mode is Mode.HOLD, 5.0, "PX4 Hold")
        hold_sim = b.sim_time_of_mode(Mode.HOLD, onset_wall)
        await b.settle()
        past_b = b.north() - 60.0
        v.faults.freeze_position = False
        await b.telemetry_true()
        results.append(
            FaultResult(
                "position frozen for 5 s (30 m before B)",
                "Hold within mission.stale_after_s; stops before B; the reason names the frozen position",
                f"{b.daemon.reason}; PX4 {v.mode.name}; stopped {b.north() - n0:.1f} m after the freeze",
                "distance past B (m, negative = short of B)",
                round(past_b, 2),
                passed=v.mode is Mode.HOLD and past_b < 0.0 and "frozen" in b.daemon.reason,
                details={"seconds_to_hold_sim": None if hold_sim is None else round(hold_sim - onset_sim, 2)},
            )
        )
        # 2. A +50 m jump for 3 s, in a new mission from where it holds.
        start_n = b.north()
        await b.start((60.0, 0.0), lam=0.5, takeoff=False)
        await until(lambda: b.north() > start_n + 15.0, 30.0, "15 m flown")
        true_max = b.north()
        onset_wall, onset_sim = clock.now(), v.sim_s
        v.faults.jump_m, v.faults.corrupt_position = 50.0, "jump"
        await until(lambda: b.daemon.state is State.ABORTED, 5.0, "the daemon to end the mission")
        await until(lambda: v.mode is Mode.HOLD, 5.0, "PX4 Hold")
        hold_sim = b.sim_time_of_mode(Mode.HOLD, onset_wall)
        await asyncio.sleep(0)  # the fault keeps running while the vehicle holds
        await until(lambda: v.sim_s > onset_sim + 3.0, 10.0, "3 s of the jump")
        v.faults.corrupt_position = None
        await b.settle()
        await b.telemetry_true()
        true_max = max(true_max, b.north())
        log = read_flight_log(b.daemon.last_log_path)
        logged = [n for n in log["north_m"] if n is not None]
        adopted = sum(n > true_max + 5.0 for n in logged)
        results.append(
            FaultResult(
                "position jumps +50 m",
                "the false position is never adopted (not steered on, not logged as a position); Hold",
                f"{b.daemon.reason}; PX4 {v.mode.name}; {adopted} false positions in the log",
                "seconds to Hold (simulated)",
                None if hold_sim is None else round(hold_sim - onset_sim, 2),
                passed=v.mode is Mode.HOLD and adopted == 0 and "jumped" in b.daemon.reason,
            )
        )
        # 3. NaN for 1 s, then +500 m: Hold, a warning, rejected rows marked, no 500 m position.
        start_n = b.north()
        await b.start((60.0, 0.0), lam=0.5, takeoff=False)
        await until(lambda: b.north() > start_n + 10.0, 30.0, "10 m flown")
        onset_wall, onset_sim = clock.now(), v.sim_s
        v.faults.corrupt_position = "nan"
        await until(lambda: b.daemon.state is State.ABORTED, 5.0, "the daemon to end the mission")
        v.faults.jump_m, v.faults.corrupt_position = 500.0, "jump"
        await until(lambda: v.mode is Mode.HOLD, 5.0, "PX4 Hold")
        await until(lambda: v.sim_s > onset_sim + 2.0, 10.0, "2 s of bad telemetry")
        v.faults.corrupt_position = None
        warned = [f for f in b.log.named("telemetry.fault")]
        log = read_flight_log(b.daemon.last_log_path)
        marked = [i for i, e in enumerate(log["event"]) if isinstance(e, str) and e.startswith("telemetry rejected")]
        marked_with_position = sum(log["north_m"][i] is not None for i in marked)
        huge = sum(n is not None and n > 400.0 for n in log["north_m"])
        results.append(
            FaultResult(
                "NaN position, then a +500 m jump",
                "PX4 Hold, a warning naming the fault, rejected samples marked in the CSV without a position",
                f"{b.daemon.reason}; PX4 {v.mode.name}; {len(marked)} rows marked, {huge} rows at 500 m",
                "rejected rows marked in the CSV",
                len(marked),
                passed=v.mode is Mode.HOLD
                and bool(warned)
                and bool(marked)
                and marked_with_position == 0
                and huge == 0,
            )
        )
        results[-1].details["tracebacks"] = b.log.tracebacks
    return results


# --------------------------------------------------------------------------- λ at the ends


async def lambda_edges(tmp: Path) -> list[FaultResult]:
    """λ = 0 and 1 plan offline; λ changed to 1 mid-flight arrives without overshoot."""
    from rtdpd.cli import main

    results = []
    codes = {}
    for lam in ("0", "1"):
        out = tmp / f"plan-{lam}.json"
        with open(out, "w") as fh, contextlib.redirect_stdout(fh):
            codes[lam] = main(["plan", "--lambda", lam, "--distance", "250", "--json"])
    plans = {lam: json.loads((tmp / f"plan-{lam}.json").read_text()) for lam in codes if codes[lam] == 0}
    ordered = (
        len(plans) == 2
        and plans["0"]["time_s"] < plans["1"]["time_s"]
        and plans["0"]["energy_kj"] > plans["1"]["energy_kj"]
    )
    results.append(
        FaultResult(
            "rtdpd plan --lambda 0 / 1",
            "both exit 0; λ = 0 is faster and costs more energy than λ = 1",
            f"exit {codes}; "
            + ", ".join(f"λ={k}: {p['time_s']:.1f} s {p['energy_kj']:.2f} kJ" for k, p in plans.items()),
            "exit status of --lambda 1",
            codes["1"],
            passed=codes == {"0": 0, "1": 0} and ordered,
        )
    )
    async with Bench(tmp) as b:
        await b.start((80.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 15.0, 30.0, "15 m flown")
        reply = await b.request({"cmd": "mission.lambda", "lambda": 1.0})
        assert reply.get("ok"), reply
        top, past = 0.0, -math.inf

        def done() -> bool:
            nonlocal top, past
            top, past = max(top, b.speed()), max(past, b.north() - 80.0)
            return not b.daemon.sm.active

        await until(done, 60.0, "the mission to end")
        summary = b.daemon.last_summary or {}
        results.append(
            FaultResult(
                "λ changed to 1 mid-flight",
                "plans on (no failed sweep), never near top speed, arrives at B (past it by no more than the "
                "2 m this vehicle's final approach overshoots at any λ)",
                f"{summary.get('outcome')}; top speed {top:.1f} m/s; "
                f"{len(b.log.named('mission.plan_failed'))} failed sweeps",
                "distance past B (m)",
                round(past, 2),
                passed=summary.get("arrived") is True
                and past <= 2.0
                and top < 10.0
                and not b.log.named("mission.plan_failed"),
            )
        )
    return results


# --------------------------------------------------------------------------- the autopilot's word


async def takeovers(tmp: Path) -> list[FaultResult]:
    """A ground station switches PX4 to Hold; PX4's battery failsafe takes over: the daemon
    hands over at once and sends nothing more."""
    results = []
    # The daemon's own battery reserve would race PX4's failsafe on this 15 %/s drain (both end the
    # transport within a tick of each other); this row is about PX4's, so the reserve stays out of it.
    async with Bench(tmp, overrides={"battery": {"enabled": False}}) as b:
        v = b.vehicle
        await b.start((80.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 15.0, 30.0, "15 m flown")
        t_change = clock.now()
        change_sim = v.sim_s
        v.mode_change_from_gcs(Mode.HOLD)
        await until(lambda: b.daemon.state is State.HANDED_OVER, 5.0, "the daemon to hand over")
        await until(lambda: v.sim_s > change_sim + 5.0, 10.0, "5 s after the change")
        last_sp = v.setpoints[-1].sim_s if v.setpoints else change_sim
        late = [s for s in v.setpoints if s.sim_s > change_sim + 2.5]
        results.append(
            FaultResult(
                "a ground station switches PX4 to Hold mid-transport",
                "the daemon hands over (its own state), stops streaming within a heartbeat, PX4 stays in Hold",
                f"{b.daemon.state.value}: {b.daemon.reason}; last set-point {last_sp - change_sim:.2f} s after; "
                f"PX4 {v.mode.name}",
                "set-points PX4 received > 2.5 s after the change (two heartbeats)",
                len(late),
                passed=b.daemon.state is State.HANDED_OVER
                and not late
                and v.mode is Mode.HOLD
                and Mode.OFFBOARD not in b.modes_after(t_change),
            )
        )
        # PX4's battery failsafe: COM_LOW_BAT_ACT 3 (Return at critical, land at emergency).
        v.params["COM_LOW_BAT_ACT"].value = 3
        await b.start((80.0, 0.0), lam=0.5, takeoff=False)
        status = (await b.request({"cmd": "status"}))["status"]
        v.faults.battery_drain_per_s = 0.15
        t_drain = clock.now()
        await until(lambda: b.daemon.state is State.HANDED_OVER, 30.0, "the daemon to hand over to the failsafe")
        handover_sim = v.sim_s
        await until(lambda: v.mode in (Mode.RTL, Mode.LAND), 20.0, "PX4's Return")
        await until(lambda: v.sim_s > handover_sim + 8.0, 15.0, "8 s after the hand-over")
        late = [s for s in v.setpoints if s.sim_s > handover_sim + 1.5]
        v.faults.battery_drain_per_s = 0.0
        results.append(
            FaultResult(
                "PX4's battery failsafe (Hold, then Return) during a transport",
                "the daemon hands over at the failsafe's first mode change and never streams again; "
                "status shows the battery",
                f"{b.daemon.reason}; PX4 {v.mode.name}; battery in status: {status.get('battery_pct')} %",
                "set-points PX4 received > 1.5 s after the hand-over",
                len(late),
                passed=b.daemon.state is State.HANDED_OVER
                and not late
                and status.get("battery_pct") is not None
                and Mode.OFFBOARD not in b.modes_after(t_drain + 0.1)
                and v.mode in (Mode.RTL, Mode.LAND),
                details={"modes": [m.name for m in b.modes_after(t_drain)]},
            )
        )
    return results


async def link_drop_and_new_mission(tmp: Path) -> list[FaultResult]:
    """A 3 s link drop mid-transport: PX4's offboard-loss Land is left alone, a mission asked
    for during the drop is refused, the old mission never reaches PX4 again."""
    results = []
    async with Bench(tmp) as b:
        v = b.vehicle
        await b.start((100.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 15.0, 30.0, "15 m flown")
        v.drop_link(3.0)
        t_drop = clock.now()
        await until(lambda: b.daemon.state is State.ABORTED, 5.0, "the daemon to end the mission")
        refused = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [50, 0], "takeoff": False})
        await until(lambda: clock.now() > v.link.faults.down_until, 5.0, "the link to come back")
        t_back = clock.now()
        await until(lambda: b.daemon.status()["connected"], 5.0, "telemetry to resume")
        back_sim = v.sim_s
        await until(lambda: v.sim_s > back_sim + 5.0, 10.0, "5 s after the link came back")
        after = b.setpoints_after(t_back)
        modes = b.modes_after(t_drop)
        results.append(
            FaultResult(
                "3 s link drop mid-transport",
                "PX4's offboard-loss action (Land) is left alone: no Hold over it, no OFFBOARD again",
                f"{b.daemon.reason}; PX4 modes since the drop: {[m.name for m in modes]}",
                "set-points PX4 received after the link came back",
                len(after),
                passed=not after and Mode.OFFBOARD not in modes and Mode.HOLD not in modes[:1] and v.mode is Mode.LAND,
            )
        )
        later = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [50, 0], "takeoff": False})
        results.append(
            FaultResult(
                "a new mission started during a link drop",
                "refused (no telemetry); no second controller: nothing from the old mission after the link returns; "
                "a start while PX4 lands is refused too",
                f"during: {refused.get('error')}; after: {later.get('error')}",
                "missions accepted",
                int(bool(refused.get("ok"))) + int(bool(later.get("ok"))),
                passed=not refused.get("ok")
                and not later.get("ok")
                and not after
                and b.daemon.last_summary is not None,
            )
        )
    return results


async def packet_loss(tmp: Path, distance_m: float = 120.0) -> FaultResult:
    """50 % of the packets lost both ways (telemetry still ~15 Hz): the mission completes."""

    def lossy(v: TestVehicle) -> None:
        v.link.faults.drop_fraction = 0.5

    async with Bench(tmp, vehicle_setup=lossy) as b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [distance_m, 0], "takeoff": True})
        assert reply.get("ok"), reply
        await until(lambda: not b.daemon.sm.active and b.daemon.state is not State.CONNECTING, 40.0 + distance_m,
                    "the mission to end")  # fmt: skip
        summary = b.daemon.last_summary or {}
        n, e, _ = b.vehicle.position_ned
        miss = math.hypot(n - distance_m, e)
        return FaultResult(
            f"50 % packet loss both ways, {distance_m:g} m mission",
            "the mission completes at B; commands are retried, the link is judged by telemetry age",
            f"{summary.get('outcome')}; {len(b.log.named('link.retry'))} command retries, "
            f"{len(b.log.named('link.lost'))} link-lost events",
            "distance from B at the end (m)",
            round(miss, 2),
            passed=summary.get("arrived") is True and miss < 0.5,
        )


# --------------------------------------------------------------------------- restarts and signals


def _serve(config_file: Path) -> subprocess.Popen[bytes]:
    """``rtdpd serve`` in a process of its own; its stderr goes to a file beside the config
    (a pipe nobody reads would fill and stop the daemon)."""
    n = len(list(config_file.parent.glob("serve-*.log")))
    err = open(config_file.parent / f"serve-{n}.log", "wb")  # noqa: SIM115 - the child owns it
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtdpd", "serve", "--config", str(config_file)], stdout=subprocess.DEVNULL, stderr=err
    )
    err.close()
    proc.err_path = Path(err.name)  # type: ignore[attr-defined]
    return proc


async def _status(socket_path: str) -> dict[str, Any] | None:
    try:
        reply = await asyncio.to_thread(control.request, socket_path, {"cmd": "status"}, 2.0)
    except Exception:
        return None
    return reply.get("status") if reply.get("ok") else None


async def _wait_idle(socket_path: str, proc: subprocess.Popen[bytes], timeout_s: float = 30.0) -> None:
    try:
        await asyncio.to_thread(wait_status, socket_path, lambda s: s["state"] == "idle", "idle", timeout_s, [proc])
    except AssertionError as exc:
        err = proc.err_path.read_text(errors="replace")  # type: ignore[attr-defined]
        raise AssertionError(f"the daemon did not become idle ({exc}); {err[-2000:]}") from exc


async def _start_over(socket_path: str, north_m: float) -> None:
    """A mission with take-off, started on a daemon of another process."""
    start = {"cmd": "mission.start", "lambda": 0.5, "goal": [north_m, 0], "takeoff": True}
    reply = await asyncio.to_thread(control.request, socket_path, start)
    assert reply.get("ok"), reply


@contextlib.asynccontextmanager
async def _process(config_file: Path) -> AsyncIterator[subprocess.Popen[bytes]]:
    proc = _serve(config_file)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


async def sigkill_restart(tmp: Path) -> FaultResult:
    """SIGKILL mid-transport, restarted 2 s later as systemd would: PX4's Land goes on."""
    port = free_udp_port()
    cfg = bench_config(tmp, port)
    config_file = write_config(tmp, cfg)
    with new_vehicle(cfg, port) as v:
        v.params["MPC_LAND_SPEED"].value = 1.5  # PX4 allows up to MPC_Z_VEL_MAX_DN: a shorter wait to disarm
        async with _process(config_file) as first:
            await _wait_idle(cfg.service.socket_path, first)
            await _start_over(cfg.service.socket_path, 40.0)
            await until(lambda: v.mode is Mode.OFFBOARD and v.position_ned[0] > 10.0, 40.0, "the transport")
            first.send_signal(signal.SIGKILL)
            killed_wall, killed_sim = clock.now(), v.sim_s
        await until(lambda: v.mode is not Mode.OFFBOARD, 5.0, "PX4's offboard-loss action")
        land_sim = v.sim_s - killed_sim
        await until(lambda: v.sim_s > killed_sim + 2.0, 5.0, "2 s after the kill")
        async with _process(config_file) as second:
            await _wait_idle(cfg.service.socket_path, second)
            await until(lambda: not v.armed, 40.0, "PX4 to land and disarm")
            # (PX4's own switch on disarming, back to the last user mode, is not the daemon's doing)
            modes = [c.mode for c in v.mode_log if c.wall_s > killed_wall and not c.reason.startswith("disarmed")]
        logs = list(Path(cfg.service.log_dir).glob("*.csv"))
        rows = len(read_flight_log(logs[0])["t_s"]) if logs else 0
    return FaultResult(
        "daemon SIGKILLed mid-transport, restarted 2 s later",
        "PX4's offboard-loss Land within COM_OF_LOSS_T; the new daemon leaves it alone; the vehicle lands; "
        "the killed daemon's log is readable",
        f"modes after the kill: {[m.name for m in modes]}; {rows} log rows",
        "seconds from the kill to PX4's Land (simulated)",
        round(land_sim, 2),
        passed=modes[:1] == [Mode.LAND] and Mode.HOLD not in modes[:-1] and Mode.OFFBOARD not in modes and rows > 10,
    )


async def sigterm(tmp: Path) -> list[FaultResult]:
    """SIGTERM while connecting (no autopilot) and during take-off."""
    results = []
    port = free_udp_port()
    cfg = bench_config(tmp, port)
    config_file = write_config(tmp, cfg)
    async with _process(config_file) as proc:
        await until(lambda: Path(cfg.service.socket_path).exists(), 20.0, "the control socket")
        status = await _status(cfg.service.socket_path)
        t0 = clock.now()
        proc.send_signal(signal.SIGTERM)
        code = await asyncio.to_thread(proc.wait, 10)
        seconds = clock.now() - t0
    results.append(
        FaultResult(
            "SIGTERM while serve waits for the autopilot",
            "exit 0 within 2 s",
            f"state before: {None if status is None else status.get('state')}; exit {code}",
            "seconds to exit (wall, this machine)",
            round(seconds, 2),
            passed=code == 0,
        )
    )
    with new_vehicle(cfg, port) as v:
        async with _process(config_file) as proc:
            await _wait_idle(cfg.service.socket_path, proc)
            await _start_over(cfg.service.socket_path, 50.0)
            await until(lambda: v.mode is Mode.TAKEOFF and v.position_ned[2] < -1.0, 20.0, "the take-off")
            t0 = clock.now()
            proc.send_signal(signal.SIGTERM)
            code = await asyncio.to_thread(proc.wait, 10)
            seconds = clock.now() - t0
        summaries = [json.loads(p.read_text()) for p in Path(cfg.service.log_dir).glob("*.json")]
        await until(lambda: v.mode is not Mode.TAKEOFF, 5.0, "the take-off to stop")
    outcome = summaries[0].get("outcome", "") if summaries else None
    results.append(
        FaultResult(
            "SIGTERM during take-off",
            "exit 0 within 2 s, PX4 holds where it climbs, a summary for the mission",
            f"exit {code}; PX4 {v.mode.name}; summary: {outcome}",
            "seconds to exit (wall, this machine)",
            round(seconds, 2),
            passed=code == 0 and v.mode is Mode.HOLD and bool(summaries) and "stopping" in (outcome or ""),
        )
    )
    return results


async def second_serve(tmp: Path) -> FaultResult:
    """A second serve on the same config refuses, and the first stays in charge."""
    async with Bench(tmp) as b:
        modes_before = len(b.vehicle.mode_log)
        config_file = write_config(tmp, b.cfg)
        proc = await asyncio.to_thread(
            subprocess.run,
            [sys.executable, "-m", "rtdpd", "serve", "--config", str(config_file)],
            capture_output=True,
            timeout=30,
        )
        status = await b.request({"cmd": "status"})
        err = proc.stderr.decode().strip().splitlines()
        return FaultResult(
            "a second serve on the same config",
            "refuses to start and says why; the first daemon still answers; the vehicle is not commanded",
            f"exit {proc.returncode}: {err[-1] if err else ''}; first daemon: {status['status']['state']}",
            "exit status of the second serve",
            proc.returncode,
            passed=proc.returncode != 0
            and "another" in (err[-1] if err else "")
            and status["ok"]
            and len(b.vehicle.mode_log) == modes_before
            and "Traceback" not in proc.stderr.decode(),
        )


# --------------------------------------------------------------------------- the control socket


async def control_flood(tmp: Path, connections: int = 1000) -> list[FaultResult]:
    """Idle connections, hostile requests, and a start whose client has gone."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = min(hard, max(soft, connections + 512))
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
    results = []
    async with Bench(tmp) as b:
        socks = []
        try:
            for _ in range(connections):
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.setblocking(False)
                with contextlib.suppress(BlockingIOError, OSError):
                    s.connect(b.socket)
                socks.append(s)
            status = await b.request({"cmd": "status"})
            abort = await b.request({"cmd": "mission.abort"})
        finally:
            for s in socks:
                s.close()
        results.append(
            FaultResult(
                f"{connections} idle connections to the control socket",
                "status and abort answered for the pilot; no traceback",
                f"status ok {status.get('ok')}, abort ok {abort.get('ok')}; {b.log.tracebacks} tracebacks",
                "tracebacks",
                b.log.tracebacks,
                passed=bool(status.get("ok")) and bool(abort.get("ok")) and b.log.tracebacks == 0,
            )
        )
        hostile = [
            b"[" * 3000 + b"]" * 3000,
            b'{"cmd": "mission.start", "lambda": ' + b"9" * 401 + b', "goal": [1, 0]}',
            b'{"cmd": ["status"]}',
            b'{"cmd": {"a": 1}}',
            b'{"cmd": "mission.start", "lambda": NaN, "goal": [1, 0]}',
            b"\xff\xfe\x00garbage",
            b'{"cmd": "mission.goal", "goal": [1e400, 0]}',
            b'{"cmd": "status"' + b" " * 5000 + b"}",
            b'{"cmd": "mission.start", "goal": {"n": 1}}',
        ]
        replies = []
        for raw in hostile:
            replies.append(await asyncio.to_thread(_raw_request, b.socket, raw))
        answered = sum(r is not None and r.get("ok") is False for r in replies)
        alive = (await b.request({"cmd": "status"})).get("ok")
        results.append(
            FaultResult(
                "hostile socket requests (3000-deep JSON, 401-digit number, cmd as a list, NaN, bad bytes, ...)",
                "each answered {ok: false, error} naming the problem; no traceback; the daemon answers after",
                f"{answered}/{len(hostile)} answered ok:false; status after: {alive}; {b.log.tracebacks} tracebacks",
                "tracebacks",
                b.log.tracebacks,
                passed=answered == len(hostile)
                and bool(alive)
                and b.log.tracebacks == 0
                and b.daemon.state is State.IDLE,
                details={"replies": replies},
            )
        )
        # A mission start whose client gave up before the daemon read it is not executed.
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(b.socket)
        s.sendall(b'{"cmd": "mission.start", "lambda": 0.5, "goal": [20, 0], "takeoff": true}\n')
        s.close()
        await asyncio.sleep(0)  # not a synchronisation: the assertion below is on the outcome
        await until(lambda: b.server.connections == 0, 5.0, "the closed connection to be seen")
        results.append(
            FaultResult(
                "a mission start whose client has already gone",
                "not executed: the vehicle stays on the ground",
                f"daemon {b.daemon.state.value}; vehicle armed {b.vehicle.armed}",
                "missions started",
                int(b.daemon.run is not None),
                passed=b.daemon.run is None and not b.vehicle.armed,
            )
        )
        # --release-at-goal without a gripper.
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [20, 0], "takeoff": True,
                                 "release_at_goal": True})  # fmt: skip
        results.append(
            FaultResult(
                "--release-at-goal with gripper.backend: none",
                "refused at start, saying what to configure",
                str(reply.get("error")),
                "missions started",
                int(bool(reply.get("ok"))),
                passed=not reply.get("ok") and "gripper" in str(reply.get("error")) and not b.vehicle.armed,
            )
        )
    return results


def _raw_request(path: str, raw: bytes) -> dict[str, Any] | None:
    try:
        return control.exchange(path, raw + b"\n")
    except ControlError:
        return None


# --------------------------------------------------------------------------- files and devices


def hostile_config_files(tmp: Path) -> list[Path]:
    files = []

    def put(name: str, data: bytes) -> None:
        p = tmp / name
        p.write_bytes(data)
        files.append(p)

    put("latin1.yaml", "airframe:\n  name: caf\xe9\n".encode("latin-1"))
    put("huge-int.yaml", b"planner:\n  horizon_stages: " + b"9" * 4000 + b"\n")
    put("deep.yaml", b"a: " + b"[" * 5000 + b"]" * 5000 + b"\n")
    bomb = b"a: &a [x,x,x,x,x,x,x,x,x]\n" + b"".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{','.join(['*' + chr(97 + i)] * 9)}]\n".encode() for i in range(8)
    )
    put("alias-bomb.yaml", bomb)
    put("tags.yaml", b"airframe: !!python/object/apply:os.system ['true']\n")
    put("binary.yaml", b"airframe:\n  name: !!binary aGVsbG8=\n")
    put("loss-hold.yaml", b"link:\n  safe_offboard_loss_actions: [5]\n")
    put("norms.yaml", b"planner:\n  energy_norm_j: 500\n")
    fifo = tmp / "fifo.yaml"
    os.mkfifo(fifo)
    files.append(fifo)
    files.append(Path("/dev/zero"))
    files.append(tmp)
    return files


async def config_files(tmp: Path) -> FaultResult:
    """Bad config files through ``plan`` and ``serve``: exit 2, one line, bounded."""
    bad = []
    worst = 0.0
    for path in hostile_config_files(tmp):
        for cmd in (["plan", "--distance", "20"], ["serve"]):
            t0 = clock.now()
            proc = await asyncio.to_thread(
                subprocess.run,
                [sys.executable, "-m", "rtdpd", *cmd, "--config", str(path)],
                capture_output=True,
                timeout=60,
            )
            worst = max(worst, clock.now() - t0)
            lines = proc.stderr.decode(errors="replace").strip().splitlines()
            if proc.returncode != 2 or len(lines) != 1 or b"Traceback" in proc.stderr:
                bad.append(f"{cmd[0]} {path.name}: exit {proc.returncode}, {len(lines)} lines")
    return FaultResult(
        "config files: non-UTF-8, /dev/zero, a FIFO, a directory, 4000-digit integer, deep nesting, alias bomb, "
        "tags, Hold as the offboard-loss action, half a normaliser pair",
        "plan and serve: exit 2 with one line each, in bounded time and memory",
        "; ".join(bad) or "all refused with one line",
        "slowest refusal (s, wall, includes Python start-up)",
        round(worst, 2),
        passed=not bad,
    )


class FullDisk:
    """A flight-log file on a disk that fills after ``room`` bytes (ENOSPC from then on): a small
    file system (24 KB) or one that fills mid-flight; shared by the rows and tests that need one."""

    def __init__(self, path: str, room: int) -> None:
        self._fh = open(path, "xb", buffering=0)  # noqa: SIM115 - owned by the flight log
        self._room = room

    def write(self, data: bytes) -> int:
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self._room -= len(data)
        return self._fh.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fh, name)


async def disk_full_and_failed_release(tmp: Path) -> list[FaultResult]:
    import rtdpd.service.daemon as daemon_module
    from rtdpd.io.flightlog import FlightLog

    results = []
    real = daemon_module.FlightLog

    def small_disk(directory: Any, name: str, **kw: Any) -> FlightLog:
        return real(directory, name, opener=lambda p, mode, buffering=0: FullDisk(p, 4000), **kw)

    daemon_module.FlightLog = small_disk  # type: ignore[misc,assignment]
    try:
        async with Bench(tmp / "disk", overrides={"gripper": {"backend": "virtual"}}) as b:
            await b.start((30.0, 0.0), lam=0.5)
            await until(lambda: b.daemon.log_error is not None, 20.0, "the log to fail")
            status = (await b.request({"cmd": "status"}))["status"]
            await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
            s = b.daemon.last_summary or {}
            path = Path(b.daemon.last_log_path).with_suffix(".json")
            await until(path.exists, 10.0, "the summary file")
            summary_file = json.loads(path.read_text())
            warned = b.log.named("flightlog.write_failed")
            results.append(
                FaultResult(
                    "flight-log disk full",
                    "the flight goes on; a warning in the journal and in status at once; the summary says how "
                    "many rows were lost",
                    f"{s.get('outcome')}; status log_error: {status.get('log_error')!r}; "
                    f"rows lost {summary_file.get('log_rows_lost')}",
                    "rows lost",
                    summary_file.get("log_rows_lost"),
                    passed=s.get("arrived") is True
                    and bool(warned)
                    and bool(status.get("log_error"))
                    and (summary_file.get("log_rows_lost") or 0) > 0,
                )
            )
    finally:
        daemon_module.FlightLog = real  # type: ignore[misc]
    async with Bench(tmp / "grip", overrides={"gripper": {"backend": "virtual"}}) as b:
        b.daemon.gripper.fail_next("magnet stuck")
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [25, 0], "takeoff": True,
                                 "release_at_goal": True})  # fmt: skip
        assert reply.get("ok"), reply
        await until(lambda: not b.daemon.sm.active and b.daemon.run is not None, 60.0, "the mission to end")
        await until(lambda: b.daemon.last_summary is not None, 5.0, "the summary")
        s = b.daemon.last_summary or {}
        n, e, _ = b.vehicle.position_ned
        failed = [f for e_, f in b.log.at_least("error") if e_ == "gripper.release_failed"]
        results.append(
            FaultResult(
                "a release that fails at B",
                "a summary saying arrived, not released; the vehicle holds at B with the payload",
                f"{s.get('outcome')}; PX4 {b.vehicle.mode.name} {math.hypot(n - 25.0, e):.2f} m from B",
                "released",
                str(s.get("released")),
                passed="arrived, not released" in str(s.get("outcome"))
                and s.get("released") is False
                and len(failed) == 1
                and "magnet stuck" in str(failed[0].get("error"))
                and failed[0].get("backend") == "virtual"
                and b.vehicle.mode is Mode.HOLD
                and math.hypot(n - 25.0, e) < 1.0,
            )
        )
    return results


# --------------------------------------------------------------------------- the watchdog


def hang_after(calls: int, release: Any) -> Callable[..., Any]:
    """A plan function that hangs on call ``calls + 1`` until ``release`` is set."""
    from rtdpd.planner import Planner

    planner = Planner.from_config(paper_config())
    count = {"n": 0}

    def plan(v0: float, remaining: float, lam: float, env: Any) -> Any:
        count["n"] += 1
        if count["n"] > calls:
            release.wait(30.0)
        return planner.replan(v0, remaining, lam, env)

    return plan


async def planner_hang(tmp: Path) -> FaultResult:
    import threading

    release = threading.Event()
    try:
        async with Bench(tmp, plan_fn=hang_after(5, release)) as b:  # the 6th plan: early in the transport
            v = b.vehicle
            reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [60, 0], "takeoff": True})
            assert reply.get("ok"), reply
            await until(lambda: b.daemon.state in (State.TRANSPORT, State.FINAL), 40.0, "the transport")
            await until(lambda: (b.daemon._busy_since is not None and not b.daemon.sm.active) or v.mode is Mode.HOLD,
                        30.0, "PX4 Hold")  # fmt: skip
            await until(lambda: v.mode is Mode.HOLD, 10.0, "PX4 Hold")
            hung_planner = not release.is_set()
            t0 = clock.now()
        closed_s = clock.now() - t0
    finally:
        release.set()
    return FaultResult(
        "the planner hangs mid-transport",
        "the watchdog commands Hold and the mission ends; shutdown does not wait for the hung thread",
        f"{b.daemon.reason}; PX4 {v.mode.name}; daemon closed {closed_s:.2f} s after; "
        f"planner still hung then: {hung_planner}",
        "watchdog firings",
        len(b.log.named("watchdog.fired")),
        passed=v.mode is Mode.HOLD
        and "planner stalled" in b.daemon.reason
        and len(b.log.named("watchdog.fired")) == 1
        and "watchdog.fired" in [e for e, _ in b.log.at_least("warning")],  # journalctl -p warning shows it
    )


# --------------------------------------------------------------------------- the matrix

Scenario = Callable[[Path], Awaitable[FaultResult | list[FaultResult]]]

#: Rows that cannot fly in simulated time: a daemon in another process (signals, restarts, a second
#: serve), the control socket itself, or the watchdog thread catching a hung planner. Every other
#: row flies the same code through the virtual link (tests/support/bench.py).
REALTIME_ONLY = frozenset({"sigkill", "sigterm", "second_serve", "control", "planner_hang"})

SCENARIOS: dict[str, Scenario] = {
    "telemetry": telemetry_faults,
    "lambda": lambda_edges,
    "takeover": takeovers,
    "link_drop": link_drop_and_new_mission,
    "packet_loss": packet_loss,
    "sigkill": sigkill_restart,
    "sigterm": sigterm,
    "second_serve": second_serve,
    "control": control_flood,
    "config": config_files,
    "disk_and_gripper": disk_full_and_failed_release,
    "planner_hang": planner_hang,
}


async def run_scenario(name: str, tmp: Path | None = None) -> list[FaultResult]:
    with tempfile.TemporaryDirectory(prefix=f"rtdpd-fault-{name}-") as scratch:
        out = await SCENARIOS[name](tmp or Path(scratch))
    return out if isinstance(out, list) else [out]
