"""``rtdpd simulate``: a transport flown in the 6-DOF simulator with the mission logic.

Two seams for what flies the runs: :func:`simulate_config` is the one place the flags become
the simulator's configuration, :func:`fly` the one place a run is flown (one λ).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from rtdpd import files
from rtdpd.cli import options
from rtdpd.cli.configured import load, source, validated
from rtdpd.cli.parser import EXIT_OK, Commands
from rtdpd.cli.values import number
from rtdpd.config import Config, replace_in
from rtdpd.errors import UsageError

if TYPE_CHECKING:  # the simulator is imported only when it runs
    from rtdpd.sim import GoalChange, SimResult


def _goal_change(text: str) -> tuple[float, float]:
    try:
        t_text, x_text = text.split(":")
        when, where = float(t_text), float(x_text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--goal-change must be SECONDS:METRES, e.g. 3.5:5; got {text!r}") from exc
    if not (math.isfinite(when) and math.isfinite(where) and when >= 0 and where > 0):
        raise argparse.ArgumentTypeError(f"--goal-change needs a time >= 0 s and a goal > 0 m, got {text!r}")
    return when, where


def _hellman(text: str) -> float | str:
    from rtdpd.hellman import HELLMAN_EXPONENTS

    if text in HELLMAN_EXPONENTS:
        return text
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"--hellman must be a number in [0, 1] or one of {', '.join(HELLMAN_EXPONENTS)}; got {text!r}"
        ) from exc
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"--hellman must be within [0, 1], got {text}")
    return value


def add(sub: Commands) -> None:
    d = Config()
    p = sub.add_parser(
        "simulate",
        help="fly a transport in the 6-DOF simulator with the mission logic",
        description="Closed-loop simulation of the transport (paper Section 3): planner, mission logic, "
        "cascaded controllers and the 6-DOF multirotor (the configured airframe).",
        epilog="examples:\n"
        "  rtdpd simulate --lambda 0.7 --distance 250\n"
        "  rtdpd simulate --lambda 0.2,0.5,0.7 --plot figure8.png --csv flights.csv\n"
        "  rtdpd simulate --wind 3 --hellman neutral-coast --goal-change 3.5:5 --controller paper --json\n"
        "  rtdpd simulate --distance 250 --lambda 0.7 --release-at-goal --return --land --json",
    )
    options.add_lambda_option(p, f"planner.default_lambda, {d.planner.default_lambda:g} embedded", many=True)
    options.add_planner_options(p, payload=True)
    _add_world_options(p, d)
    _add_delivery_options(p)
    options.add_config_options(p)
    p.add_argument(
        "--controller",
        choices=("px4", "paper"),
        help="flight controller: px4 = PX4 v1.15's loops with the px4 section (what a PX4 flies), "
        f"paper = Section 3.1's Table 1 cascade (default: sim.controller, {d.sim.controller} embedded)",
    )
    options.add_json_option(p, "one JSON object: the settings and a list of runs, one per λ")
    options.file_arg(p.add_argument("--csv", metavar="CSV", help="write the flight log to CSV (default: none)"))
    options.add_plot_option(p, "draw the panels of Figure 8 to PNG (default: none)")
    p.set_defaults(run=run)


def _add_world_options(p: argparse.ArgumentParser, d: Config) -> None:
    """The wind and the goal change the simulated flight meets."""
    p.add_argument(
        "--wind",
        type=number("--wind", 0.0, 40.0),
        metavar="M/S",
        help="head wind near the ground in m/s "
        f"(default: environment.wind_speed_mps, {d.environment.wind_speed_mps:g} embedded)",
    )
    p.add_argument(
        "--wind-height",
        type=number("--wind-height", 0.0, 1000.0, lo_open=True),
        metavar="M",
        help="height of that wind measurement in m "
        f"(default: environment.wind_height_m, {d.environment.wind_height_m:g} embedded)",
    )
    p.add_argument(
        "--hellman",
        type=_hellman,
        metavar="A|NAME",
        help="Hellman exponent in [0, 1] or a Table 2 name, e.g. neutral-coast "
        f"(default: environment.hellman, {d.environment.hellman} embedded)",
    )
    p.add_argument(
        "--goal-change",
        type=_goal_change,
        metavar="T:X",
        help="at T s move the goal to X m along the track (default: no change)",
    )


def _add_delivery_options(p: argparse.ArgumentParser) -> None:
    """A whole delivery as the daemon flies it: take-off, B, the drop, the way home, the landing."""
    options.add_release_option(
        p,
        "fly the whole delivery as the daemon does (take-off to service.takeoff_altitude_m, the "
        "transport, the release at B) in simulated time; reports each leg (default: the transport alone)",
    )
    options.add_return_options(
        p,
        "with the delivery: fly back to A after B, without the payload once it was released (default: stay at B)",
        "the return leg's λ (default: the outbound λ)",
    )
    options.add_land_option(p, "with the delivery: land at the end, at B or at A with --return (default: Hold)")


def _delivery(args: argparse.Namespace) -> bool:
    """Whether the flags ask for a whole delivery; refuses the transport-only flags with one."""
    if not (args.release_at_goal or args.return_home or args.land):
        if args.lambda_return is not None:
            raise UsageError("--lambda-return needs --return (it is the return leg's λ)")
        return False
    if args.lambda_return is not None and not args.return_home:
        raise UsageError("--lambda-return needs --return (it is the return leg's λ)")
    for flag, value in (("--goal-change", args.goal_change), ("--csv", args.csv), ("--plot", args.plot)):
        if value:
            raise UsageError(f"{flag} flies the transport alone: leave it out of a delivery "
                             "(--release-at-goal, --return, --land)")  # fmt: skip
    return True


def simulate_config(args: argparse.Namespace) -> Config:
    """The simulator's configuration: --config/--airframe with every flag given laid over it, checked."""
    cfg = load(args)
    if args.controller is not None:
        cfg = replace_in(cfg, "sim", controller=args.controller)
    planner = options.planner_changes(args)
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
    return validated(cfg, source(args))


def fly(cfg: Config, lam: float, args: argparse.Namespace, change: GoalChange | None) -> SimResult:
    """One simulated flight at λ, with a progress bar on a terminal."""
    from rtdpd.sim import simulate_transport

    progress = _progress_printer(f"λ = {lam:g}")
    result = simulate_transport(cfg, lam, args.distance, goal_change=change, progress=progress)
    if progress is not None:
        sys.stderr.write("\r" + " " * 60 + "\r")
    return result


def _progress_printer(label: str) -> Callable[[float], None] | None:
    if not sys.stderr.isatty():
        return None

    def show(fraction: float) -> None:
        done = max(0.0, min(1.0, fraction))
        bar = "#" * int(30 * done)
        sys.stderr.write(f"\r{label} [{bar:<30}] {100 * done:5.1f} %")
        sys.stderr.flush()

    return show


def run(args: argparse.Namespace) -> int:
    from rtdpd.sim import GoalChange

    for flag, path, formats in (("--plot", args.plot, files.PLOT_FORMATS), ("--csv", args.csv, (".csv",))):
        if path:  # refused before the flights are simulated
            setattr(args, flag[2:], str(files.check_output(path, formats, flag)))
    cfg = simulate_config(args)
    lams = [lam for group in (args.lams or [[cfg.planner.default_lambda]]) for lam in group]
    if not lams:
        raise UsageError("--lambda needs at least one value")
    if _delivery(args):
        _deliver(cfg, lams, args)
        return EXIT_OK
    change = GoalChange(args.goal_change[0], (args.goal_change[1], 0.0)) if args.goal_change else None
    results = [fly(cfg, lam, args, change) for lam in lams]
    _write(args, cfg, change, results)
    return EXIT_OK


def _deliver(cfg: Config, lams: list[float], args: argparse.Namespace) -> None:
    """Whole deliveries, one per λ, with the daemon's summary and legs (one JSON document with --json)."""
    from rtdpd.sim.delivery import DeliveryResult, simulate_delivery

    def one(lam: float) -> DeliveryResult:
        return simulate_delivery(
            cfg, distance_m=args.distance, lam=lam, release_at_goal=args.release_at_goal,
            return_home=args.return_home, land=args.land, lambda_return=args.lambda_return,
            takeoff_altitude_m=cfg.service.takeoff_altitude_m,
        )  # fmt: skip

    results = [one(lam) for lam in lams]
    if args.json:
        print(json.dumps({"distance_m": args.distance, "runs": [r.to_json() for r in results]}))
        return
    for lam, r in zip(lams, results, strict=True):
        print(f"λ = {lam:g}: {r.outcome}   time {r.time_s:.2f} s   energy {r.energy_measured_j / 1000:.2f} kJ")
        for leg in r.legs:
            energy = leg.get("energy_measured_j")
            kj = f"{energy / 1000:.2f} kJ" if isinstance(energy, int | float) else "unknown"
            note = f"   {leg['note']}" if leg.get("note") else ""
            print(f"  {leg['leg']!s:<9} λ {leg['lambda']}   time {leg['time_s']} s   energy {kj}   "
                  f"payload {'on' if leg.get('payload') else 'off'}{note}")  # fmt: skip


def _write(args: argparse.Namespace, cfg: Config, change: GoalChange | None, results: list[SimResult]) -> None:
    """The runs to --csv, --plot and standard output (one JSON document with --json)."""
    if args.csv:
        from rtdpd.sim.logfile import write_sim_csv

        write_sim_csv(results, args.csv)
    if args.plot:
        from rtdpd.plots import plot_flights

        plot_flights(results, args.plot, title=f"6-DOF simulation, {args.distance:g} m",
                     goal_change_s=change.t_s if change else None)  # fmt: skip
    if args.json:  # one document, as every other --json: the settings once, the runs as a list
        from rtdpd.sim.report import simulate_document

        print(json.dumps(simulate_document(cfg, args.distance, change, results)))
        return
    for r in results:
        j = r.to_json()
        print(
            f"λ = {r.lam:g}: time {j['time_s']:.2f} s   energy {j['energy_kj']:.2f} kJ   "
            f"max speed {j['max_speed_mps']:.1f} m/s   replans {j['replans']}   "
            f"slowest sweep {j['sweep_ms_max']:.2f} ms   final error {j['final_error_m']:.2f} m"
        )
    for path, what in ((args.csv, "flight log"), (args.plot, "plot")):
        if path:
            print(f"{what} -> {path}")
