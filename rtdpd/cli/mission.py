"""``rtdpd mission start|goal|lambda|abort`` and ``rtdpd gripper``: commands to the running daemon.

Each builds one request and sends it with :func:`rtdpd.cli.client.ask`; the daemon checks it
(its reply's refusal is the command's error). Nothing heavy is imported.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from rtdpd.cli import client, options
from rtdpd.cli.parser import EXIT_OK, Commands, Parser
from rtdpd.cli.values import pair
from rtdpd.service.request_rules import lambda_arg


def add(sub: Commands) -> None:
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
    options.add_client_options(m)
    msub = m.add_subparsers(dest="mission_cmd", metavar="ACTION", parser_class=Parser, required=True)
    actions = (_add_start(msub), _add_goal(msub), _add_lambda(msub), _add_abort(msub))
    for action in actions:
        options.add_client_options(action, after_action=True)
    m.set_defaults(run=run)


def _add_start(msub: Commands) -> argparse.ArgumentParser:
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
    options.add_lambda_option(start, "the daemon's planner.default_lambda")
    where = start.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--goal",
        type=pair("--goal"),
        metavar="N,E",
        help="B in metres north,east of here (this or --goal-gps is required)",
    )
    where.add_argument(
        "--goal-gps",
        type=pair("--goal-gps"),
        metavar="LAT,LON",
        help="B in WGS-84 degrees (this or --goal is required)",
    )
    options.add_alt_option(start, "take-off altitude in m")
    start.add_argument(
        "--takeoff", action="store_true", help="arm and take off first (default: the vehicle is already in the air)"
    )
    options.add_release_option(start, "release the payload at B (default: keep it; needs gripper.backend)")
    options.add_land_option(start, "land at the end: at B, or at A with --return (default: hand back to PX4 in Hold)")
    options.add_return_options(
        start,
        "fly back to A after B, replanned without the payload once it was released (default: stay at B)",
        "λ of the return leg in [0, 1] (default: the outbound leg's λ; needs --return)",
    )
    return start


def _add_goal(msub: Commands) -> argparse.ArgumentParser:
    goal = msub.add_parser(
        "goal",
        help="move the goal mid-flight (metres north,east of the mission start)",
        description="Move B while a transport flies; the mission replans from where the vehicle is.",
        epilog="examples:\n  rtdpd mission goal 300,20\n  rtdpd mission goal -50,-20      # 50 m south, 20 m west\n"
        "  rtdpd mission goal --gps 47.3999,8.5460 --json",
    )
    goal.add_argument(
        "goal",
        type=pair("goal"),
        metavar="N,E",
        help="the new B: metres north,east of the mission start (LAT,LON degrees with --gps)",
    )
    goal.add_argument("--gps", action="store_true", help="the goal is LAT,LON in WGS-84 degrees (default: metres)")
    return goal


def _add_lambda(msub: Commands) -> argparse.ArgumentParser:
    lam = msub.add_parser(
        "lambda",
        help="change λ mid-flight",
        description="Change the energy/time weight of the transport in flight.",
        epilog="examples:\n  rtdpd mission lambda 0.5\n  rtdpd mission lambda 1 --json",
    )
    lam.add_argument("lam", type=lambda_arg("lambda"), metavar="L", help="the new λ in [0, 1]")
    return lam


def _add_abort(msub: Commands) -> argparse.ArgumentParser:
    return msub.add_parser(
        "abort",
        help="stop the transport: the vehicle holds where it is",
        description="End the transport: PX4 is commanded to Hold (if it is still in OFFBOARD). "
        "With no mission running it says so and commands nothing.",
        epilog="examples:\n  rtdpd mission abort\n  rtdpd mission abort --socket /run/rtdpd/rtdpd.sock --json",
    )


def start_request(args: argparse.Namespace) -> client.Message:
    """``mission.start`` as the flags ask it; what is omitted the daemon's configuration supplies."""
    payload: client.Message = {"cmd": "mission.start"}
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
    return payload


def _start(args: argparse.Namespace) -> str:
    reply = client.ask(args, start_request(args))
    return f"mission started ({reply.get('state')})"


def _goal(args: argparse.Namespace) -> str:
    client.ask(args, {"cmd": "mission.goal", ("goal_gps" if args.gps else "goal"): list(args.goal)})
    if args.gps:
        return f"goal now {args.goal[0]:.7f}, {args.goal[1]:.7f}"
    return f"goal now {args.goal[0]:g} m north, {args.goal[1]:g} m east of the start"


def _lambda(args: argparse.Namespace) -> str:
    client.ask(args, {"cmd": "mission.lambda", "lambda": args.lam})
    return f"λ now {args.lam:g}"


def _abort(args: argparse.Namespace) -> str:
    reply = client.ask(args, {"cmd": "mission.abort"})
    return str(reply.get("result") or f"aborted ({reply.get('state')})")


_ACTIONS: dict[str, Callable[[argparse.Namespace], str]] = {
    "start": _start,
    "goal": _goal,
    "lambda": _lambda,
    "abort": _abort,
}


def run(args: argparse.Namespace) -> int:
    said = _ACTIONS[args.mission_cmd](args)
    if not args.json:
        print(said)
    return EXIT_OK


def add_gripper(sub: Commands) -> None:
    g = sub.add_parser(
        "gripper",
        help="grab or release the payload through the daemon",
        description="Command the gripper (gripper.backend) through the running daemon.",
        epilog="examples:\n  rtdpd gripper status\n  rtdpd gripper release --json\n  rtdpd gripper release --force",
    )
    g.add_argument("action", choices=("grab", "release", "status"), help="what the gripper is to do (or report)")
    options.add_force_option(
        g,
        "release even in flight (take-off, transport, hand-back): the payload drops; logged as a "
        "warning, and the mission flies on without it (default: refused in flight)",
    )
    options.add_client_options(g)
    g.set_defaults(run=run_gripper)


def run_gripper(args: argparse.Namespace) -> int:
    reply = client.ask(args, {"cmd": "gripper", "action": args.action, **({"force": True} if args.force else {})})
    if not args.json:
        from rtdpd.service.status_text import number as shown  # after the reply (see rtdpd.cli.status)

        print(f"gripper {reply.get('gripper')}: {reply.get('reply')} (settle {shown(reply.get('settle_s'), 's')})")
    return EXIT_OK
