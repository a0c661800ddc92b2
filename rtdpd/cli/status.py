"""``rtdpd status [--follow]``: what the daemon is doing and why, once or every 0.5 s.

Light: the formatter is imported only after the daemon answered, so a missing daemon or a
refusal is told without loading it.
"""

from __future__ import annotations

import argparse
import sys

from rtdpd.cli import client, options
from rtdpd.cli.parser import EXIT_OK, Commands

FOLLOW_PERIOD_S = 0.5


def add(sub: Commands) -> None:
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
    options.add_client_options(s, json_what="the status as one JSON object, every field")
    s.add_argument("--follow", action="store_true", help="print again every 0.5 s until Ctrl-C (default: once)")
    s.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import shutil
    import time

    redraw = args.follow and not args.json and sys.stdout.isatty()  # on a terminal: in place
    drawn = 0
    while True:
        status = client.ask(args, {"cmd": "status"}, pick="status")["status"]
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
        time.sleep(FOLLOW_PERIOD_S)
