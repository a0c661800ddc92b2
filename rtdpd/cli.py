"""The ``rtdpd`` command line.

Every bad flag or config value ends the command with exit status 2 and one line on
standard error that names the flag or key; a plan the airframe cannot fly, a daemon that
cannot be reached or that refuses a request, ends with 1.

Options several commands share are defined once: ``_add_config_options`` (--config,
--airframe), ``_add_planner_options`` (--distance, --interval, --horizon, --dv, ...) and
``_add_client_options`` (--config, --socket, --json of the daemon's clients). Every option's
help gives its unit and default (or the config key that supplies it) and every command's
epilog an example; a test holds both, and ``rtdpd completion`` turns the parser into a shell
completion script.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

from rtdpd import __version__, files
from rtdpd.cli_names import print_names_as_typed, refuse_empty_names
from rtdpd.config import Config, bundled_airframes, config_source, load_config, replace_in
from rtdpd.errors import ConfigError, DaemonRefused, PlanInfeasible, RtdpdError, UsageError

if TYPE_CHECKING:  # the planner is imported only by the commands that plan
    from rtdpd.planner.journey import JourneyResult

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class _Help(argparse.HelpFormatter):
    """Descriptions wrapped to the terminal; text of several lines (the epilog's examples) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line (no usage dump) and exit 2, and its examples are
    printed as written."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        # "argument --lambda: --lambda must be ..." -> "--lambda must be ..."
        match = re.match(r"argument (\S+): (.*)", message)
        if match and match.group(2).startswith(match.group(1).split("/")[0]):
            message = match.group(2)
        raise UsageError(message)

    def _parse_optional(self, arg_string: str) -> Any:
        # "-200,0" and "-1.5,-2" are values (a goal south or west), not options: argparse alone
        # takes only "-200" or "-1.5" for a number, so `--goal -200,0` said "expected one argument".
        if _NEGATIVE_VALUE.fullmatch(arg_string) and not self._has_negative_number_optionals:
            return None
        return super()._parse_optional(arg_string)


#: A value beginning with '-' that is numbers, comma-separated: -200,0  -1.5,-2  -5e-1  -inf,0
_NUM = r"(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|inf|infinity|nan)"
_NEGATIVE_VALUE = re.compile(rf"-{_NUM}(?:\s*,\s*[-+]?{_NUM})*", re.IGNORECASE)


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


# --------------------------------------------------------------------------- shared options

_DEFAULT_CONFIG_HELP = "YAML configuration (default: the embedded DJI F550, config/rtdpd.yaml)"
_FILE = {"bash": "_shtab_compgen_files", "zsh": "_files", "tcsh": "f"}  # shtab.FILE, without importing shtab
_DIRECTORY = {"bash": "_shtab_compgen_dirs", "zsh": "_files -/", "tcsh": "d"}  # shtab.DIRECTORY


def _file_arg(action: argparse.Action, directory: bool = False) -> argparse.Action:
    """Mark an option that names a file (or directory) for shell completion."""
    action.complete = _DIRECTORY if directory else _FILE  # type: ignore[attr-defined]
    return action


def _add_config_options(p: argparse.ArgumentParser, config_help: str = _DEFAULT_CONFIG_HELP) -> None:
    """--config and --airframe, the same on every command that flies or plans."""
    _file_arg(p.add_argument("--config", metavar="F", help=config_help))
    _file_arg(
        p.add_argument(
            "--airframe",
            metavar="NAME|PATH",
            help=f"airframe laid over the configuration: a bundled one ({', '.join(bundled_airframes())}) "
            "or an airframe YAML file (config/airframes/); default: none, the configuration's own airframe",
        )
    )


def _add_planner_options(p: argparse.ArgumentParser, *, vmax: bool = False, payload: bool = False) -> None:
    """The journey and the planner's grid, shared by ``plan`` and ``simulate``: each flag
    replaces its ``planner.*`` (or ``payload.*``) key, so the defaults are the configuration's."""
    d = Config()
    p.add_argument(
        "--distance",
        type=_number("--distance", 0.0, 100_000.0, lo_open=True),
        default=250.0,
        metavar="M",
        help="journey length A→B in m (default: %(default)g)",
    )
    p.add_argument(
        "--interval",
        type=_number("--interval", 0.01, 100.0),
        metavar="M",
        help=f"distance interval Δx in m (default: planner.interval_m, {d.planner.interval_m:g} embedded)",
    )
    p.add_argument(
        "--horizon",
        type=_integer("--horizon", 1, 200),
        metavar="N",
        help=f"stages per planning horizon (default: planner.horizon_stages, {d.planner.horizon_stages} embedded)",
    )
    p.add_argument(
        "--dv",
        type=_number("--dv", 0.01, 5.0),
        metavar="M/S",
        help=f"velocity interval Δv in m/s (default: planner.dv_mps, {d.planner.dv_mps:g} embedded)",
    )
    if vmax:
        p.add_argument(
            "--vmax",
            type=_number("--vmax", 0.0, 40.0, lo_open=True),
            metavar="M/S",
            help=f"largest planned speed in m/s (default: planner.v_max_mps, {d.planner.v_max_mps:g} embedded)",
        )
    if payload:
        p.add_argument(
            "--payload-mass",
            type=_number("--payload-mass", 0.0, 50.0),
            metavar="KG",
            help=f"payload mass in kg, carried with its drag when > 0 (payload.attached auto); Table 1: 0.586 "
            f"(default: payload.mass_kg, {d.payload.mass_kg:g} embedded)",
        )


def _planner_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The ``planner`` keys the shared planner flags replace (only those given)."""
    changes = {
        "interval_m": args.interval,
        "horizon_stages": args.horizon,
        "dv_mps": args.dv,
        "v_max_mps": getattr(args, "vmax", None),
    }
    return {k: v for k, v in changes.items() if v is not None}


def _add_json_option(p: argparse.ArgumentParser, what: str, **extra: Any) -> None:
    """--json: one JSON object for machines instead of the text for people (``what`` it prints)."""
    p.add_argument("--json", action="store_true", help=f"print {what} (default: text)", **extra)


_LAMBDA = _number("--lambda", 0.0, 1.0)  # λ's type: a finite number in [0, 1], errors naming --lambda
LAMBDA_MEANING = "energy/time weight λ in [0, 1]: 1 least energy, 0 least time"


def _add_lambda_option(
    p: argparse.ArgumentParser, default: str, *, value: float | None = None, many: bool = False
) -> None:
    """--lambda, the one definition every command uses: ``default`` says where an omitted λ comes
    from; ``value`` is it when the command has its own; ``many`` (simulate) takes a comma list,
    repeatable, into ``lams`` (else one λ into ``lam``)."""
    if many:
        p.add_argument(
            "--lambda",
            dest="lams",
            type=_lambdas,
            action="append",
            metavar="L[,L...]",
            help=f"λ in [0, 1]; repeat or comma-separate to overlay several flights (default: {default})",
        )
    else:
        text = f"{LAMBDA_MEANING} (default: {default})"
        p.add_argument("--lambda", dest="lam", type=_LAMBDA, default=value, metavar="L", help=text)


def _load(args: argparse.Namespace) -> Config:
    return load_config(args.config, airframe=args.airframe)


def _source(args: argparse.Namespace) -> str | None:
    return config_source(args.config, args.airframe)


# --------------------------------------------------------------------------- plan


def _add_plan(sub: argparse._SubParsersAction[_Parser]) -> None:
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
    _add_lambda_option(p, f"planner.default_lambda, {Config().planner.default_lambda:g} embedded")
    _add_planner_options(p, vmax=True)
    _add_config_options(p)
    _add_json_option(p, "one JSON object: λ, time, energy, replans and the profile")
    _file_arg(p.add_argument("--plot", metavar="PNG", help="draw the velocity profile to PNG (default: no plot)"))
    _file_arg(
        p.add_argument(
            "--sweep-plot", metavar="PNG", help="draw one sweep's search space (Figure 4) to PNG (default: no plot)"
        )
    )
    p.add_argument(
        "--initial-speed",
        type=_number("--initial-speed", 0.0, 40.0),
        metavar="M/S",
        default=0.0,
        help="start speed of --sweep-plot in m/s (default: %(default)g)",
    )
    _add_battery_options(p)
    p.set_defaults(run=_run_plan)


def _add_battery_options(p: argparse.ArgumentParser) -> None:
    """``plan``'s offline battery check: the question ``mission start`` asks the vehicle's battery."""
    d = Config()
    p.add_argument(
        "--battery-wh",
        type=_number("--battery-wh", 0.0, 100_000.0, lo_open=True),
        metavar="WH",
        help="check the mission against a full pack of this energy in Wh: take-off, the journey, the hover "
        "at B, the return if asked and the landing, x battery.check_margin, against the energy above the "
        "reserve; exit status 1 if it does not suffice (default: no check)",
    )
    p.add_argument(
        "--reserve-pct",
        type=_number("--reserve-pct", 0.0, 90.0),
        metavar="PCT",
        help=f"reserve never planned into, in %% of --battery-wh (default: battery.reserve_pct, "
        f"{d.battery.reserve_pct:g} embedded)",
    )
    p.add_argument("--return", dest="return_home", action="store_true",
                   help="with --battery-wh: add the payload-free return leg to A (default: one way)")  # fmt: skip
    p.add_argument(
        "--lambda-return",
        type=_number("--lambda-return", 0.0, 1.0),
        metavar="L",
        help="λ of the return leg (default: --lambda)",
    )
    p.add_argument(
        "--alt",
        type=_number("--alt", 1.0, 500.0),
        metavar="M",
        help=f"take-off and landing height in m for --battery-wh (default: service.takeoff_altitude_m, "
        f"{d.service.takeoff_altitude_m:g} embedded)",
    )


def _validated(cfg: Config, source: str | None) -> Config:
    """The shared check of ``plan``, ``simulate`` and ``serve`` (rtdpd.planner.validate_config),
    so the three accept and refuse the same files; its errors name the file they came from."""
    from rtdpd.planner import validate_config

    try:
        return validate_config(cfg)
    except ConfigError as exc:
        if source is not None and exc.source is None:
            raise ConfigError(exc.path, exc.problem, source) from exc
        raise
    except PlanInfeasible as exc:  # an airframe that cannot start any journey: exit 1, as plan always did
        if source is not None:
            raise PlanInfeasible(f"{source}: {exc}") from exc
        raise


def _planner_config(args: argparse.Namespace) -> Config:
    cfg = _load(args)
    changes = _planner_changes(args)
    if args.lam is not None:
        changes["default_lambda"] = args.lam
    return _validated(replace_in(cfg, "planner", **changes) if changes else cfg, _source(args))


def _run_plan(args: argparse.Namespace) -> int:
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


def _battery_verdict(args: argparse.Namespace, cfg: Config, planner: Any, env: Any) -> dict[str, Any]:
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


# --------------------------------------------------------------------------- simulate


def _lambdas(text: str) -> list[float]:
    return [_LAMBDA(part) for part in text.split(",") if part.strip()]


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
    from rtdpd.hellman import HELLMAN_EXPONENTS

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


def _add_simulate(sub: argparse._SubParsersAction[_Parser]) -> None:
    d = Config()
    p = sub.add_parser(
        "simulate",
        help="fly a transport in the 6-DOF simulator with the mission logic",
        description="Closed-loop simulation of the transport (paper Section 3): planner, mission logic, "
        "cascaded controllers and the 6-DOF multirotor (the configured airframe).",
        epilog="examples:\n"
        "  rtdpd simulate --lambda 0.7 --distance 250\n"
        "  rtdpd simulate --lambda 0.2,0.5,0.7 --plot figure8.png --csv flights.csv\n"
        "  rtdpd simulate --wind 3 --hellman neutral-coast --goal-change 3.5:5 --controller paper --json",
    )
    _add_lambda_option(p, f"planner.default_lambda, {d.planner.default_lambda:g} embedded", many=True)
    _add_planner_options(p, payload=True)
    p.add_argument(
        "--wind",
        type=_number("--wind", 0.0, 40.0),
        metavar="M/S",
        help="head wind near the ground in m/s "
        f"(default: environment.wind_speed_mps, {d.environment.wind_speed_mps:g} embedded)",
    )
    p.add_argument(
        "--wind-height",
        type=_number("--wind-height", 0.0, 1000.0, lo_open=True),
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
    _add_config_options(p)
    p.add_argument(
        "--controller",
        choices=("px4", "paper"),
        help="flight controller: px4 = PX4 v1.15's loops with the px4 section (what a PX4 flies), "
        f"paper = Section 3.1's Table 1 cascade (default: sim.controller, {d.sim.controller} embedded)",
    )
    _add_json_option(p, "one JSON object: the settings and a list of runs, one per λ")
    _file_arg(p.add_argument("--csv", metavar="CSV", help="write the flight log to CSV (default: none)"))
    _file_arg(p.add_argument("--plot", metavar="PNG", help="draw the panels of Figure 8 to PNG (default: none)"))
    p.set_defaults(run=_run_simulate)


def _simulate_config(args: argparse.Namespace) -> Config:
    cfg = _load(args)
    if args.controller is not None:
        cfg = replace_in(cfg, "sim", controller=args.controller)
    planner = _planner_changes(args)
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
    from rtdpd.sim.report import simulate_document

    for flag, path, formats in (("--plot", args.plot, files.PLOT_FORMATS), ("--csv", args.csv, (".csv",))):
        if path:  # refused before the flights are simulated
            setattr(args, flag[2:], str(files.check_output(path, formats, flag)))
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

        plot_flights(results, args.plot, title=f"6-DOF simulation, {args.distance:g} m",
                     goal_change_s=change.t_s if change else None)  # fmt: skip
    if args.json:  # one document, as every other --json: the settings once, the runs as a list
        print(json.dumps(simulate_document(cfg, args.distance, change, results)))
    for r in results:
        if not args.json:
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


def _add_sim_vehicle(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "sim-vehicle",
        help="run the PX4-like MAVLink test vehicle",
        description="A simulated PX4 multirotor (the configured airframe) on UDP. Like PX4 SITL's onboard link it "
        "streams to the client's address (connect with udpin://HOST:PORT) and answers whoever replies. "
        "Stop with Ctrl-C.",
        epilog="examples:\n"
        "  rtdpd sim-vehicle --param COM_OBL_RC_ACT=4         # then: rtdpd serve (link.url udpin://0.0.0.0:14540)\n"
        "  rtdpd sim-vehicle --list-params --airframe sih_quadx\n"
        "  rtdpd sim-vehicle --listen 127.0.0.1:14550 --warmup 2 --report-current --airframe sih_quadx",
    )
    p.add_argument(
        "--listen",
        type=_loopback,
        default="127.0.0.1:14540",
        metavar="HOST:PORT",
        help="the client's udpin address, loopback only (default: %(default)s)",
    )
    p.add_argument(
        "--speed-factor",
        type=_number("--speed-factor", 0.1, 50.0),
        metavar="X",
        default=1.0,
        help="physics speed-up (default: %(default)g; rtdpd serve needs 1: it judges telemetry on the real clock)",
    )
    p.add_argument(
        "--warmup",
        type=_number("--warmup", 0.0, 120.0),
        metavar="S",
        help=f"estimator warm-up in s before position, home and arming are OK "
        f"(default: vehicle.warmup_s, {Config().vehicle.warmup_s:g} embedded)",
    )
    p.add_argument(
        "--report-current",
        action="store_true",
        help="report the modelled battery current (default: vehicle.report_current; PX4 SITL reports -1, unknown)",
    )
    p.add_argument(
        "--gcs-port",
        type=_integer("--gcs-port", 1, 65535),
        metavar="N",
        help="also stream to a ground station's udpin port on the --listen host, as PX4's 14550 (default: none)",
    )
    p.add_argument(
        "--serial", metavar="PATH", help="serve the offboard link on a pty linked at PATH instead of UDP (default: UDP)"
    )
    p.add_argument(
        "--baud",
        type=_integer("--baud", 1200, 4_000_000),
        default=921600,
        help="the --serial link's baud rate: bytes leave at baud/10 per second (default: %(default)s)",
    )
    p.add_argument(
        "--epm",
        metavar="PATH",
        help="an EPM's Arduino on a pty linked at PATH, holding the payload (gripper.backend serial, gripper.port "
        "PATH); its RELEASE drops the payload's mass and drag from the vehicle (default: none)",
    )
    p.add_argument(
        "--param",
        dest="params",
        action="append",
        type=_px4_param,
        default=[],
        metavar="NAME=VALUE",
        help="set a PX4 parameter at start, in its own type (INT32 or FLOAT), as PX4's `param set`; repeatable, "
        "e.g. --param COM_OBL_RC_ACT=4, which rtdpd serve needs (default: PX4 v1.15's values)",
    )
    p.add_argument(
        "--list-params",
        action="store_true",
        help="print every parameter (with --param's changes) as NAME TYPE VALUE, then exit (default: run the vehicle)",
    )
    _add_config_options(p)
    p.set_defaults(run=_run_sim_vehicle)


def _px4_param(text: str) -> tuple[str, int | float]:
    from rtdpd.errors import InvalidArgument
    from rtdpd.sim.vehicle.param_set import parse_assignment
    from rtdpd.sim.vehicle.px4 import default_params

    try:
        return parse_assignment(text, default_params())
    except InvalidArgument as exc:
        raise argparse.ArgumentTypeError(f"--param {text if len(text) <= 60 else text[:57] + '...'}: {exc}") from None


def _loopback(text: str) -> str:
    from rtdpd.sim.vehicle import VehicleLinkError, parse_udp_address

    try:
        host, port = parse_udp_address(text)
    except VehicleLinkError as exc:
        raise argparse.ArgumentTypeError(f"--listen: {exc}") from None
    return f"{host}:{port}"


def _run_sim_vehicle(args: argparse.Namespace) -> int:
    import os
    import signal
    import threading

    from rtdpd.sim.vehicle import SerialEndpoint, TestVehicle

    cfg = _load(args)
    if args.list_params:  # the table of a vehicle that never goes on the air
        from rtdpd.sim.vehicle.param_set import param_table_lines

        offline = TestVehicle(cfg, None)
        for name, value in args.params:
            offline.set_param(name, value)
        print("\n".join(param_table_lines(offline.params)))
        return EXIT_OK
    host = args.listen.rpartition(":")[0]
    serial = SerialEndpoint(os.path.abspath(args.serial), args.baud) if args.serial else None
    vehicle = TestVehicle(
        cfg,
        args.listen,
        gcs_address=f"{host}:{args.gcs_port}" if args.gcs_port else None,
        serial=serial,
        speed_factor=args.speed_factor,
        warmup_s=args.warmup,
        report_current=True if args.report_current else None,
    )
    for name, value in args.params:
        vehicle.set_param(name, value)
    epm = None
    if args.epm:
        from rtdpd.sim.epm import SimulatedEpm

        epm = SimulatedEpm(os.path.abspath(args.epm), cfg.gripper, held=True, on_release=vehicle.drop_payload,
                           on_grab=vehicle.attach_payload)  # fmt: skip
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    vehicle.start()
    if serial is not None:
        where = f"serial {serial.path} (connect with serial://{serial.path}:{serial.baud})"
    else:
        where = f"{args.listen} (connect with udpin://{args.listen})"
    gcs = f", ground station on udpin://{host}:{args.gcs_port}" if args.gcs_port else ""
    gcs += f", EPM on {epm.path}" if epm is not None else ""
    print(f"test vehicle streaming to {where}{gcs}; Ctrl-C stops", flush=True)
    from rtdpd.sim.vehicle.param_set import start_lines

    for line in start_lines(vehicle.params, [name for name, _ in args.params], cfg.link.safe_offboard_loss_actions):
        print(line, flush=True)  # the parameters set, and what serve would refuse
    seen = 0
    try:
        while not stop.wait(0.2):
            texts = vehicle.status_texts
            for text in texts[seen:]:
                print(f"[{vehicle.sim_s:8.2f} s] {text}", flush=True)
            seen = len(texts)
    finally:
        vehicle.stop()
        if epm is not None:
            epm.close()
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


_REPLY_JSON = "the daemon's reply as one JSON object, a refusal's too (ok false, exit status 1)"


def _add_client_options(
    p: argparse.ArgumentParser, *, after_action: bool = False, json_what: str = _REPLY_JSON
) -> None:
    """--config, --socket and --json of the commands that talk to the daemon, defined once. After
    an action (``mission start ... --socket X``) they do not reset what was given before it."""
    extra: dict[str, Any] = {"default": argparse.SUPPRESS} if after_action else {}
    _file_arg(
        p.add_argument(
            "--config",
            metavar="F",
            help="YAML configuration whose service.socket_path names the socket "
            f"(default: the embedded one, {Config().service.socket_path})",
            **extra,
        )
    )
    _file_arg(
        p.add_argument(
            "--socket", metavar="PATH", help="control socket path (default: service.socket_path of --config)", **extra
        )
    )
    _add_json_option(p, json_what, **extra)


def _add_daemon(sub: argparse._SubParsersAction[_Parser]) -> None:
    d = Config()
    p = sub.add_parser(
        "serve",
        help="run the onboard daemon",
        description="Open the control socket, connect to PX4 (link.url), wait for its health, then serve "
        "missions. `rtdpd status` answers from the first moment, saying what the daemon is waiting for.",
        epilog="examples:\n"
        "  rtdpd serve --config /etc/rtdpd/rtdpd.yaml\n"
        "  rtdpd serve --config sitl.yaml --airframe sih_quadx --json-logs",
    )
    _add_config_options(p, "YAML configuration (on the drone: /etc/rtdpd/rtdpd.yaml; default: the embedded one)")
    p.add_argument(
        "--json-logs",
        action="store_true",
        help="JSON lines even on a terminal (default: JSON under systemd or when stderr is not a terminal)",
    )
    p.set_defaults(run=_run_serve)

    m = sub.add_parser(
        "mission",
        help="start, change or abort a transport on the running daemon",
        description="Start, change or abort a transport on the running daemon (rtdpd serve).",
        epilog="examples:\n"
        "  rtdpd mission start --lambda 0.7 --goal 250,0 --takeoff --land\n"
        "  rtdpd mission goal 300,20 --socket /run/rtdpd/rtdpd.sock\n"
        "  rtdpd mission lambda 0.5 --json\n"
        "  rtdpd mission abort",
    )
    _add_client_options(m)
    msub = m.add_subparsers(dest="mission_cmd", metavar="ACTION", parser_class=_Parser, required=True)
    start = msub.add_parser(
        "start",
        help="start a transport",
        description="Start a transport from here to B at the given λ.",
        epilog="examples:\n"
        "  rtdpd mission start --lambda 0.7 --goal 250,0 --takeoff --alt 10\n"
        "  rtdpd mission start --lambda 0.5 --goal-gps 47.3999,8.5456 --release-at-goal --socket /tmp/rtdpd.sock\n"
        "  rtdpd mission start --lambda 0.7 --goal 250,0 --takeoff --release-at-goal --return --land\n"
        "  rtdpd mission start --goal -200,0 --takeoff --land       # 200 m south, λ planner.default_lambda",
    )
    _add_lambda_option(start, "the daemon's planner.default_lambda")
    where = start.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--goal",
        type=_pair("--goal"),
        metavar="N,E",
        help="B in metres north,east of here (this or --goal-gps is required)",
    )
    where.add_argument(
        "--goal-gps",
        type=_pair("--goal-gps"),
        metavar="LAT,LON",
        help="B in WGS-84 degrees (this or --goal is required)",
    )
    start.add_argument(
        "--alt",
        type=_number("--alt", 1.0, 500.0),
        metavar="M",
        help=f"take-off altitude in m (default: service.takeoff_altitude_m, {d.service.takeoff_altitude_m:g} embedded)",
    )
    start.add_argument(
        "--takeoff", action="store_true", help="arm and take off first (default: the vehicle is already in the air)"
    )
    start.add_argument(
        "--release-at-goal",
        action="store_true",
        help="release the payload at B (default: keep it; needs gripper.backend)",
    )
    start.add_argument(
        "--land",
        action="store_true",
        help="land at the end: at B, or at A with --return (default: hand back to PX4 in Hold)",
    )
    start.add_argument(
        "--return",
        dest="return_home",
        action="store_true",
        help="fly back to A after B, replanned without the payload once it was released (default: stay at B)",
    )
    start.add_argument(
        "--lambda-return",
        dest="lambda_return",
        type=_number("--lambda-return", 0.0, 1.0),
        metavar="L",
        help="λ of the return leg in [0, 1] (default: the outbound leg's λ; needs --return)",
    )
    goal = msub.add_parser(
        "goal",
        help="move the goal mid-flight (metres north,east of the mission start)",
        description="Move B while a transport flies; the mission replans from where the vehicle is.",
        epilog="examples:\n  rtdpd mission goal 300,20\n  rtdpd mission goal -50,-20      # 50 m south, 20 m west\n"
        "  rtdpd mission goal --gps 47.3999,8.5460 --json",
    )
    goal.add_argument(
        "goal",
        type=_pair("goal"),
        metavar="N,E",
        help="the new B: metres north,east of the mission start (LAT,LON degrees with --gps)",
    )
    goal.add_argument("--gps", action="store_true", help="the goal is LAT,LON in WGS-84 degrees (default: metres)")
    lam = msub.add_parser(
        "lambda",
        help="change λ mid-flight",
        description="Change the energy/time weight of the transport in flight.",
        epilog="examples:\n  rtdpd mission lambda 0.5\n  rtdpd mission lambda 1 --json",
    )
    lam.add_argument("lam", type=_number("lambda", 0.0, 1.0), metavar="L", help="the new λ in [0, 1]")
    abort = msub.add_parser(
        "abort",
        help="stop the transport: the vehicle holds where it is",
        description="End the transport: PX4 is commanded to Hold (if it is still in OFFBOARD). "
        "With no mission running it says so and commands nothing.",
        epilog="examples:\n  rtdpd mission abort\n  rtdpd mission abort --socket /run/rtdpd/rtdpd.sock --json",
    )
    for action in (start, goal, lam, abort):
        _add_client_options(action, after_action=True)
    m.set_defaults(run=_run_mission)

    s = sub.add_parser(
        "status",
        help="the daemon's phase, link, vehicle, λ, distance to B, speed, ETA, energy",
        description="What the daemon is doing and why, from the moment `rtdpd serve` starts (connecting, "
        "waiting for health, flying, idle with the last flight's summary).",
        epilog="examples:\n"
        "  rtdpd status\n"
        "  rtdpd status --json | jq .reason\n"
        "  rtdpd status --follow --socket /run/rtdpd/rtdpd.sock\n"
        "\n"
        "output while flying:\n"
        "  transport: offboard started\n"
        "  link connected   armed yes   in air yes   mode OFFBOARD   battery 87 % (15.9 V)\n"
        "  λ 0.7   to B 123.4 m (goal 250 N 0 E)   speed 7.9 m/s   ETA 16 s   energy 12.3 kJ measured",
    )
    _add_client_options(s, json_what="the status as one JSON object, every field")
    s.add_argument("--follow", action="store_true", help="print again every 0.5 s until Ctrl-C (default: once)")
    s.set_defaults(run=_run_status)

    g = sub.add_parser(
        "gripper",
        help="grab or release the payload through the daemon",
        description="Command the gripper (gripper.backend) through the running daemon.",
        epilog="examples:\n  rtdpd gripper status\n  rtdpd gripper release --json\n  rtdpd gripper release --force",
    )
    g.add_argument("action", choices=("grab", "release", "status"), help="what the gripper is to do (or report)")
    g.add_argument("--force", action="store_true",
                   help="release even in flight (take-off, transport, hand-back): the payload drops; logged as a "
                   "warning, and the mission flies on without it (default: refused in flight)")  # fmt: skip
    _add_client_options(g)
    g.set_defaults(run=_run_gripper)

    pl = sub.add_parser(
        "plot",
        help="draw a flight log (the panels of the paper's Figure 15)",
        epilog="examples:\n  rtdpd plot flights/flight-20260101-120000.csv -o flight.png\n"
        "  rtdpd plot --ulog px4/log_12.ulg flights/flight-20260101-120000.csv -o flight.png",
    )
    _file_arg(pl.add_argument("flight", metavar="FLIGHT.csv", help="a flight log written by serve or demo"))
    _file_arg(pl.add_argument("-o", "--output", required=True, metavar="PNG", help="the figure to write (required)"))
    _file_arg(
        pl.add_argument(
            "--ulog",
            metavar="LOG.ulg",
            help="overlay PX4's own battery power and velocity from its ULog (needs rtdpd[ulog]; default: none)",
        )
    )
    pl.set_defaults(run=_run_plot)

    demo = sub.add_parser(
        "demo",
        help="test vehicle + daemon + one mission, in one process",
        epilog="examples:\n"
        "  rtdpd demo --lambda 0.7 --distance 250\n"
        "  rtdpd demo --airframe sih_quadx --log-dir /tmp/flights\n"
        "  rtdpd demo --distance 100 --json | jq '.energy_measured_j, .energy_predicted_j'",
    )
    _add_lambda_option(demo, "%(default)g", value=0.7)
    demo.add_argument(
        "--distance",
        type=_number("--distance", 1.0, 5000.0),
        default=250.0,
        help="journey length A→B in m (default: %(default)g)",
    )
    _file_arg(
        demo.add_argument(
            "--log-dir", default="flights", help="where the flight log and its plot go (default ./flights)"
        ),
        directory=True,
    )
    _add_json_option(demo, "the mission's summary as one JSON object")
    _add_config_options(demo)
    demo.set_defaults(run=_run_demo)

    c = sub.add_parser(
        "completion",
        help="print a shell completion script",
        description="Print a completion script for the shell, generated from this command line (shtab).",
        epilog="examples:\n"
        "  rtdpd completion bash > ~/.local/share/bash-completion/completions/rtdpd\n"
        "  rtdpd completion zsh > ~/.zfunc/_rtdpd      # with fpath+=(~/.zfunc) before compinit in ~/.zshrc\n"
        "  rtdpd completion tcsh > ~/.rtdpd.tcsh       # and: source ~/.rtdpd.tcsh in ~/.tcshrc",
    )
    c.add_argument("shell", choices=("bash", "zsh", "tcsh"), help="the shell to complete for")
    c.set_defaults(run=_run_completion)


def _socket_path(args: argparse.Namespace) -> str:
    if getattr(args, "socket", None):
        return str(args.socket)
    return load_config(args.config).service.socket_path


def _ask(args: argparse.Namespace, payload: dict[str, Any], *, pick: str | None = None) -> dict[str, Any]:
    """One request, the daemon's reply returned. With --json the reply (or its ``pick`` field)
    is printed as one JSON object, a refusal as it came (ok: false); a refusal then raises
    DaemonRefused, so it still exits 1 with the daemon's reason on stderr."""
    from rtdpd.service.control import request

    reply = request(_socket_path(args), payload)
    ok = bool(reply.get("ok"))
    if args.json:
        print(json.dumps(reply[pick] if ok and pick is not None else reply), flush=True)
    if not ok:
        raise DaemonRefused(f"the daemon refused: {reply.get('error')}")
    return reply


def _run_serve(args: argparse.Namespace) -> int:
    # Everything plan would refuse is refused first: before logging, the socket or the link.
    cfg = _validated(_load(args), _source(args))

    import asyncio

    from rtdpd.service.logs import configure, event_logger, route_mavsdk_log
    from rtdpd.service.serve import serve
    from rtdpd.service.startup import startup_fields

    log = event_logger(configure(True if args.json_logs else None))
    route_mavsdk_log(log, cfg.link.mavsdk_log_level)
    log("service.start", **startup_fields(cfg, args.config, args.airframe))
    asyncio.run(serve(cfg, log))
    return EXIT_OK


def _run_mission(args: argparse.Namespace) -> int:
    if args.mission_cmd == "start":
        payload: dict[str, Any] = {"cmd": "mission.start"}
        if args.lam is not None:  # else the daemon's planner.default_lambda
            payload["lambda"] = args.lam
        if args.goal_gps is not None:
            payload["goal_gps"] = list(args.goal_gps)
        else:
            payload["goal"] = list(args.goal)
        if args.alt is not None:
            payload["alt"] = args.alt
        for flag in ("takeoff", "release_at_goal", "land"):
            payload[flag] = bool(getattr(args, flag))
        if args.return_home:
            payload["return"] = True
        if args.lambda_return is not None:
            payload["lambda_return"] = args.lambda_return
        reply = _ask(args, payload)
        said = f"mission started ({reply.get('state')})"
    elif args.mission_cmd == "goal":
        _ask(args, {"cmd": "mission.goal", ("goal_gps" if args.gps else "goal"): list(args.goal)})
        where = (
            f"{args.goal[0]:.7f}, {args.goal[1]:.7f}"
            if args.gps
            else f"{args.goal[0]:g} m north, {args.goal[1]:g} m east of the start"
        )
        said = f"goal now {where}"
    elif args.mission_cmd == "lambda":
        _ask(args, {"cmd": "mission.lambda", "lambda": args.lam})
        said = f"λ now {args.lam:g}"
    else:
        reply = _ask(args, {"cmd": "mission.abort"})
        said = str(reply.get("result") or f"aborted ({reply.get('state')})")
    if not args.json:
        print(said)
    return EXIT_OK


def _run_status(args: argparse.Namespace) -> int:
    import shutil
    import time as _time

    redraw = args.follow and not args.json and sys.stdout.isatty()  # on a terminal: in place
    drawn = 0
    while True:
        status = _ask(args, {"cmd": "status"}, pick="status")["status"]
        # after the reply: a refusal or a missing daemon is told without loading the formatter
        from rtdpd.service.status_follow import frame
        from rtdpd.service.status_text import format_status

        if redraw:
            text, drawn = frame(format_status(status), drawn, shutil.get_terminal_size().columns)
            sys.stdout.write(text)
            sys.stdout.flush()
        elif not args.json:
            print(format_status(status) + ("\n" if args.follow else ""), flush=True)
        if not args.follow:
            return EXIT_OK
        _time.sleep(0.5)


def _run_gripper(args: argparse.Namespace) -> int:
    reply = _ask(args, {"cmd": "gripper", "action": args.action, **({"force": True} if args.force else {})})
    if not args.json:
        from rtdpd.service.status_text import number  # after the reply (see _run_status)

        print(f"gripper {reply.get('gripper')}: {reply.get('reply')} (settle {number(reply.get('settle_s'), 's')})")
    return EXIT_OK


def _run_completion(args: argparse.Namespace) -> int:
    try:
        import shtab
    except ImportError as exc:
        raise RtdpdError("shell completion needs shtab: pip install shtab") from exc
    print(shtab.complete(build_parser(), shell=args.shell), end="")
    return EXIT_OK


def _run_plot(args: argparse.Namespace) -> int:
    from rtdpd.io.flightlog import read_flight_log
    from rtdpd.plots import plot_flight_log

    args.output = str(files.check_output(args.output, files.PLOT_FORMATS, "-o"))  # before any work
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


# --------------------------------------------------------------------------- calibrate


def _add_calibrate(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit the airframe's drag and power coefficient to flights with measured current",
        description="Least squares on the measured power (V·I) against the planner's model over the logged "
        "transport, braking and hover samples; writes an airframe overlay for --airframe.",
        epilog="examples:\n"
        "  rtdpd calibrate flights/*.csv -o fit.yaml\n"
        "  rtdpd calibrate a.csv b.csv --config my.yaml -o fit.yaml --json --plot fit.png\n"
        "  rtdpd plan --lambda 0.7 --config my.yaml --airframe fit.yaml   # fly on the fitted airframe",
    )
    _file_arg(p.add_argument("flights", nargs="+", metavar="FLIGHT.csv", help="flight logs written by serve or demo"))
    _file_arg(
        p.add_argument("-o", "--output", required=True, metavar="YAML", help="airframe overlay to write (required)")
    )
    _add_config_options(p, "YAML configuration the flights were flown with (default: the embedded DJI F550)")
    p.add_argument(
        "--fit-exponent",
        action="store_true",
        help="also fit Eq. 20's power exponent (default: keep airframe.power_exponent; nearly collinear with the "
        "coefficient)",
    )
    p.add_argument(
        "--drag",
        choices=("auto", "separate", "scale"),
        default="auto",
        help="frame drag: separate frontal and top areas, one scale on both, or auto: separate unless the flights "
        "cannot tell them apart, linear_n_per_mps for an airframe with frame_drag.coefficient 0 (default: %(default)s)",
    )
    p.add_argument(
        "--power-lag",
        type=_number("--power-lag", -2.0, 2.0),
        metavar="S",
        help="delay of the logged power behind the logged velocity in s (default: estimated from the flights)",
    )
    _file_arg(
        p.add_argument(
            "--no-payload",
            action="append",
            default=[],
            metavar="FLIGHT.csv",
            help="a flight of those given that carried no payload; repeatable (default: as payload.attached says)",
        )
    )
    _add_json_option(p, "one JSON object: parameters before/after/σ, rms_w, samples used and skipped per file")
    _file_arg(
        p.add_argument("--plot", metavar="PNG", help="draw measured and model power before/after (default: none)")
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write the overlay even when a check refuses the fit (each reason then printed as a warning; "
        "default: a refused fit exits 1 and writes no overlay)",
    )
    p.set_defaults(run=_run_calibrate)


def _run_calibrate(args: argparse.Namespace) -> int:
    from rtdpd.calibration import fit_airframe, load_flight
    from rtdpd.calibration.checks import assess
    from rtdpd.calibration.overlay import OVERLAY_FORMATS, calibrated_config, overlay_text, write_overlay
    from rtdpd.calibration.report import json_report, refusal, text_report

    args.output = str(files.check_output(args.output, OVERLAY_FORMATS, "-o"))  # before any work
    if args.plot:
        args.plot = str(files.check_output(args.plot, files.PLOT_FORMATS, "--plot"))
    cfg = _load(args)
    unknown = set(args.no_payload) - set(args.flights)
    if unknown:
        raise UsageError(f"--no-payload {sorted(unknown)[0]}: not one of the flights given")
    flights = [load_flight(f, cfg, payload_at_start=False if f in args.no_payload else None) for f in args.flights]
    fit = fit_airframe(flights, cfg, drag_mode=args.drag, fit_exponent=args.fit_exponent, power_lag_s=args.power_lag)
    _validated(calibrated_config(cfg, fit), "the calibrated airframe")  # refused before anything is written
    verdict = assess(flights, fit, cfg, lag_estimated=args.power_lag is None)
    refused = bool(verdict.failed) and not args.force
    if not refused:
        warnings = verdict.reasons
        text = overlay_text(fit, args.flights, base=args.config, airframe=args.airframe, warnings=warnings)
        write_overlay(args.output, text)
        _validated(load_config(args.config, airframe=args.output), config_source(args.config, args.output))
    if args.plot:
        from rtdpd.calibration.plot import plot_fit

        plot_fit(flights, fit, args.plot)
    overlay = None if refused else args.output
    if args.json:
        print(json.dumps(json_report(fit, verdict, overlay=overlay, plot=args.plot, forced=args.force)))
    else:
        print("\n".join(text_report(flights, fit, verdict)))
        if overlay is not None:
            print(f"airframe overlay -> {overlay} (use: rtdpd plan|simulate|serve --airframe {overlay})")
        if args.plot:
            print(f"plot -> {args.plot}")
    if refused:  # one line, as every refusal (the reasons are in the output, one line each)
        print(f"rtdpd: error: {refusal(verdict, args.flights, args.output, json=args.json)}", file=sys.stderr)
        return EXIT_FAILED
    for reason in verdict.reasons:
        print(f"rtdpd: warning: {reason}", file=sys.stderr)
    return EXIT_OK


# --------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rtdpd",
        description="RTDP velocity-profile transport for multi-rotors. `rtdpd COMMAND --help` for each command.",
        epilog="examples:\n"
        "  rtdpd demo --lambda 0.7 --distance 250\n"
        "  rtdpd simulate --lambda 0.2,0.5,0.7 --plot figure8.png\n"
        "  rtdpd status --socket /run/rtdpd/rtdpd.sock",
    )
    parser.add_argument("--version", action="version", version=f"rtdpd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_plan(sub)
    _add_simulate(sub)
    _add_sim_vehicle(sub)
    _add_daemon(sub)
    _add_calibrate(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args: argparse.Namespace | None = None
    print_names_as_typed()
    try:
        args = parser.parse_args(argv)
        refuse_empty_names(parser, args)  # --plot "" is a mistake, not "no plot"
        if getattr(args, "run", None) is None:
            raise UsageError("a command is required (try: rtdpd plan --lambda 0.7 --distance 250)")
        return int(args.run(args))
    except UsageError as exc:
        return _fatal("usage", exc, argv, args)
    except ConfigError as exc:
        return _fatal("config", exc, argv, args)
    except PlanInfeasible as exc:
        return _fatal("plan", exc, argv, args)
    except RtdpdError as exc:
        return _fatal("failed", exc, argv, args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `rtdpd plan | head`
        sys.stderr.close()
        return EXIT_OK
    except Exception as exc:  # a bug: still one line (JSON with its traceback in service mode)
        import os

        if os.environ.get("RTDPD_TRACEBACK"):
            raise
        return _fatal("bug", exc, argv, args, f"{type(exc).__name__}: {exc}")


def _fatal(
    kind: str, exc: BaseException, argv: Sequence[str] | None, args: argparse.Namespace | None, text: str | None = None
) -> int:
    """One line on stderr (a JSON log line in service mode: rtdpd.service.fatal); the exit status."""
    from rtdpd.service.fatal import report, service_mode

    service = service_mode(argv, getattr(args, "json_logs", None))
    return report(kind, text or str(exc), service=service, command=getattr(args, "command", None), exc=exc)
