"""Options several commands share, each defined once: its flag, type, metavar and destination
here, its help (where commands mean it differently) given by the command.

Every option's help gives its unit and default (or the config key that supplies it); a test
holds that. Options that name a file are marked (:func:`file_arg`) for shell completion and
for :func:`rtdpd.cli.names.refuse_empty_names`.
"""

from __future__ import annotations

import argparse

from rtdpd.cli.values import LAMBDA, integer, lambdas, number
from rtdpd.config import Config, bundled_airframes
from rtdpd.service.request_rules import ALTITUDE, lambda_arg

DEFAULT_CONFIG_HELP = "YAML configuration (default: the embedded DJI F550, config/rtdpd.yaml)"
_FILE = {"bash": "_shtab_compgen_files", "zsh": "_files", "tcsh": "f"}  # shtab.FILE, without importing shtab
_DIRECTORY = {"bash": "_shtab_compgen_dirs", "zsh": "_files -/", "tcsh": "d"}  # shtab.DIRECTORY
LAMBDA_MEANING = "energy/time weight λ in [0, 1]: 1 least energy, 0 least time"
_REPLY_JSON = "the daemon's reply as one JSON object, a refusal's too (ok false, exit status 1)"


def file_arg(action: argparse.Action, directory: bool = False) -> argparse.Action:
    """Mark an option that names a file (or directory) for shell completion."""
    setattr(action, "complete", _DIRECTORY if directory else _FILE)  # noqa: B010 (shtab reads this attribute)
    return action


def add_config_options(p: argparse.ArgumentParser, config_help: str = DEFAULT_CONFIG_HELP) -> None:
    """--config and --airframe, the same on every command that flies or plans."""
    add_config_file_option(p, config_help)
    file_arg(
        p.add_argument(
            "--airframe",
            metavar="NAME|PATH",
            help=f"airframe laid over the configuration: a bundled one ({', '.join(bundled_airframes())}) "
            "or an airframe YAML file (config/airframes/); default: none, the configuration's own airframe",
        )
    )


def add_config_file_option(p: argparse.ArgumentParser, help: str, *, keep_given: bool = False) -> None:
    """--config F, the YAML configuration (``help`` says what the command reads from it);
    ``keep_given``: absent, it leaves what an earlier --config set (see add_client_options)."""
    file_arg(p.add_argument("--config", metavar="F", help=help, default=argparse.SUPPRESS if keep_given else None))


def add_distance_option(
    p: argparse.ArgumentParser, lo: float, hi: float, *, lo_open: bool = False, metavar: str | None = None
) -> None:
    """--distance, the journey A→B in m (250 unless given), within the command's range."""
    p.add_argument(
        "--distance",
        type=number("--distance", lo, hi, lo_open=lo_open),
        default=250.0,
        metavar=metavar,
        help="journey length A→B in m (default: %(default)g)",
    )


def add_planner_options(p: argparse.ArgumentParser, *, vmax: bool = False, payload: bool = False) -> None:
    """The journey and the planner's grid, shared by ``plan`` and ``simulate``: each flag
    replaces its ``planner.*`` (or ``payload.*``) key, so the defaults are the configuration's."""
    d = Config()
    add_distance_option(p, 0.0, 100_000.0, lo_open=True, metavar="M")
    p.add_argument(
        "--interval",
        type=number("--interval", 0.01, 100.0),
        metavar="M",
        help=f"distance interval Δx in m (default: planner.interval_m, {d.planner.interval_m:g} embedded)",
    )
    p.add_argument(
        "--horizon",
        type=integer("--horizon", 1, 200),
        metavar="N",
        help=f"stages per planning horizon (default: planner.horizon_stages, {d.planner.horizon_stages} embedded)",
    )
    p.add_argument(
        "--dv",
        type=number("--dv", 0.01, 5.0),
        metavar="M/S",
        help=f"velocity interval Δv in m/s (default: planner.dv_mps, {d.planner.dv_mps:g} embedded)",
    )
    if vmax:
        p.add_argument(
            "--vmax",
            type=number("--vmax", 0.0, 40.0, lo_open=True),
            metavar="M/S",
            help=f"largest planned speed in m/s (default: planner.v_max_mps, {d.planner.v_max_mps:g} embedded)",
        )
    if payload:
        p.add_argument(
            "--payload-mass",
            type=number("--payload-mass", 0.0, 50.0),
            metavar="KG",
            help=f"payload mass in kg, carried with its drag when > 0 (payload.attached auto); Table 1: 0.586 "
            f"(default: payload.mass_kg, {d.payload.mass_kg:g} embedded)",
        )


def planner_changes(args: argparse.Namespace) -> dict[str, float | int]:
    """The ``planner`` keys the shared planner flags replace (only those given)."""
    changes = {
        "interval_m": args.interval,
        "horizon_stages": args.horizon,
        "dv_mps": args.dv,
        "v_max_mps": getattr(args, "vmax", None),
    }
    return {k: v for k, v in changes.items() if v is not None}


def add_json_option(p: argparse.ArgumentParser, what: str, *, keep_given: bool = False) -> None:
    """--json: one JSON object for machines instead of the text for people (``what`` it prints)."""
    default = argparse.SUPPRESS if keep_given else False
    p.add_argument("--json", action="store_true", help=f"print {what} (default: text)", default=default)


def add_lambda_option(
    p: argparse.ArgumentParser, default: str, *, value: float | None = None, many: bool = False
) -> None:
    """--lambda, the one definition every command uses: ``default`` says where an omitted λ comes
    from; ``value`` is it when the command has its own; ``many`` (simulate) takes a comma list,
    repeatable, into ``lams`` (else one λ into ``lam``)."""
    if many:
        text = f"λ in [0, 1]; repeat or comma-separate to overlay several flights (default: {default})"
    else:
        text = f"{LAMBDA_MEANING} (default: {default})"
    p.add_argument(
        "--lambda",
        dest="lams" if many else "lam",
        type=lambdas if many else LAMBDA,
        action="append" if many else "store",
        default=None if many else value,
        metavar="L[,L...]" if many else "L",
        help=text,
    )


def add_return_options(p: argparse.ArgumentParser, return_help: str, lambda_help: str) -> None:
    """--return (into ``return_home``) and --lambda-return, of ``plan``'s check and ``mission start``."""
    p.add_argument("--return", dest="return_home", action="store_true", help=return_help)
    p.add_argument(
        "--lambda-return",
        dest="lambda_return",
        type=lambda_arg("--lambda-return"),
        metavar="L",
        help=lambda_help,
    )


def add_release_option(p: argparse.ArgumentParser, help: str) -> None:
    """--release-at-goal: the payload released at B (``help`` says what else it means there)."""
    p.add_argument("--release-at-goal", action="store_true", help=help)


def add_land_option(p: argparse.ArgumentParser, help: str) -> None:
    """--land: land at the end of a mission (at B, or at A with --return)."""
    p.add_argument("--land", action="store_true", help=help)


def add_alt_option(p: argparse.ArgumentParser, what: str) -> None:
    """--alt, the take-off height in m (``what`` it is used for); default service.takeoff_altitude_m."""
    p.add_argument(
        "--alt",
        type=ALTITUDE.arg_type("--alt"),
        metavar="M",
        help=f"{what} (default: service.takeoff_altitude_m, {Config().service.takeoff_altitude_m:g} embedded)",
    )


def add_plot_option(p: argparse.ArgumentParser, help: str) -> None:
    """--plot PNG: a figure file (``help`` says of what), its format checked before any work."""
    file_arg(p.add_argument("--plot", metavar="PNG", help=help))


def add_force_option(p: argparse.ArgumentParser, help: str) -> None:
    """--force: do what a check would refuse (``help`` says what, and what the refusal is)."""
    p.add_argument("--force", action="store_true", help=help)


def add_output_option(p: argparse.ArgumentParser, metavar: str, help: str) -> None:
    """-o/--output, the file a command writes (required)."""
    file_arg(p.add_argument("-o", "--output", required=True, metavar=metavar, help=help))


def add_client_options(p: argparse.ArgumentParser, *, after_action: bool = False, json_what: str = _REPLY_JSON) -> None:
    """--config, --socket and --json of the commands that talk to the daemon, defined once. After
    an action (``mission start ... --socket X``) they do not reset what was given before it."""
    add_config_file_option(
        p,
        "YAML configuration whose service.socket_path names the socket "
        f"(default: the embedded one, {Config().service.socket_path})",
        keep_given=after_action,
    )
    socket_help = "control socket path (default: service.socket_path of --config)"
    default = argparse.SUPPRESS if after_action else None
    file_arg(p.add_argument("--socket", metavar="PATH", help=socket_help, default=default))
    add_json_option(p, json_what, keep_given=after_action)
