"""``rtdpd calibrate``: the airframe's drag and power coefficient fitted to flights with measured
current, written as an airframe overlay for --airframe, unless a check refuses the fit."""

from __future__ import annotations

import argparse
import json
import sys

from rtdpd import files
from rtdpd.cli import options
from rtdpd.cli.configured import load, validated
from rtdpd.cli.parser import EXIT_FAILED, EXIT_OK, Commands
from rtdpd.cli.values import number
from rtdpd.config import config_source, load_config
from rtdpd.errors import UsageError


def add(sub: Commands) -> None:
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
    flights = p.add_argument("flights", nargs="+", metavar="FLIGHT.csv", help="flight logs written by serve or demo")
    options.file_arg(flights)
    options.add_output_option(p, "YAML", "airframe overlay to write (required)")
    options.add_config_options(p, "YAML configuration the flights were flown with (default: the embedded DJI F550)")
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
        type=number("--power-lag", -2.0, 2.0),
        metavar="S",
        help="delay of the logged power behind the logged velocity in s (default: estimated from the flights)",
    )
    options.file_arg(
        p.add_argument(
            "--no-payload",
            action="append",
            default=[],
            metavar="FLIGHT.csv",
            help="a flight of those given that carried no payload; repeatable (default: as payload.attached says)",
        )
    )
    options.add_json_option(p, "one JSON object: parameters before/after/σ, rms_w, samples used and skipped per file")
    options.add_plot_option(p, "draw measured and model power before/after (default: none)")
    options.add_force_option(
        p,
        "write the overlay even when a check refuses the fit (each reason then printed as a warning; "
        "default: a refused fit exits 1 and writes no overlay)",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rtdpd.calibration import fit_airframe, load_flight
    from rtdpd.calibration.checks import assess
    from rtdpd.calibration.overlay import OVERLAY_FORMATS, calibrated_config, overlay_text, write_overlay
    from rtdpd.calibration.report import json_report, refusal, text_report

    args.output = str(files.check_output(args.output, OVERLAY_FORMATS, "-o"))  # before any work
    if args.plot:
        args.plot = str(files.check_output(args.plot, files.PLOT_FORMATS, "--plot"))
    cfg = load(args)
    unknown = set(args.no_payload) - set(args.flights)
    if unknown:
        raise UsageError(f"--no-payload {sorted(unknown)[0]}: not one of the flights given")
    flights = [load_flight(f, cfg, payload_at_start=False if f in args.no_payload else None) for f in args.flights]
    fit = fit_airframe(flights, cfg, drag_mode=args.drag, fit_exponent=args.fit_exponent, power_lag_s=args.power_lag)
    validated(calibrated_config(cfg, fit), "the calibrated airframe")  # refused before anything is written
    verdict = assess(flights, fit, cfg, lag_estimated=args.power_lag is None)
    refused = bool(verdict.failed) and not args.force
    if not refused:
        warnings = verdict.reasons
        text = overlay_text(fit, args.flights, base=args.config, airframe=args.airframe, warnings=warnings)
        write_overlay(args.output, text)
        validated(load_config(args.config, airframe=args.output), config_source(args.config, args.output))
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
