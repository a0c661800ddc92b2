"""``rtdpd plan``: the receding-horizon planner over a journey on its reduced model, and the
offline battery check of ``mission start``."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from rtdpd import files
from rtdpd.cli import options
from rtdpd.cli.configured import load, source, validated
from rtdpd.cli.parser import EXIT_FAILED, EXIT_OK, Commands
from rtdpd.cli.values import number
from rtdpd.config import Config, replace_in

if TYPE_CHECKING:  # the planner is imported only by the commands that plan
    from rtdpd.planner import Environment, Planner
    from rtdpd.planner.journey import JourneyResult


def add(sub: Commands) -> None:
    p = sub.add_parser(
        "plan",
        help="fly the receding-horizon planner over a journey on its reduced model",
        description="Replan at every interval on the planner's own model and print the velocity profile.",
        epilog="examples:\n"
        "  rtdpd plan --lambda 0.7 --distance 250\n"
        "  rtdpd plan --lambda 0.2 --interval 2 --dv 0.5 --json\n"
        "  rtdpd plan --dv 1 --sweep-plot space.png --initial-speed 2\n"
        "  rtdpd plan --lambda 0.7 --distance 250 --battery-wh 50 --return",
    )
    options.add_lambda_option(p, f"planner.default_lambda, {Config().planner.default_lambda:g} embedded")
    options.add_planner_options(p, vmax=True)
    options.add_config_options(p)
    options.add_json_option(p, "one JSON object: λ, time, energy, replans and the profile")
    options.add_plot_option(p, "draw the velocity profile to PNG (default: no plot)")
    sweep_help = "draw one sweep's search space (Figure 4) to PNG (default: no plot)"
    options.file_arg(p.add_argument("--sweep-plot", metavar="PNG", help=sweep_help))
    p.add_argument(
        "--initial-speed",
        type=number("--initial-speed", 0.0, 40.0),
        metavar="M/S",
        default=0.0,
        help="start speed of --sweep-plot in m/s (default: %(default)g)",
    )
    _add_battery_options(p)
    p.set_defaults(run=run)


def _add_battery_options(p: argparse.ArgumentParser) -> None:
    """``plan``'s offline battery check: the question ``mission start`` asks the vehicle's battery."""
    d = Config()
    p.add_argument(
        "--battery-wh",
        type=number("--battery-wh", 0.0, 100_000.0, lo_open=True),
        metavar="WH",
        help="check the mission against a full pack of this energy in Wh: take-off, the journey, the hover "
        "at B, the return if asked and the landing, x battery.check_margin, against the energy above the "
        "reserve; exit status 1 if it does not suffice (default: no check)",
    )
    p.add_argument(
        "--reserve-pct",
        type=number("--reserve-pct", 0.0, 90.0),
        metavar="PCT",
        help=f"reserve never planned into, in %% of --battery-wh (default: battery.reserve_pct, "
        f"{d.battery.reserve_pct:g} embedded)",
    )
    options.add_return_options(
        p,
        "with --battery-wh: add the payload-free return leg to A (default: one way)",
        "λ of the return leg (default: --lambda)",
    )
    options.add_alt_option(p, "take-off and landing height in m for --battery-wh")


def _planner_config(args: argparse.Namespace) -> Config:
    cfg = load(args)
    changes: dict[str, float | int] = options.planner_changes(args)
    if args.lam is not None:
        changes["default_lambda"] = args.lam
    return validated(replace_in(cfg, "planner", **changes) if changes else cfg, source(args))


def run(args: argparse.Namespace) -> int:
    from rtdpd.mission.limits import Px4Limits, binding_texts, bound_config
    from rtdpd.planner import Planner, environment_from_config, fly_receding_horizon

    for flag, path in (("--plot", args.plot), ("--sweep-plot", args.sweep_plot)):
        if path:  # refused before any work: a format that cannot be written, a directory, a device
            setattr(args, flag[2:].replace("-", "_"), str(files.check_output(path, files.PLOT_FORMATS, flag)))
    configured = _planner_config(args)
    cfg, bindings = bound_config(configured, Px4Limits.from_config(configured.px4))
    lam = cfg.planner.default_lambda
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)

    if args.sweep_plot:
        _sweep_plot(args, cfg, planner, env)
        if args.plot is None and not args.json:
            return EXIT_OK

    journey = fly_receding_horizon(planner, args.distance, lam, env)
    verdict = _battery_verdict(args, cfg, planner, env) if args.battery_wh is not None else None
    if args.plot:
        from rtdpd.plots import plot_profile

        plot_profile([journey], args.plot, title=f"RTDP velocity profile, {args.distance:g} m")
    limits = binding_texts(bindings, float(journey.v_mps.max()), cfg.planner.dv_mps)  # PX4's limits that bound it
    if args.json:
        extra = {"limits": [{**b.to_json(), "text": t} for b, t in zip(bindings, limits, strict=True)]}
        print(json.dumps({**journey.to_json(), **extra, **({"battery": verdict} if verdict is not None else {})}))
    else:
        _print_journey(journey, cfg, args.distance)
        for text in limits:
            print(f"limits: {text}")
        if verdict is not None:
            parts = ", ".join(f"{k[:-3].replace('_', ' ')} {v:.2f}" for k, v in verdict["predicted"].items())
            print(f"energy (Wh): {parts}")
            print(("the battery suffices: " if verdict["suffices"] else "") + verdict["message"])
        if args.plot:
            print(f"profile plot -> {args.plot}")
    return EXIT_OK if verdict is None or verdict["suffices"] else EXIT_FAILED


def _sweep_plot(args: argparse.Namespace, cfg: Config, planner: Planner, env: Environment) -> None:
    """--sweep-plot: one final sweep's search space from --initial-speed (Figure 4)."""
    from rtdpd.plots import plot_search_space

    lam = cfg.planner.default_lambda
    span = min(args.distance, cfg.planner.horizon_stages * env.interval_m)
    tabs = planner.stage_tables(env, planner.final_lengths(span, env.interval_m, args.initial_speed))
    plot_search_space(args.initial_speed, tabs, lam, args.sweep_plot)
    if not args.json:
        print(
            f"search space of one final sweep ({len(tabs)} stages from {args.initial_speed:g} m/s) -> {args.sweep_plot}"
        )


def _battery_verdict(args: argparse.Namespace, cfg: Config, planner: Planner, env: Environment) -> dict[str, Any]:
    """The battery check of ``mission start``, offline: a full pack of ``--battery-wh``."""
    from rtdpd.mission.energy_budget import BatteryBudget, judge, predict_mission

    lam = cfg.planner.default_lambda
    alt = cfg.service.takeoff_altitude_m if args.alt is None else args.alt
    reserve = cfg.battery.reserve_pct if args.reserve_pct is None else args.reserve_pct
    pred = predict_mission(cfg, lam, args.distance, altitude_m=alt, return_home=args.return_home,
                           lambda_return=args.lambda_return, planner=planner, env=env)  # fmt: skip
    budget = BatteryBudget(args.battery_wh, reserve, 100.0)
    verdict = judge(pred, cfg.battery.check_margin, budget, ("--battery-wh", "--reserve-pct"))
    return {**verdict.to_json(), "predicted": pred.to_json()}


def _print_journey(journey: JourneyResult, cfg: Config, distance: float) -> None:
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
