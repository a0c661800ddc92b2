"""The request rules (rtdpd.service.request_rules) and the control package's shape: one set of
field rules for the socket, the ground station and the CLI; a light client; the commands table."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from typing import Any

import pytest

from rtdpd.errors import RequestError
from rtdpd.service import control
from rtdpd.service import request_rules as rules
from rtdpd.service.control.commands import COMMANDS, command_of
from rtdpd.service.request_rules import Limits, MissionRequest, Names, mission_request

LIMITS = Limits(default_lambda=0.6, takeoff_altitude_m=10.0, arrival_tolerance_m=0.3, max_goal_distance_m=5000.0)


def test_a_start_request_becomes_a_mission_request_with_the_config_defaults() -> None:
    got = mission_request({"cmd": "mission.start", "goal": [250, 0]}, LIMITS)
    assert got == MissionRequest(0.6, (250.0, 0.0), 10.0)
    full = {"lambda": 0.7, "goal": [-200, 5.5], "alt": 15, "takeoff": True, "release_at_goal": True}
    full |= {"land": True, "return": True, "lambda_return": 0.9}
    assert mission_request(full, LIMITS) == MissionRequest(0.7, (-200.0, 5.5), 15.0, True, True, True, True, 0.9)
    gps = mission_request({"goal_gps": [47.4, 8.5]}, LIMITS, gps=lambda lat, lon: (lat * 10, lon * 10))
    assert gps.goal_ne_m == (474.0, 85.0)


@pytest.mark.parametrize(
    ("req", "error"),
    [
        ({"goal": [10, 0], "lambda": 1.01}, "'lambda' must be within [0, 1], got 1.01"),
        ({"goal": [10, 0], "lambda": True}, "'lambda' must be a finite number, got True"),
        ({"goal": [10, 0], "alt": 0.5}, "'alt' must be within [1, 500], got 0.5"),
        ({"goal": [10, 0], "land": 1}, "'land' must be true or false, got 1"),
        ({"goal": [10, 0], "lambda_return": 0.5}, "'lambda_return' needs 'return': true (it is the return leg's λ)"),
        ({"goal": [10, 0], "return": True, "lambda_return": -1}, "'lambda_return' must be within [0, 1], got -1"),
        ({"goal": [10]}, "'goal' must be [north_m, east_m], got [10]"),
        ({"goal": [10, 2e5]}, "'goal[1]' must be a finite number of metres (|x| <= 100 km), got 200000.0"),
        ({"goal": [10, 0], "goal_gps": [1, 2]}, "give 'goal' or 'goal_gps', not both"),
        ({"goal_gps": [91, 0]}, "'goal_gps' is not a position on Earth: [91, 0]"),
        ({"goal": [0.1, 0.1]}, "'goal': the goal is where the vehicle already is (within 0.3 m"),
        ({"goal": [4000, 4000]}, "'goal': the goal is 5657 m away; at most 5000 m (mission.max_goal_distance_m)"),
    ],
)
def test_every_start_rule_names_its_field(req: dict[str, Any], error: str) -> None:
    with pytest.raises(RequestError) as err:
        mission_request(req, LIMITS, gps=lambda lat, lon: (lat, lon))
    assert str(err.value).startswith(error), str(err.value)


def test_the_names_are_whoever_asked() -> None:
    names = Names({"lambda": "param1 (lambda)"}, {"return": "flag 4"})
    with pytest.raises(RequestError, match=r"^param1 \(lambda\) must be within \[0, 1\], got 2$"):
        mission_request({"goal": [10, 0], "lambda": 2}, LIMITS, names)
    with pytest.raises(RequestError, match=r"^'lambda_return' needs flag 4 "):
        mission_request({"goal": [10, 0], "lambda_return": 0.2}, LIMITS, names)


def test_a_gps_goal_needs_a_converter_and_stays_within_reach() -> None:
    with pytest.raises(RequestError, match="cannot be used here"):
        rules.goal({"goal_gps": [47.4, 8.5]})
    with pytest.raises(RequestError, match="is 200 km away; at most 100 km"):
        rules.goal({"goal_gps": [47.4, 8.5]}, gps=lambda lat, lon: (200_000.0, 0.0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lam": float("nan")},
        {"lam": 1.5},
        {"goal_ne_m": (float("inf"), 0.0)},
        {"altitude_m": 0.0},
        {"lambda_return": 0.5},  # without return_home
        {"lambda_return": 2.0, "return_home": True},
    ],
)
def test_a_mission_request_cannot_hold_what_the_rules_refuse(kwargs: dict[str, Any]) -> None:
    args: dict[str, Any] = {"lam": 0.5, "goal_ne_m": (100.0, 0.0)} | kwargs
    with pytest.raises(RequestError):
        MissionRequest(**args)


def test_the_cli_lambda_type_is_the_same_rule_in_the_clis_words() -> None:
    parse = rules.lambda_arg("--lambda")
    assert parse("0.25") == 0.25 and parse("1") == 1.0
    for text, said in (
        ("1.5", "--lambda must be within [0.0, 1.0], got 1.5"),
        ("nan", "--lambda must be a finite number, got 'nan'"),
        ("x", "--lambda must be a number, got 'x'"),
    ):
        with pytest.raises(argparse.ArgumentTypeError) as err:
            parse(text)
        assert str(err.value) == said
    p = argparse.ArgumentParser(exit_on_error=False)
    p.add_argument("--lambda-return", type=rules.lambda_arg("--lambda-return"))
    assert p.parse_args(["--lambda-return", "0.9"]).lambda_return == 0.9


def test_the_commands_table_holds_each_command_once_with_its_fields() -> None:
    assert list(COMMANDS) == ["mission.start", "mission.goal", "mission.lambda", "mission.abort", "status", "gripper"]
    assert COMMANDS["mission.lambda"].fields == {"lambda"}
    assert command_of({"cmd": "gripper", "action": "grab", "force": True}) is COMMANDS["gripper"]
    with pytest.raises(RequestError, match=r"unknown field\(s\) for mission\.abort: lambda"):
        command_of({"cmd": "mission.abort", "lambda": 0.5})


def test_every_old_name_of_the_control_module_is_still_there() -> None:
    for name in control.__all__:
        assert getattr(control, name) is not None, name
    from rtdpd.service.control import ControlServer, RequestError, exchange, handle_request, request

    assert ControlServer.__module__ == "rtdpd.service.control.server"
    assert RequestError is control.RequestError and callable(handle_request) and callable(request) and exchange
    with pytest.raises(AttributeError):
        _ = control.no_such_name  # type: ignore[attr-defined]


def test_the_client_loads_neither_asyncio_nor_the_server() -> None:
    probe = (
        "import json, sys\n"
        "from rtdpd.service.control import request\n"
        "try:\n    request('/nonexistent/rtdpd.sock', {'cmd': 'status'})\n"
        "except Exception as exc:\n    said = type(exc).__name__\n"
        "print(json.dumps([said, sorted(sys.modules)]))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    said, modules = json.loads(out.stdout)
    assert said == "ControlError"
    heavy = {"asyncio", "numpy", "yaml", "rtdpd.config", "rtdpd.service.control.server", "rtdpd.service.daemon"}
    assert heavy.isdisjoint(modules), sorted(heavy & set(modules))
