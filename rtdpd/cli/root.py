"""The root of the command line: the ``rtdpd`` parser with every command family's sub-commands,
and :func:`main`, which runs one and ends every failure with one line and its exit status.

Exit status: 0 done; 1 a plan the airframe cannot fly, a daemon that cannot be reached or that
refuses, any other failure; 2 a bad flag or config value (one line naming the flag or key);
130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from rtdpd import __version__
from rtdpd.cli.names import print_names_as_typed, refuse_empty_names
from rtdpd.cli.parser import EXIT_OK, Commands, Parser
from rtdpd.errors import ConfigError, PlanInfeasible, RtdpdError, UsageError

#: Every command, in the order ``rtdpd --help`` lists them: its module in rtdpd.cli and the
#: function there that adds it. A module is imported only when its command is built.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("plan", "add"),
    "simulate": ("simulate", "add"),
    "sim-vehicle": ("sim_vehicle", "add"),
    "serve": ("serve", "add"),
    "mission": ("mission", "add"),
    "status": ("status", "add"),
    "gripper": ("mission", "add_gripper"),
    "plot": ("logs", "add_plot"),
    "demo": ("serve", "add_demo"),
    "completion": ("completion", "add"),
    "calibrate": ("calibrate", "add"),
}


def _adder(name: str) -> Callable[[Commands], None]:
    module, function = COMMANDS[name]
    add: Callable[[Commands], None] = getattr(importlib.import_module(f"rtdpd.cli.{module}"), function)
    return add


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command; or ``only`` that one (what :func:`main` parses a command's arguments with:
    ``rtdpd status`` need not build the other ten)."""
    parser = Parser(
        prog="rtdpd",
        description="RTDP velocity-profile transport for multi-rotors. `rtdpd COMMAND --help` for each command.",
        epilog="examples:\n"
        "  rtdpd demo --lambda 0.7 --distance 250\n"
        "  rtdpd simulate --lambda 0.2,0.5,0.7 --plot figure8.png\n"
        "  rtdpd status --socket /run/rtdpd/rtdpd.sock",
    )
    parser.add_argument("--version", action="version", version=f"rtdpd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        if only is None or name == only:
            _adder(name)(sub)
    return parser


def _command(argv: Sequence[str] | None) -> str | None:
    """The command when it is the first word (``rtdpd status ...``); else None (``rtdpd --help``,
    no command, a misspelt one): then every command is built, for the list and the choices."""
    words = sys.argv[1:] if argv is None else argv
    return words[0] if words and words[0] in COMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status (see the module's docstring)."""
    parser = build_parser(_command(argv))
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
