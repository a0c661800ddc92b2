"""``rtdpd sim-vehicle --param NAME=VALUE`` (typed as PX4 types it) and values that begin with '-'
(goals south or west) on every command that takes them. No flight: parsing, an offline test
vehicle, and the CLI with the daemon's socket replaced by a recorder."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from support import free_udp_port

from rtdpd import cli
from rtdpd.cli import client
from rtdpd.config import Config
from rtdpd.errors import InvalidArgument
from rtdpd.sim.vehicle import TestVehicle
from rtdpd.sim.vehicle.param_set import (
    format_value,
    offboard_loss_note,
    param_table_lines,
    parse_assignment,
    start_lines,
    typed_value,
)
from rtdpd.sim.vehicle.px4 import PARAM_INT32, PARAM_REAL32, Param, default_params

TABLE = default_params()


# --------------------------------------------------------------------------- NAME=VALUE, typed


def test_an_int32_parameter_is_stored_as_the_integer_px4_reads_back() -> None:
    assert parse_assignment("COM_OBL_RC_ACT=4", TABLE) == ("COM_OBL_RC_ACT", 4)
    assert parse_assignment(" COM_OBL_RC_ACT = -1 ", TABLE) == ("COM_OBL_RC_ACT", -1)
    name, value = parse_assignment("COM_OBL_RC_ACT=4", TABLE)
    assert isinstance(value, int)
    param = Param(name, PARAM_INT32, value)
    # On the wire PX4 sends the INT32's bytes in PARAM_VALUE's float field (bytewise encoding):
    # MAVSDK's get_param_int decodes 4, never the 1082130432 of a float 4.0 taken as INT32 bytes.
    raw = param.wire_value()
    assert struct.unpack("<i", struct.pack("<f", raw))[0] == 4
    assert struct.unpack("<i", struct.pack("<f", 4.0))[0] == 1082130432


def test_a_float_parameter_is_rounded_to_float32_as_px4_stores_it() -> None:
    name, value = parse_assignment("MPC_XY_P=0.8", TABLE)
    assert name == "MPC_XY_P" and isinstance(value, float)
    assert value == struct.unpack("<f", struct.pack("<f", 0.8))[0] and value != 0.8
    assert parse_assignment("MPC_XY_VEL_MAX=12", TABLE) == ("MPC_XY_VEL_MAX", 12.0)
    assert parse_assignment("COM_OF_LOSS_T=5e-1", TABLE) == ("COM_OF_LOSS_T", 0.5)
    assert format_value(Param("MPC_XY_P", PARAM_REAL32, value)) == "0.8"


@pytest.mark.parametrize(
    ("text", "said"),
    [
        ("COM_OBL_RC_ACT=4.0", "COM_OBL_RC_ACT is an INT32 parameter: its value must be an integer, got '4.0'"),
        ("COM_OBL_RC_ACT=land", "INT32 parameter: its value must be an integer, got 'land'"),
        ("COM_OBL_RC_ACT=4294967296", "'4294967296' is outside [-2147483648, 2147483647]"),
        ("MPC_XY_P=fast", "MPC_XY_P is a FLOAT parameter: its value must be a number, got 'fast'"),
        ("MPC_XY_P=nan", "must be a finite float32, got 'nan'"),
        ("MPC_XY_P=1e39", "must be a finite float32, got '1e39'"),
        ("COM_OBL_RC_AC=4", "no parameter 'COM_OBL_RC_AC'; did you mean COM_OBL_RC_ACT"),
        ("com_obl_rc_act=4", "no parameter 'com_obl_rc_act'; did you mean COM_OBL_RC_ACT?"),
        ("QQQQ=1", "no parameter 'QQQQ'; see `rtdpd sim-vehicle --list-params`"),
        ("COM_OBL_RC_ACT", "expected NAME=VALUE"),
        ("COM_OBL_RC_ACT=", "expected NAME=VALUE"),
        ("=4", "expected NAME=VALUE"),
        ("COM_OBL_RC_ACT=" + "9" * 5000, "INT32 parameter: '999"),  # more digits than int() takes
        ("A" * 5000 + "=1", "no parameter 'AAA"),
    ],
)
def test_a_bad_assignment_names_what_is_wrong(text: str, said: str) -> None:
    with pytest.raises(InvalidArgument, match=None) as caught:
        parse_assignment(text, TABLE)
    assert said in str(caught.value)
    assert len(str(caught.value)) < 200  # a long value is cut in the message


def test_typed_value_keeps_each_type() -> None:
    assert typed_value(TABLE["NAV_RCL_ACT"], "+3") == 3
    assert typed_value(TABLE["NAV_RCL_ACT"], "-0000000000000002147483648") == -(2**31)
    assert typed_value(TABLE["BAT_LOW_THR"], "0.2") == pytest.approx(0.2, rel=1e-7)


def test_set_param_changes_what_the_vehicle_flies_and_serves() -> None:
    vehicle = TestVehicle(Config(), None)
    try:
        vehicle.set_param("COM_OBL_RC_ACT", 4)
        assert vehicle.params["COM_OBL_RC_ACT"].value == 4 and vehicle.params["COM_OBL_RC_ACT"].type == PARAM_INT32
        before = vehicle._ctrl.g.xy_p
        vehicle.set_param("MPC_XY_P", 0.5)
        assert vehicle._ctrl.g.xy_p == 0.5 != before  # a gain is taken at once, as a PARAM_SET's
        with pytest.raises(InvalidArgument, match="no parameter 'NOPE'"):
            vehicle.set_param("NOPE", 1)
    finally:
        vehicle.stop()


# --------------------------------------------------------------------------- the sim-vehicle command


def test_sim_vehicle_refuses_a_bad_param_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sim-vehicle", "--param", "COM_OBL_RC_AC=4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("rtdpd: error: --param COM_OBL_RC_AC=4: the test vehicle has no parameter")
    assert "COM_OBL_RC_ACT" in err
    assert cli.main(["sim-vehicle", "--param", "COM_OBL_RC_ACT=4.5"]) == 2
    assert "INT32" in capsys.readouterr().err


def test_list_params_shows_the_table_with_the_changes(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sim-vehicle", "--param", "COM_OBL_RC_ACT=4", "--param", "MPC_XY_P=0.8", "--list-params"]
    assert cli.main(argv) == 0
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines()}
    assert rows["COM_OBL_RC_ACT"] == ["INT32", "4"]
    assert rows["MPC_XY_P"] == ["FLOAT", "0.8"]
    assert rows["MAV_TYPE"] == ["INT32", "13"]  # the F550's six rotors, as the running vehicle sends
    assert rows["MPC_XY_VEL_P_ACC"] == ["FLOAT", "1.8"]
    assert len(rows) == len(param_table_lines(TABLE))


def test_the_last_of_repeated_params_wins() -> None:
    args = cli.build_parser().parse_args(["sim-vehicle", "--param", "COM_OBL_RC_ACT=3", "--param", "COM_OBL_RC_ACT=4"])
    assert args.params == [("COM_OBL_RC_ACT", 3), ("COM_OBL_RC_ACT", 4)]  # applied in order


def test_the_vehicle_says_when_serve_would_refuse_its_offboard_loss_action() -> None:
    table = default_params()
    note = offboard_loss_note(table, (3, 4))
    assert note is not None and "COM_OBL_RC_ACT is 0" in note and "--param COM_OBL_RC_ACT=4" in note
    assert "--param COM_OBL_RC_ACT=3" in (offboard_loss_note(table, (3, 7)) or "")
    table["COM_OBL_RC_ACT"].value = 4
    assert offboard_loss_note(table, (3, 4)) is None


def test_start_lines_name_each_parameter_set_once_in_its_type() -> None:
    table = default_params()
    table["COM_OBL_RC_ACT"].value = 4
    table["MPC_XY_P"].value = typed_value(table["MPC_XY_P"], "0.8")
    lines = start_lines(table, ["COM_OBL_RC_ACT", "MPC_XY_P", "COM_OBL_RC_ACT"], (3, 4))
    assert lines == ["parameters set: COM_OBL_RC_ACT = 4 (INT32), MPC_XY_P = 0.8 (FLOAT)"]
    assert start_lines(default_params(), [], (3, 4))[0].startswith("note: COM_OBL_RC_ACT is 0")


def test_sim_vehicle_without_the_param_prints_the_fix_at_start(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with open(out, "wb") as sink:
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtdpd", "sim-vehicle", "--listen", f"127.0.0.1:{free_udp_port()}"],
            stdout=sink,
            stderr=subprocess.STDOUT,
            env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"},
        )
    try:
        deadline = time.monotonic() + 60.0
        while "restart with" not in out.read_text() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)  # polling the child's output, bounded
        lines = out.read_text().splitlines()
    finally:
        proc.terminate()
        assert proc.wait(20) == 0
    assert lines[0].startswith("test vehicle streaming to 127.0.0.1:")
    assert lines[1] == (
        "note: COM_OBL_RC_ACT is 0, which rtdpd serve refuses (a lost companion would leave the vehicle flying); "
        "restart with --param COM_OBL_RC_ACT=4"
    )


# --------------------------------------------------------------------------- values that begin with '-'


@pytest.fixture
def sent(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """What the mission commands would send to the daemon (its answer: ok)."""
    requests: list[dict[str, Any]] = []

    def ask(args: Any, payload: dict[str, Any], *, pick: str | None = None) -> dict[str, Any]:
        requests.append(payload)
        return {"ok": True, "state": "taking off"}

    monkeypatch.setattr(client, "ask", ask)
    return requests


@pytest.mark.parametrize(
    ("argv", "key", "value"),
    [
        (["mission", "start", "--goal", "-200,0"], "goal", [-200.0, 0.0]),
        (["mission", "start", "--goal", "-1.5,-2"], "goal", [-1.5, -2.0]),
        (["mission", "start", "--goal", "30,-40"], "goal", [30.0, -40.0]),
        (["mission", "start", "--goal", "-3e1,-4E1"], "goal", [-30.0, -40.0]),
        (["mission", "start", "--goal", "-.5, 2"], "goal", [-0.5, 2.0]),
        (["mission", "start", "--goal-gps", "-33.8688,151.2093"], "goal_gps", [-33.8688, 151.2093]),
        (["mission", "start", "--goal-gps", "-22.9,-43.2"], "goal_gps", [-22.9, -43.2]),
        (["mission", "goal", "-50,0"], "goal", [-50.0, 0.0]),
        (["mission", "goal", "-50,-20", "--socket", "/tmp/x.sock"], "goal", [-50.0, -20.0]),
        (["mission", "goal", "--gps", "-33.87,151.21"], "goal_gps", [-33.87, 151.21]),
        (["mission", "goal", "-33.87,-70.6", "--gps"], "goal_gps", [-33.87, -70.6]),
    ],
)
def test_a_goal_south_or_west_is_taken_as_typed(
    sent: list[dict[str, Any]], argv: list[str], key: str, value: list[float], capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main([*argv, *(["--takeoff", "--land"] if argv[1] == "start" else [])]) == 0, capsys.readouterr().err
    assert sent[-1][key] == pytest.approx(value)


def test_mission_start_takes_lambda_from_the_daemon_when_not_given(sent: list[dict[str, Any]]) -> None:
    assert cli.main(["mission", "start", "--goal", "-200,0", "--takeoff", "--land"]) == 0
    assert sent[-1] == {"cmd": "mission.start", "goal": [-200.0, 0.0], "takeoff": True, "release_at_goal": False,
                        "land": True}  # fmt: skip
    assert cli.main(["mission", "start", "--lambda", "0.7", "--goal", "-200,0"]) == 0
    assert sent[-1]["lambda"] == 0.7


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["mission", "start", "--goal", "-200"], "--goal must be two numbers NORTH,EAST in metres, got '-200'"),
        (["mission", "start", "--goal", "-200,0,5"], "--goal must be two numbers"),
        (["mission", "start", "--goal", "-inf,0"], "--goal must be finite, got '-inf,0'"),
        (["mission", "goal", "-nan,1"], "goal must be finite"),
        (["mission", "start", "--goal", "-x,0"], "--goal: expected one argument"),  # an option, not a number
        (["mission", "goal", "-5,0", "-7"], "unrecognized arguments: -7"),
        (["mission", "start", "--goal"], "expected one argument"),
    ],
)
def test_a_bad_value_beginning_with_minus_is_still_refused(
    sent: list[dict[str, Any]], argv: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert said in err and err.count("\n") == 1
    assert not sent


def test_other_options_take_negative_numbers() -> None:
    parser = cli.build_parser()
    for text, value in (("-0.5", -0.5), ("-5e-1", -0.5), ("-.25", -0.25)):
        args = parser.parse_args(["calibrate", "a.csv", "-o", "fit.yaml", "--power-lag", text])
        assert args.power_lag == value
