"""The ``rtdpd`` command line.

Every bad flag or config value ends the command with exit status 2 and one line on
standard error that names the flag or key; a plan the airframe cannot fly ends with 1.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from rtdpd import __version__
from rtdpd.config import Config, bundled_airframes, config_source, load_config, replace_in
from rtdpd.errors import ConfigError, PlanInfeasible, RtdpdError, UsageError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line (no usage dump) and exit 2."""

    def error(self, message: str) -> NoReturn:
        # "argument --lambda: --lambda must be ..." -> "--lambda must be ..."
        match = re.match(r"argument (\S+): (.*)", message)
        if match and match.group(2).startswith(match.group(1).split("/")[0]):
            message = match.group(2)
        raise UsageError(message)


def _number(
    flag: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False
) -> Callable[[str], float]:
    """An argparse type: a finite number within a range, with an error naming the flag."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{flag} must be a finite number, got {text!r}")
        below = lo is not None and (value <= lo if lo_open else value < lo)
        above = hi is not None and value > hi
        if below or above:
            left = "(" if lo_open else "["
            raise argparse.ArgumentTypeError(f"{flag} must be within {left}{lo}, {hi}], got {text}")
        return value

    parse.__name__ = flag  # argparse shows the type's name in some messages
    return parse


def _integer(flag: str, lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{flag} must be within [{lo}, {hi}], got {text}")
        return value

    return parse


# --------------------------------------------------------------------------- configuration

_DEFAULT_CONFIG_HELP = "YAML configuration (default: the embedded DJI F550)"


def _add_config_options(p: argparse.ArgumentParser, config_help: str = _DEFAULT_CONFIG_HELP) -> None:
    """--config and --airframe, the same on every command that flies or plans."""
    p.add_argument("--config", metavar="F", help=config_help)
    p.add_argument(
        "--airframe",
        metavar="NAME|PATH",
        help=f"airframe laid over the configuration: a bundled one ({', '.join(bundled_airframes())}) "
        "or an airframe YAML file (config/airframes/)",
    )


def _load(args: argparse.Namespace) -> Config:
    return load_config(args.config, airframe=args.airframe)


def _source(args: argparse.Namespace) -> str | None:
    return config_source(args.config, args.airframe)


# --------------------------------------------------------------------------- plan


def _add_plan(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "plan",
        help="fly the receding-horizon planner over a journey on its reduced model",
        description="Replan at every interval on the planner's own model and print the velocity profile.",
    )
    p.add_argument(
        "--lambda",
        dest="lam",
        type=_number("--lambda", 0.0, 1.0),
        help="energy/time weight λ in [0, 1] (default: planner.default_lambda)",
    )
    p.add_argument(
        "--distance",
        type=_number("--distance", 0.0, 100_000.0, lo_open=True),
        default=250.0,
        help="journey length in m (default 250)",
    )
    p.add_argument("--interval", type=_number("--interval", 0.01, 100.0), help="distance interval Δx in m")
    p.add_argument("--horizon", type=_integer("--horizon", 1, 200), help="stages per horizon")
    p.add_argument("--dv", type=_number("--dv", 0.01, 5.0), help="velocity interval Δv in m/s")
    p.add_argument("--vmax", type=_number("--vmax", 0.0, 40.0, lo_open=True), help="largest planned speed in m/s")
    _add_config_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="draw the velocity profile")
    p.add_argument("--sweep-plot", metavar="PNG", help="draw one sweep's search space (Figure 4)")
    p.add_argument(
        "--initial-speed",
        type=_number("--initial-speed", 0.0, 40.0),
        default=0.0,
        help="start speed of --sweep-plot in m/s (default 0)",
    )
    p.set_defaults(run=_run_plan)


def _validated(cfg: Config, source: str | None) -> Config:
    """The shared check of ``plan``, ``simulate`` and ``serve`` (rtdpd.planner.validate_config),
    so the three accept and refuse the same files; its errors name the file they came from."""
    from rtdpd.planner import validate_config

    try:
        return validate_config(cfg)
    except ConfigError as exc:
        if source is not None and exc.source is None:
            raise ConfigError(exc.path, exc.problem, source) from None
        raise
    except PlanInfeasible as exc:  # an airframe that cannot start any journey: exit 1, as plan always did
        if source is not None:
            raise PlanInfeasible(f"{source}: {exc}") from None
        raise


def _planner_config(args: argparse.Namespace) -> Config:
    cfg = _load(args)
    changes = {
        "interval_m": args.interval,
        "horizon_stages": args.horizon,
        "dv_mps": args.dv,
        "v_max_mps": args.vmax,
        "default_lambda": args.lam,
    }
    changes = {k: v for k, v in changes.items() if v is not None}
    return _validated(replace_in(cfg, "planner", **changes) if changes else cfg, _source(args))


def _run_plan(args: argparse.Namespace) -> int:
    from rtdpd.planner import Planner, environment_from_config, fly_receding_horizon

    cfg = _planner_config(args)
    lam = cfg.planner.default_lambda
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)

    if args.sweep_plot:
        from rtdpd.plots import plot_search_space

        span = min(args.distance, cfg.planner.horizon_stages * env.interval_m)
        tabs = planner.stage_tables(env, planner.final_lengths(span, env.interval_m, args.initial_speed))
        plot_search_space(args.initial_speed, tabs, lam, args.sweep_plot)
        if not args.json:
            print(
                f"search space of one final sweep ({len(tabs)} stages from {args.initial_speed:g} m/s)"
                f" -> {args.sweep_plot}"
            )
        if args.plot is None and not args.json:
            return EXIT_OK

    journey = fly_receding_horizon(planner, args.distance, lam, env)
    if args.plot:
        from rtdpd.plots import plot_profile

        plot_profile([journey], args.plot, title=f"RTDP velocity profile, {args.distance:g} m")
    if args.json:
        print(json.dumps(journey.to_json()))
        return EXIT_OK
    _print_journey(journey, cfg, args.distance)
    if args.plot:
        print(f"profile plot -> {args.plot}")
    return EXIT_OK


def _print_journey(journey, cfg: Config, distance: float) -> None:  # type: ignore[no-untyped-def]
    pl = cfg.planner
    print(
        f"λ = {journey.lam:g}   {distance:g} m   Δx {pl.interval_m:g} m   horizon {pl.horizon_stages}   "
        f"Δv {pl.dv_mps:g} m/s   v_max {pl.v_max_mps:g} m/s"
    )
    mean_power = journey.energy_j / journey.time_s if journey.time_s > 0 else float("nan")
    print(
        f"time {journey.time_s:.2f} s   energy {journey.energy_j / 1000:.2f} kJ   mean power {mean_power:.0f} W   "
        f"max speed {journey.v_mps.max():.1f} m/s   "
        f"replans {journey.replans} ({journey.final_sweeps} in the last horizon)"
    )
    n = len(journey.s_m)
    step = max(1, (n - 1) // 25)
    rows = sorted(set(range(0, n, step)) | {n - 1})
    print("   s (m)   v (m/s)")
    for i in rows:
        print(f"{journey.s_m[i]:8.2f}   {journey.v_mps[i]:7.2f}")


# --------------------------------------------------------------------------- simulate


def _lambdas(text: str) -> list[float]:
    parse = _number("--lambda", 0.0, 1.0)
    return [parse(part) for part in text.split(",") if part.strip()]


def _goal_change(text: str) -> tuple[float, float]:
    try:
        t_text, x_text = text.split(":")
        when, where = float(t_text), float(x_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--goal-change must be SECONDS:METRES, e.g. 3.5:5; got {text!r}") from None
    if not (math.isfinite(when) and math.isfinite(where) and when >= 0 and where > 0):
        raise argparse.ArgumentTypeError(f"--goal-change needs a time >= 0 s and a goal > 0 m, got {text!r}")
    return when, where


def _hellman(text: str) -> float | str:
    from rtdpd.physics.wind import HELLMAN_EXPONENTS

    if text in HELLMAN_EXPONENTS:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--hellman must be a number in [0, 1] or one of {', '.join(HELLMAN_EXPONENTS)}; got {text!r}"
        ) from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"--hellman must be within [0, 1], got {text}")
    return value


def _add_simulate(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "simulate",
        help="fly a transport in the 6-DOF simulator with the mission logic",
        description="Closed-loop simulation of the transport (paper Section 3): planner, mission logic, "
        "cascaded controllers and the 6-DOF multirotor (the configured airframe).",
    )
    p.add_argument(
        "--lambda", dest="lams", type=_lambdas, action="append", help="λ in [0, 1]; repeat or comma-separate to overlay"
    )
    p.add_argument(
        "--distance",
        type=_number("--distance", 0.0, 100_000.0, lo_open=True),
        default=250.0,
        help="A→B in m (default 250)",
    )
    p.add_argument("--interval", type=_number("--interval", 0.01, 100.0), help="distance interval Δx in m")
    p.add_argument("--horizon", type=_integer("--horizon", 1, 200), help="stages per horizon")
    p.add_argument("--dv", type=_number("--dv", 0.01, 5.0), help="velocity interval Δv in m/s")
    p.add_argument(
        "--payload-mass", type=_number("--payload-mass", 0.0, 50.0), help="payload mass in kg (Table 1: 0.586)"
    )
    p.add_argument("--wind", type=_number("--wind", 0.0, 40.0), help="head wind near the ground in m/s")
    p.add_argument(
        "--wind-height",
        type=_number("--wind-height", 0.0, 1000.0, lo_open=True),
        help="height of that measurement in m",
    )
    p.add_argument("--hellman", type=_hellman, help="Hellman exponent or Table 2 name, e.g. neutral-coast")
    p.add_argument("--goal-change", type=_goal_change, metavar="T:X", help="at T s move the goal to X m")
    _add_config_options(p)
    p.add_argument(
        "--controller",
        choices=("px4", "paper"),
        help="flight controller: px4 = PX4 v1.15's loops with the px4 section (what a PX4 flies), "
        "paper = Section 3.1's Table 1 cascade (default: sim.controller, px4)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object per λ")
    p.add_argument("--csv", metavar="CSV", help="write the flight log")
    p.add_argument("--plot", metavar="PNG", help="draw the panels of Figure 8")
    p.set_defaults(run=_run_simulate)


def _simulate_config(args: argparse.Namespace) -> Config:
    cfg = _load(args)
    if args.controller is not None:
        cfg = replace_in(cfg, "sim", controller=args.controller)
    planner = {"interval_m": args.interval, "horizon_stages": args.horizon, "dv_mps": args.dv}
    planner = {k: v for k, v in planner.items() if v is not None}
    if planner:
        cfg = replace_in(cfg, "planner", **planner)
    if args.payload_mass is not None:
        cfg = replace_in(cfg, "payload", mass_kg=args.payload_mass)
    env = {"wind_speed_mps": args.wind, "wind_height_m": args.wind_height, "hellman": args.hellman}
    env = {k: v for k, v in env.items() if v is not None}
    if args.wind is not None:
        env["wind_from_deg"] = 0.0  # the track runs north: a head wind
    if env:
        cfg = replace_in(cfg, "environment", **env)
    return _validated(cfg, _source(args))


def _progress_printer(label: str) -> Callable[[float], None] | None:
    if not sys.stderr.isatty():
        return None

    def show(fraction: float) -> None:
        done = max(0.0, min(1.0, fraction))
        bar = "#" * int(30 * done)
        sys.stderr.write(f"\r{label} [{bar:<30}] {100 * done:5.1f} %")
        sys.stderr.flush()

    return show


def _run_simulate(args: argparse.Namespace) -> int:
    from rtdpd.sim import GoalChange, simulate_transport

    cfg = _simulate_config(args)
    lams = [lam for group in (args.lams or [[cfg.planner.default_lambda]]) for lam in group]
    if not lams:
        raise UsageError("--lambda needs at least one value")
    change = GoalChange(args.goal_change[0], (args.goal_change[1], 0.0)) if args.goal_change else None
    results = []
    for lam in lams:
        progress = _progress_printer(f"λ = {lam:g}")
        result = simulate_transport(cfg, lam, args.distance, goal_change=change, progress=progress)
        if progress is not None:
            sys.stderr.write("\r" + " " * 60 + "\r")
        results.append(result)
    if args.csv:
        from rtdpd.sim.logfile import write_sim_csv

        write_sim_csv(results, args.csv)
    if args.plot:
        from rtdpd.plots import plot_flights

        plot_flights(results, args.plot, title=f"6-DOF simulation, {args.distance:g} m")
    for r in results:
        if args.json:
            print(json.dumps({"lambda": r.lam, **r.to_json()}))
        else:
            j = r.to_json()
            print(
                f"λ = {r.lam:g}: time {j['time_s']:.2f} s   energy {j['energy_kj']:.2f} kJ   "
                f"max speed {j['max_speed_mps']:.1f} m/s   replans {j['replans']}   "
                f"slowest sweep {j['sweep_ms_max']:.2f} ms   final error {j['final_error_m']:.2f} m"
            )
    if not args.json:
        for path, what in ((args.csv, "flight log"), (args.plot, "plot")):
            if path:
                print(f"{what} -> {path}")
    return EXIT_OK


# --------------------------------------------------------------------------- sim-vehicle


def _add_sim_vehicle(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "sim-vehicle",
        help="run the PX4-like MAVLink test vehicle",
        description="A simulated PX4 multirotor (the configured airframe) on UDP. Like PX4 SITL's onboard link it "
        "streams to the client's address (connect with udpin://HOST:PORT) and answers whoever replies. "
        "Stop with Ctrl-C.",
    )
    p.add_argument(
        "--listen", type=_loopback, default="127.0.0.1:14540", metavar="HOST:PORT", help="the client's udpin address"
    )
    p.add_argument(
        "--speed-factor",
        type=_number("--speed-factor", 0.1, 50.0),
        default=1.0,
        help="physics speed-up (default 1; rtdpd serve needs 1: it judges telemetry on the real clock)",
    )
    p.add_argument("--warmup", type=_number("--warmup", 0.0, 120.0), help="estimator warm-up in s (vehicle.warmup_s)")
    p.add_argument("--report-current", action="store_true", help="report the modelled battery current (SITL: -1)")
    _add_config_options(p)
    p.set_defaults(run=_run_sim_vehicle)


def _loopback(text: str) -> str:
    from rtdpd.sim.vehicle import VehicleLinkError, parse_udp_address

    try:
        host, port = parse_udp_address(text)
    except VehicleLinkError as exc:
        raise argparse.ArgumentTypeError(f"--listen: {exc}") from None
    return f"{host}:{port}"


def _run_sim_vehicle(args: argparse.Namespace) -> int:
    import signal
    import threading

    from rtdpd.sim.vehicle import TestVehicle

    cfg = _load(args)
    vehicle = TestVehicle(
        cfg,
        args.listen,
        speed_factor=args.speed_factor,
        warmup_s=args.warmup,
        report_current=True if args.report_current else None,
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    vehicle.start()
    print(f"test vehicle streaming to {args.listen} (connect with udpin://{args.listen}); Ctrl-C stops", flush=True)
    seen = 0
    try:
        while not stop.wait(0.2):
            texts = vehicle.status_texts
            for text in texts[seen:]:
                print(f"[{vehicle.sim_s:8.2f} s] {text}", flush=True)
            seen = len(texts)
    finally:
        vehicle.stop()
    return EXIT_OK


# --------------------------------------------------------------------------- daemon and its clients


def _pair(flag: str) -> Callable[[str], tuple[float, float]]:
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        try:
            a, b = (float(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be two numbers NORTH,EAST in metres, got {text!r}") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise argparse.ArgumentTypeError(f"{flag} must be finite, got {text!r}")
        return a, b

    return parse


def _add_client_options(p: argparse.ArgumentParser, *, after_action: bool = False) -> None:
    """--config and --socket of the commands that talk to the daemon, defined once. After an
    action (``mission start ... --socket X``) they do not reset what was given before it."""
    extra: dict[str, object] = {"default": argparse.SUPPRESS} if after_action else {}
    p.add_argument("--config", metavar="F", help="YAML configuration (for service.socket_path)", **extra)  # type: ignore[arg-type]
    p.add_argument("--socket", help="control socket path (default: service.socket_path)", **extra)  # type: ignore[arg-type]


def _add_daemon(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "serve", help="run the onboard daemon", description="Connect to PX4 and serve the control socket."
    )
    _add_config_options(p, "YAML configuration (on the drone: /etc/rtdpd/rtdpd.yaml)")
    p.add_argument("--json-logs", action="store_true", help="JSON lines even on a terminal")
    p.set_defaults(run=_run_serve)

    m = sub.add_parser("mission", help="start, change or abort a transport on the running daemon")
    _add_client_options(m)
    msub = m.add_subparsers(dest="mission_cmd", metavar="ACTION", parser_class=_Parser, required=True)
    start = msub.add_parser("start", help="start a transport")
    start.add_argument("--lambda", dest="lam", type=_number("--lambda", 0.0, 1.0), required=True)
    where = start.add_mutually_exclusive_group(required=True)
    where.add_argument("--goal", type=_pair("--goal"), metavar="N,E", help="metres north,east of here")
    where.add_argument("--goal-gps", type=_pair("--goal-gps"), metavar="LAT,LON", help="the goal in WGS-84 degrees")
    start.add_argument("--alt", type=_number("--alt", 1.0, 500.0), help="take-off altitude (m)")
    start.add_argument("--takeoff", action="store_true", help="arm and take off first (SITL)")
    start.add_argument("--release-at-goal", action="store_true", help="release the payload at B")
    start.add_argument("--land", action="store_true", help="land at B instead of handing back in Hold")
    goal = msub.add_parser("goal", help="move the goal mid-flight (metres north,east of the mission start)")
    goal.add_argument("goal", type=_pair("goal"), metavar="N,E")
    goal.add_argument("--gps", action="store_true", help="the goal is LAT,LON in WGS-84 degrees")
    lam = msub.add_parser("lambda", help="change λ mid-flight")
    lam.add_argument("lam", type=_number("lambda", 0.0, 1.0), metavar="L")
    abort = msub.add_parser("abort", help="stop the transport: the vehicle holds where it is")
    for action in (start, goal, lam, abort):
        _add_client_options(action, after_action=True)
    m.set_defaults(run=_run_mission)

    s = sub.add_parser("status", help="the daemon's phase, position, speed, set-point, energy, ETA")
    _add_client_options(s)
    s.add_argument("--json", action="store_true")
    s.add_argument("--follow", action="store_true", help="print again every 0.5 s until Ctrl-C")
    s.set_defaults(run=_run_status)

    g = sub.add_parser("gripper", help="grab or release the payload through the daemon")
    g.add_argument("action", choices=("grab", "release", "status"))
    _add_client_options(g)
    g.set_defaults(run=_run_gripper)

    pl = sub.add_parser("plot", help="draw a flight log (the panels of the paper's Figure 15)")
    pl.add_argument("flight", metavar="FLIGHT.csv")
    pl.add_argument("-o", "--output", required=True, metavar="PNG")
    pl.add_argument(
        "--ulog", metavar="LOG.ulg", help="overlay PX4's own battery power and velocity from its ULog (rtdpd[ulog])"
    )
    pl.set_defaults(run=_run_plot)

    d = sub.add_parser("demo", help="test vehicle + daemon + one mission, in one process")
    d.add_argument("--lambda", dest="lam", type=_number("--lambda", 0.0, 1.0), default=0.7)
    d.add_argument("--distance", type=_number("--distance", 1.0, 5000.0), default=250.0)
    d.add_argument("--log-dir", default="flights", help="where the flight log and its plot go (default ./flights)")
    d.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _add_config_options(d)
    d.set_defaults(run=_run_demo)


def _socket_path(args: argparse.Namespace) -> str:
    if getattr(args, "socket", None):
        return str(args.socket)
    return load_config(args.config).service.socket_path


def _client(args: argparse.Namespace, payload: dict[str, object]) -> dict[str, object]:
    from rtdpd.service.control import request

    reply = request(_socket_path(args), payload)
    if not reply.get("ok"):
        raise RtdpdError(f"the daemon refused: {reply.get('error')}")
    return reply


def _run_serve(args: argparse.Namespace) -> int:
    # Everything plan would refuse is refused first: before logging, the socket or the link.
    cfg = _validated(_load(args), _source(args))

    import asyncio

    from rtdpd.service.logs import configure, event_logger, route_mavsdk_log
    from rtdpd.service.serve import serve

    log = event_logger(configure(True if args.json_logs else None))
    route_mavsdk_log(log, cfg.link.mavsdk_log_level)
    asyncio.run(serve(cfg, log))
    return EXIT_OK


def _run_mission(args: argparse.Namespace) -> int:
    if args.mission_cmd == "start":
        payload: dict[str, object] = {"cmd": "mission.start", "lambda": args.lam}
        if args.goal_gps is not None:
            payload["goal_gps"] = list(args.goal_gps)
        else:
            payload["goal"] = list(args.goal)
        if args.alt is not None:
            payload["alt"] = args.alt
        for flag in ("takeoff", "release_at_goal", "land"):
            payload[flag] = bool(getattr(args, flag))
        reply = _client(args, payload)
        print(f"mission started ({reply.get('state')})")
    elif args.mission_cmd == "goal":
        _client(args, {"cmd": "mission.goal", ("goal_gps" if args.gps else "goal"): list(args.goal)})
        where = (
            f"{args.goal[0]:.7f}, {args.goal[1]:.7f}"
            if args.gps
            else f"{args.goal[0]:g} m north, {args.goal[1]:g} m east of the start"
        )
        print(f"goal now {where}")
    elif args.mission_cmd == "lambda":
        _client(args, {"cmd": "mission.lambda", "lambda": args.lam})
        print(f"λ now {args.lam:g}")
    else:
        reply = _client(args, {"cmd": "mission.abort"})
        print(str(reply.get("result") or f"aborted ({reply.get('state')})"))
    return EXIT_OK


def _run_status(args: argparse.Namespace) -> int:
    import time as _time

    while True:
        status = _client(args, {"cmd": "status"})["status"]
        if args.json:
            print(json.dumps(status), flush=True)
        else:
            assert isinstance(status, dict)
            pos = status.get("position_ned_m")
            print(
                f"{status['state']} ({status['reason']})  mode {status['flight_mode']}  "
                f"pos {pos}  speed {status.get('speed_mps')}  setpoint {status.get('setpoint_ned_mps')}  "
                f"energy {status.get('energy_j')} J  remaining {status.get('remaining_m')} m  "
                f"ETA {status.get('eta_s')} s",
                flush=True,
            )
        if not args.follow:
            return EXIT_OK
        _time.sleep(0.5)


def _run_gripper(args: argparse.Namespace) -> int:
    reply = _client(args, {"cmd": "gripper", "action": args.action})
    print(f"gripper {reply.get('gripper')}: {reply.get('reply')} (settle {reply.get('settle_s')} s)")
    return EXIT_OK


def _run_plot(args: argparse.Namespace) -> int:
    from rtdpd.io.flightlog import read_flight_log
    from rtdpd.plots import plot_flight_log

    ulog = None
    if args.ulog:
        from rtdpd.io.ulog import read_ulog

        ulog = read_ulog(args.ulog)
    plot_flight_log(read_flight_log(args.flight), args.output, source=str(args.flight), ulog=ulog)
    print(f"plot -> {args.output}")
    return EXIT_OK


def _run_demo(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    from rtdpd.service.demo import progress_line, run_demo
    from rtdpd.service.logs import configure, event_logger, route_mavsdk_log

    cfg = _load(args)
    # On a terminal: warnings only, and one progress line rewritten in place; piped (CI, a
    # journal): every event as JSON lines, and no progress line.
    tty = sys.stderr.isatty()
    log = event_logger(configure(level="warning" if tty else "info"))
    route_mavsdk_log(log, cfg.link.mavsdk_log_level)

    def on_progress(status: dict[str, object]) -> None:
        sys.stderr.write("\r\x1b[K" + progress_line(status))
        sys.stderr.flush()

    try:
        summary = asyncio.run(
            run_demo(cfg, args.lam, args.distance, Path(args.log_dir), log, on_progress=on_progress if tty else None)
        )
    finally:
        if tty:
            sys.stderr.write("\r\x1b[K")
    log_path = summary.get("log")
    png = None
    if log_path:
        from rtdpd.io.flightlog import read_flight_log
        from rtdpd.plots import plot_flight_log

        png = str(Path(str(log_path)).with_suffix(".png"))
        plot_flight_log(read_flight_log(str(log_path)), png, source=str(log_path))
    summary["plot"] = png
    if args.json:
        print(json.dumps(summary, default=str))
        return EXIT_OK
    sp = summary.get("setpoints", {})
    print(
        f"demo: λ = {args.lam:g}, {args.distance:g} m: time {summary.get('time_s')} s, "
        f"{summary.get('remaining_m')} m from B, {summary.get('replans')} replans, "
        f"set-point gaps max {sp.get('gap_ms_max', float('nan')):.1f} ms / "
        f"p99 {sp.get('gap_ms_p99', float('nan')):.1f} ms"
    )
    print(f"energy: {_energy_line(summary)}")
    if log_path:
        print(f"flight log -> {log_path}\nplot -> {png}")
    return EXIT_OK


def _energy_line(summary: dict[str, object]) -> str:
    """Measured beside predicted (the model over the same phases), or why only one is there."""
    measured, predicted = summary.get("energy_measured_j"), summary.get("energy_predicted_j")

    def kj(v: object) -> str:
        return f"{v / 1000:.2f} kJ" if isinstance(v, int | float) else "–"

    if measured is None:
        return f"predicted {kj(predicted)} (the vehicle reports no current: nothing measured)"
    ratio = summary.get("energy_ratio")
    return f"measured {kj(measured)}, predicted {kj(predicted)}" + (
        f" (measured / predicted {ratio:.3f})" if isinstance(ratio, int | float) else ""
    )


# --------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rtdpd", description="RTDP velocity-profile transport for multi-rotors.")
    parser.add_argument("--version", action="version", version=f"rtdpd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_plan(sub)
    _add_simulate(sub)
    _add_sim_vehicle(sub)
    _add_daemon(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "run", None) is None:
            raise UsageError("a command is required (try: rtdpd plan --lambda 0.7 --distance 250)")
        return int(args.run(args))
    except UsageError as exc:
        print(f"rtdpd: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ConfigError as exc:
        print(f"rtdpd: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except PlanInfeasible as exc:
        print(f"rtdpd: cannot plan: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except RtdpdError as exc:
        print(f"rtdpd: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `rtdpd plan | head`
        sys.stderr.close()
        return EXIT_OK
