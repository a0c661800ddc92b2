"""``rtdpd sim-vehicle``: the PX4-like MAVLink test vehicle, on UDP or a pty, until Ctrl-C."""

from __future__ import annotations

import argparse

from rtdpd.cli import options
from rtdpd.cli.configured import load
from rtdpd.cli.parser import EXIT_OK, Commands
from rtdpd.cli.values import integer, number
from rtdpd.config import Config


def add(sub: Commands) -> None:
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
        type=number("--speed-factor", 0.1, 50.0),
        metavar="X",
        default=1.0,
        help="physics speed-up (default: %(default)g; rtdpd serve needs 1: it judges telemetry on the real clock)",
    )
    p.add_argument(
        "--warmup",
        type=number("--warmup", 0.0, 120.0),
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
        type=integer("--gcs-port", 1, 65535),
        metavar="N",
        help="also stream to a ground station's udpin port on the --listen host, as PX4's 14550 (default: none)",
    )
    p.add_argument(
        "--serial", metavar="PATH", help="serve the offboard link on a pty linked at PATH instead of UDP (default: UDP)"
    )
    p.add_argument(
        "--baud",
        type=integer("--baud", 1200, 4_000_000),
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
    options.add_config_options(p)
    p.set_defaults(run=run)


def _px4_param(text: str) -> tuple[str, int | float]:
    from rtdpd.errors import InvalidArgument
    from rtdpd.sim.vehicle.param_set import parse_assignment
    from rtdpd.sim.vehicle.px4 import default_params

    try:
        return parse_assignment(text, default_params())
    except InvalidArgument as exc:
        raise argparse.ArgumentTypeError(f"--param {text if len(text) <= 60 else text[:57] + '...'}: {exc}") from exc


def _loopback(text: str) -> str:
    from rtdpd.sim.vehicle import VehicleLinkError, parse_udp_address

    try:
        host, port = parse_udp_address(text)
    except VehicleLinkError as exc:
        raise argparse.ArgumentTypeError(f"--listen: {exc}") from exc
    return f"{host}:{port}"


def run(args: argparse.Namespace) -> int:
    import os
    import signal
    import threading

    from rtdpd.sim.vehicle import SerialEndpoint, TestVehicle

    cfg = load(args)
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
