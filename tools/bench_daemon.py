#!/usr/bin/env python3
"""Daemon benchmark: whole missions (250 m at 20 Hz by default) through the real MAVSDK and the
test vehicle, optionally on a computer loaded by CPU-bound processes the bench starts itself.

The test vehicle runs in a process of its own, as PX4 runs on hardware of its own; it records
when each SET_POSITION_TARGET_LOCAL_NED arrives (MAVSDK's automatic 20 Hz re-sends included:
that is what PX4 sees). On the daemon's side the figures are its own sends (the sender thread,
repeats of the newest set-point included) and, separately, the set-point loop's posts of fresh
set-points. ``--hogs N`` starts N busy-loop processes (nice 0, in the bench's session, each
ending by itself after ``--hog-limit`` s even if the bench dies) before the first flight and
stops them after the last. The daemon is scheduled as systemd/rtdpd.service schedules it
(``CPUSchedulingPolicy``/``Priority``, ``Nice``; where this user may), or by ``--daemon-policy``
and ``--daemon-nice``, or left as launched (``--as-launched``, how the daemon ran before the unit
set a policy). Threads created after inherit it; the hogs are started before, and the vehicle
sets its own (``--vehicle-nice``, ``--vehicle-policy``).

Per flight and overall: set-point gap max / p99 / median (ms) on the daemon's side and on the
vehicle's, the loop's largest gap, repeats, the sender thread's priority, and the outcome
(``aborted`` is every flight that did not end "arrived"), plus the load average seen and the
CPU time a hypervisor stole from this machine meanwhile.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rtdpd.config import Config, replace_in

HOG = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


def gap_figures(times: list[float]) -> dict[str, Any]:
    gaps = sorted((b - a) * 1000.0 for a, b in itertools.pairwise(times))
    return _stats(gaps) | {"n": len(times)}


def _stats(gaps: list[float]) -> dict[str, Any]:
    if not gaps:
        return {"gap_ms_max": None, "gap_ms_p99": None, "gap_ms_median": None}
    gaps = sorted(gaps)
    p99 = gaps[min(len(gaps) - 1, math.ceil(0.99 * len(gaps)) - 1)]
    return {
        "gap_ms_max": round(gaps[-1], 2),
        "gap_ms_p99": round(p99, 2),
        "gap_ms_median": round(statistics.median(gaps), 2),
    }


def _gaps(times: list[float]) -> list[float]:
    return [(b - a) * 1000.0 for a, b in itertools.pairwise(times)]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------- the vehicle's process


def set_policy(spec: str | None, nice: int | None) -> str:
    """This thread's (and so its later threads' and children's) policy ``other`` or ``rr:PRIO``
    and nice; what it got."""
    got = []
    if spec is not None:
        name, _, prio = spec.partition(":")
        policy = os.SCHED_RR if name == "rr" else os.SCHED_FIFO if name == "fifo" else os.SCHED_OTHER
        try:
            os.sched_setscheduler(0, policy, os.sched_param(int(prio or 0) if policy != os.SCHED_OTHER else 0))
            got.append(spec)
        except OSError as exc:
            got.append(f"{spec} refused ({exc.strerror})")
    if nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
            got.append(f"nice {nice}")
        except OSError as exc:
            got.append(f"nice {nice} refused ({exc.strerror})")
    return ", ".join(got) or "unchanged"


UNIT = Path(__file__).resolve().parents[1] / "systemd" / "rtdpd.service"


def unit_scheduling() -> tuple[str | None, int | None]:
    """The unit's CPUSchedulingPolicy/Priority (as ``rr:10``) and Nice=, as systemd would apply them."""
    values: dict[str, str] = {}
    for raw in UNIT.read_text().splitlines():
        key, sep, value = raw.strip().partition("=")
        if sep and not raw.lstrip().startswith("#"):
            values[key.strip()] = value.strip()
    policy = values.get("CPUSchedulingPolicy")
    if policy in ("rr", "fifo"):
        policy = f"{policy}:{values.get('CPUSchedulingPriority', '1')}"
    nice = values.get("Nice")
    return policy, int(nice) if nice else None


def vehicle_child(port: int, out: str, nice: int | None, policy: str | None) -> int:
    """The test vehicle on ``port`` until SIGTERM; then the set-points' arrival times into ``out``."""
    from rtdpd.sim.vehicle import TestVehicle

    set_policy(policy or "other", nice)  # never the daemon's policy, inherited by fork: only what was asked
    done = False

    def stop(*_: Any) -> None:
        nonlocal done
        done = True

    signal.signal(signal.SIGTERM, stop)
    vehicle = TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=1.0, report_current=True)
    vehicle.params["COM_OBL_RC_ACT"].value = 4  # Land: the daemon refuses PX4's default (hover)
    vehicle.start()
    try:
        while not done:
            time.sleep(0.1)
    finally:
        vehicle.stop()
        Path(out).write_text(json.dumps([s.wall_s for s in vehicle.setpoints]))
    return 0


# --------------------------------------------------------------------------- one flight


async def fly(cfg: Config, lam: float, distance_m: float, tmp: Path, vehicle: list[str]) -> dict[str, Any]:
    from rtdpd.service.control import ControlServer, handle_request
    from rtdpd.service.daemon import Daemon, State
    from rtdpd.service.state import READY

    port = _free_port()
    out = tmp / f"vehicle-{port}.json"
    cmd = [sys.executable, __file__, "--vehicle-child", str(port), str(out)]
    child = subprocess.Popen([*cmd, *vehicle])
    cfg = replace_in(cfg, "link", url=f"udpin://127.0.0.1:{port}", health_timeout_s=30.0)
    cfg = replace_in(cfg, "service", socket_path=str(tmp / f"rtdpd-{port}.sock"), log_dir=str(tmp))
    daemon = Daemon(cfg, log=lambda *a, **k: None)
    streams: list[Any] = []
    open_stream = daemon.link.open_stream

    def capture(*a: Any, **k: Any) -> Any:
        streams.append(open_stream(*a, **k))
        return streams[-1]

    daemon.link.open_stream = capture  # type: ignore[method-assign]
    server = ControlServer(daemon, cfg.service.socket_path, log=lambda *a, **k: None)
    error = None
    try:
        await daemon.start()
        await server.start()
        req = {"cmd": "mission.start", "lambda": lam, "goal": [distance_m, 0], "takeoff": True,
               "alt": cfg.service.takeoff_altitude_m, "land": True}  # fmt: skip
        reply = await handle_request(daemon, json.dumps(req).encode())
        if not reply["ok"]:
            raise RuntimeError(f"refused: {reply['error']}")
        deadline = time.monotonic() + 120.0 + 3.0 * distance_m
        while daemon.state not in READY and time.monotonic() < deadline:
            await asyncio.sleep(0.2)
        if daemon.state is not State.IDLE:
            error = f"ended {daemon.state.value}: {daemon.reason}"
        deadline = time.monotonic() + 60.0
        while (daemon.link.snapshot().armed or daemon.logging_landing) and time.monotonic() < deadline:
            await asyncio.sleep(0.2)
    except Exception as exc:  # a flight that fails is a figure of the benchmark, not its end
        error = f"{type(exc).__name__}: {exc}"
    finally:
        await server.close()
        await daemon.close()
        child.terminate()
        try:
            child.wait(10.0)
        except subprocess.TimeoutExpired:
            child.kill()
    received = json.loads(out.read_text()) if out.exists() else []
    return _flight_result(daemon.last_summary or {}, streams, received, error)


def _flight_result(summary: dict[str, Any], streams: list[Any], received: list[float], error: str | None) -> Any:
    sends = [t for s in streams for t in s.send_times]
    posts = [t for s in streams for t in getattr(s, "post_times", [])]  # (before the sender's own clock: none)
    window = [t for t in received if sends and sends[0] <= t <= sends[-1]]  # while the daemon streamed
    outcome = summary.get("outcome", "unknown")
    return {
        "outcome": outcome if error is None else f"{outcome} ({error})",
        "aborted": error is not None or outcome != "arrived",
        "daemon": gap_figures(sends) | {"repeats": sum(getattr(s, "repeats", 0) for s in streams)},
        "loop": gap_figures(posts),
        "vehicle": gap_figures(window),
        "sender_priority": [getattr(getattr(s, "priority", None), "got", None) for s in streams],
        "sender_refused": [getattr(getattr(s, "priority", None), "refused", None) for s in streams],
        "mission_time_s": summary.get("time_s"),
        "remaining_m": summary.get("remaining_m"),
        "replan_latency_ms_max": summary.get("replan_latency_ms_max"),
        "_gaps": {"daemon": _gaps(sends), "loop": _gaps(posts), "vehicle": _gaps(window)},
    }


# --------------------------------------------------------------------------- the bench


class Hogs:
    """N CPU-bound processes, each ending by itself after ``limit_s`` even if nobody stops it."""

    def __init__(self, n: int, limit_s: float) -> None:
        self.procs = [subprocess.Popen([sys.executable, "-c", HOG, str(limit_s)]) for _ in range(n)]

    def stop(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs from /proc/stat: time a hypervisor gave this VM's CPUs
    to others is lost to every priority inside it; (0, 0) where unknown."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def run(args: argparse.Namespace) -> dict[str, Any]:
    load0 = os.getloadavg()
    steal0, total0 = cpu_ticks()
    hogs = Hogs(args.hogs, args.hog_limit)
    flights: list[dict[str, Any]] = []
    vehicle = [*(["--vehicle-nice", str(args.vehicle_nice)] if args.vehicle_nice is not None else []),
               *(["--vehicle-policy", args.vehicle_policy] if args.vehicle_policy else [])]  # fmt: skip
    try:
        daemon_sched = set_policy(args.daemon_policy, args.daemon_nice)  # before the daemon's threads exist
        with tempfile.TemporaryDirectory(prefix="rtdpd-bench-") as tmp:
            for _ in range(args.flights):
                flights.append(asyncio.run(fly(Config(), args.lam, args.distance, Path(tmp), vehicle)))
                flights[-1]["loadavg_1min"] = round(os.getloadavg()[0], 2)
    finally:
        hogs.stop()
    overall = {
        side: _stats([g for f in flights for g in f["_gaps"][side]]) for side in ("daemon", "loop", "vehicle")
    }
    for f in flights:
        del f["_gaps"]
    steal1, total1 = cpu_ticks()
    steal = round(100.0 * (steal1 - steal0) / (total1 - total0), 1) if total1 > total0 else None
    return {
        "hogs": args.hogs,
        "flights": len(flights),
        "aborts": sum(f["aborted"] for f in flights),
        "daemon_sched": daemon_sched,
        "vehicle_sched": " ".join(vehicle) or "unchanged",
        "setpoint_gap_ms_max": overall["daemon"]["gap_ms_max"],
        "setpoint_gap_ms_p99": overall["daemon"]["gap_ms_p99"],
        "setpoint_gap_ms_median": overall["daemon"]["gap_ms_median"],
        "vehicle_gap_ms_max": overall["vehicle"]["gap_ms_max"],
        "vehicle_gap_ms_p99": overall["vehicle"]["gap_ms_p99"],
        "loop_gap_ms_max": overall["loop"]["gap_ms_max"],
        "loop_gap_ms_p99": overall["loop"]["gap_ms_p99"],
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
        "cpu_steal_percent": steal,
        "per_flight": flights,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--distance", type=float, default=250.0)
    ap.add_argument("--lambda", dest="lam", type=float, default=0.7)
    ap.add_argument("--hogs", type=int, default=0, help="CPU-bound busy-loop processes during the flights")
    ap.add_argument("--flights", type=int, default=1)
    ap.add_argument("--hog-limit", type=float, default=None, help="s each hog lives at most (default: 150 s/flight)")
    ap.add_argument("--daemon-nice", type=int, default=None, help="the daemon's nice (default: the unit's Nice=)")
    ap.add_argument("--daemon-policy", help="the daemon's process policy: other, rr:PRIO or fifo:PRIO (default: "
                    "the unit's CPUSchedulingPolicy/Priority)")
    ap.add_argument("--as-launched", action="store_true", help="leave the daemon's scheduling as this process has it")
    ap.add_argument("--vehicle-nice", type=int, default=None, help="the test vehicle's nice (it stands for PX4)")
    ap.add_argument("--vehicle-policy", help="the test vehicle's policy (other, rr:PRIO): PX4 has hardware of its own")
    ap.add_argument("--vehicle-child", nargs=2, metavar=("PORT", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.vehicle_child:
        return vehicle_child(int(args.vehicle_child[0]), args.vehicle_child[1], args.vehicle_nice, args.vehicle_policy)
    if not (0 <= args.hogs <= 64 and 1 <= args.flights <= 100):
        ap.error("--hogs must be 0..64 and --flights 1..100")
    if not args.as_launched:  # schedule the daemon as systemd/rtdpd.service does, unless told otherwise
        policy, nice = unit_scheduling()
        args.daemon_policy = args.daemon_policy or policy
        args.daemon_nice = nice if args.daemon_nice is None else args.daemon_nice
    if args.hog_limit is None:
        args.hog_limit = 150.0 * args.flights
    result = run(args)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            if k != "per_flight":
                print(f"{k:>24}: {v}")
        for i, f in enumerate(result["per_flight"], 1):
            d, v = f["daemon"], f["vehicle"]
            print(f"flight {i}: {f['outcome']}; daemon gap max {d['gap_ms_max']} p99 {d['gap_ms_p99']} "
                  f"median {d['gap_ms_median']} ms ({d['repeats']} repeats); vehicle max {v['gap_ms_max']} "
                  f"p99 {v['gap_ms_p99']}; loop max {f['loop']['gap_ms_max']}; {f['sender_priority']}")  # fmt: skip
    return 1 if result["aborts"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
