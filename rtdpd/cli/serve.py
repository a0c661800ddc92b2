"""``rtdpd serve`` (the onboard daemon) and ``rtdpd demo`` (test vehicle, daemon and one mission
in one process). Both own the process: its logging, and (through the service) its settings."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rtdpd.cli import options
from rtdpd.cli.configured import load, source, validated
from rtdpd.cli.parser import EXIT_OK, Commands


def add(sub: Commands) -> None:
    p = sub.add_parser(
        "serve",
        help="run the onboard daemon",
        description="Open the control socket, connect to PX4 (link.url), wait for its health, then serve "
        "missions. `rtdpd status` answers from the first moment, saying what the daemon is waiting for.",
        epilog="examples:\n"
        "  rtdpd serve --config /etc/rtdpd/rtdpd.yaml\n"
        "  rtdpd serve --config sitl.yaml --airframe sih_quadx --json-logs",
    )
    options.add_config_options(p, "YAML configuration (on the drone: /etc/rtdpd/rtdpd.yaml; default: the embedded one)")
    p.add_argument(
        "--json-logs",
        action="store_true",
        help="JSON lines even on a terminal (default: JSON under systemd or when stderr is not a terminal)",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Everything plan would refuse is refused first: before logging, the socket or the link.
    cfg = validated(load(args), source(args))

    import asyncio

    from rtdpd.service.logs import configure, event_logger, route_mavsdk_log
    from rtdpd.service.serve import serve
    from rtdpd.service.startup import startup_fields

    log = event_logger(configure(True if args.json_logs else None))
    route_mavsdk_log(log, cfg.link.mavsdk_log_level)
    log("service.start", **startup_fields(cfg, args.config, args.airframe))
    asyncio.run(serve(cfg, log))
    return EXIT_OK


def add_demo(sub: Commands) -> None:
    demo = sub.add_parser(
        "demo",
        help="test vehicle + daemon + one mission, in one process",
        epilog="examples:\n"
        "  rtdpd demo --lambda 0.7 --distance 250\n"
        "  rtdpd demo --airframe sih_quadx --log-dir /tmp/flights\n"
        "  rtdpd demo --distance 100 --json | jq '.energy_measured_j, .energy_predicted_j'",
    )
    options.add_lambda_option(demo, "%(default)g", value=0.7)
    options.add_distance_option(demo, 1.0, 5000.0)
    options.file_arg(
        demo.add_argument(
            "--log-dir", default="flights", help="where the flight log and its plot go (default ./flights)"
        ),
        directory=True,
    )
    options.add_json_option(demo, "the mission's summary as one JSON object")
    options.add_config_options(demo)
    demo.set_defaults(run=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    import asyncio

    from rtdpd.service.demo import progress_line, run_demo
    from rtdpd.service.logs import configure, event_logger, route_mavsdk_log

    cfg = load(args)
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
    _print_demo(args, summary)
    return EXIT_OK


def _print_demo(args: argparse.Namespace, summary: dict[str, Any]) -> None:
    """The flight's plot beside its log, then the summary: one JSON object, or lines for people."""
    log_path = summary.get("log")
    png = None
    if log_path:
        from rtdpd.io.flightlog_read import read_flight_log
        from rtdpd.plots import plot_flight_log

        png = str(Path(str(log_path)).with_suffix(".png"))
        plot_flight_log(read_flight_log(str(log_path)), png, source=str(log_path))
    summary["plot"] = png
    if args.json:
        print(json.dumps(summary, default=str))
        return
    sp = summary.get("setpoints", {})
    print(
        f"demo: λ = {args.lam:g}, {args.distance:g} m: time {summary.get('time_s')} s, "
        f"{summary.get('remaining_m')} m from B, {summary.get('replans')} replans, "
        f"set-point gaps max {sp.get('gap_ms_max', float('nan')):.1f} ms / "
        f"p99 {sp.get('gap_ms_p99', float('nan')):.1f} ms"
    )
    print(f"energy: {energy_line(summary)}")
    if log_path:
        print(f"flight log -> {log_path}\nplot -> {png}")


def energy_line(summary: dict[str, object]) -> str:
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
