"""``rtdpd plot``: a flight log drawn as the panels of the paper's Figure 15, PX4's ULog beside it."""

from __future__ import annotations

import argparse

from rtdpd import files
from rtdpd.cli import options
from rtdpd.cli.parser import EXIT_OK, Commands


def add_plot(sub: Commands) -> None:
    pl = sub.add_parser(
        "plot",
        help="draw a flight log (the panels of the paper's Figure 15)",
        epilog="examples:\n  rtdpd plot flights/flight-20260101-120000.csv -o flight.png\n"
        "  rtdpd plot --ulog px4/log_12.ulg flights/flight-20260101-120000.csv -o flight.png",
    )
    options.file_arg(pl.add_argument("flight", metavar="FLIGHT.csv", help="a flight log written by serve or demo"))
    options.add_output_option(pl, "PNG", "the figure to write (required)")
    options.file_arg(
        pl.add_argument(
            "--ulog",
            metavar="LOG.ulg",
            help="overlay PX4's own battery power and velocity from its ULog (needs rtdpd[ulog]; default: none)",
        )
    )
    pl.set_defaults(run=run_plot)


def run_plot(args: argparse.Namespace) -> int:
    from rtdpd.io.flightlog_read import read_flight_log
    from rtdpd.plots import plot_flight_log

    args.output = str(files.check_output(args.output, files.PLOT_FORMATS, "-o"))  # before any work
    ulog = None
    if args.ulog:
        from rtdpd.io.ulog import read_ulog

        ulog = read_ulog(args.ulog)
    plot_flight_log(read_flight_log(args.flight), args.output, source=str(args.flight), ulog=ulog)
    print(f"plot -> {args.output}")
    return EXIT_OK
