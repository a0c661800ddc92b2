"""Ground-station commands without a vehicle: decoding MAV_CMD_USER_1..4, the answers (result,
reason code, text), STATUSTEXT chunks, the source policy, retransmissions, the config keys."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from rtdpd.config import Config, GcsConfig, config_from_dict
from rtdpd.errors import ConfigError, MissionRefused, RequestError
from rtdpd.io.gcs_link import ReceivedCommand, parse_command
from rtdpd.service import gcs
from rtdpd.service.daemon import Daemon
from rtdpd.service.gcs import (
    ABORT,
    ACCEPTED,
    BAD_PARAMETER,
    DENIED,
    FAILED,
    GOAL,
    INTERNAL_ERROR,
    LAMBDA,
    NOT_A_GCS,
    REFUSED_NOW,
    START,
    STATUS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    UNSUPPORTED_COMMAND,
    GroundStationCommands,
    Verdict,
    chunks,
    request_for,
    verdict_for,
)
from rtdpd.sim.vehicle.routing import Routes

N = None


def command(cmd: int, *params: float | None, kind: str = "COMMAND_LONG", source: tuple[int, int] = (255, 190),
            confirmation: int = 0, target: tuple[int, int] = (1, 191)) -> ReceivedCommand:  # fmt: skip
    p = (*params, *([0.0] * (7 - len(params))))
    return ReceivedCommand(kind, cmd, p, confirmation, source, target)


# --------------------------------------------------------------------------- decoding


def test_mavsdk_fields_become_a_command_with_nan_as_none() -> None:
    fields = {"target_system": 1, "target_component": 191, "command": START, "confirmation": 2}
    fields |= {"param1": 0.7, "param2": -200.0, "param3": None, "param4": 5.0, "param5": 0, "param6": None}
    fields |= {"param7": 0.0}
    cmd = parse_command("COMMAND_LONG", (255, 190), json.dumps(fields))
    assert cmd == ReceivedCommand(
        "COMMAND_LONG", START, (0.7, -200.0, None, 5.0, 0.0, None, 0.0), 2, (255, 190), (1, 191)
    )
    i = parse_command("COMMAND_INT", (255, 190), json.dumps({"command": GOAL, "x": 12, "y": "7", "z": 3.5}))
    assert i is not None and i.params[4:] == (12.0, None, 3.5) and i.target == (0, 0)
    typed = parse_command("COMMAND_LONG", (255, 190), json.dumps({"command": LAMBDA, "param1": 0.8999999761581421}))
    assert typed is not None and typed.params[0] == 0.9  # float32 on the wire, the value as typed in the log
    for bad in ("{", "[]", json.dumps({"command": "31010"}), json.dumps({"param1": 1})):
        assert parse_command("COMMAND_LONG", (255, 190), bad) is None


def test_start_maps_every_parameter_to_the_sockets_request() -> None:
    # λ 0.7, 200 m south, take off + land + return + release, 15 m, return λ 0.9
    req = request_for(command(START, 0.7, -200.0, 0.0, 15.0, 15.0, 0.9))
    assert req == {"cmd": "mission.start", "goal": [-200.0, 0.0], "lambda": 0.7, "takeoff": True, "land": True,
                   "return": True, "release_at_goal": True, "alt": 15.0, "lambda_return": 0.9}  # fmt: skip
    # NaN λ and altitude: the config's defaults (the socket's, by leaving the keys out); p6 0: the outbound λ.
    req = request_for(command(START, N, 10.0, -5.0, 1.0, N, 0.0))
    assert req == {"cmd": "mission.start", "goal": [10.0, -5.0], "takeoff": True, "land": False, "return": False,
                   "release_at_goal": False}  # fmt: skip
    assert "lambda_return" not in request_for(command(START, 0.5, 10.0, 0.0, 5.0, 0.0, 0.0))  # type: ignore[operator]
    # A return λ without the return flag goes to the socket, which refuses it (its rule, not ours).
    req = request_for(command(START, 0.5, 10.0, 0.0, 0.0, 0.0, 0.3))
    assert isinstance(req, dict) and req["lambda_return"] == 0.3 and req["return"] is False


@pytest.mark.parametrize(
    ("cmd", "fragment"),
    [
        (command(START, 0.5, N, 0.0), "param2 and param3"),
        (command(START, 0.5, 10.0, 0.0, 16.0), "param4 (flags)"),
        (command(START, 0.5, 10.0, 0.0, 1.5), "param4 (flags)"),
        (command(START, 0.5, 10.0, 0.0, -1.0), "param4 (flags)"),
        (command(START, 0.5, 10.0, 0.0, 0.0, 0.0, N, 3.0), "param7 is not used"),
        (command(GOAL, 10.0, N), "param1 and param2"),
        (command(GOAL, 10.0, 5.0, 1.0), "param3 is not used"),
        (command(LAMBDA, N), "param1 (lambda, 0 to 1) is required"),
        (command(LAMBDA, 0.5, 1.0), "param2 is not used"),
        (command(ABORT, 1.0), "param1 is not used"),
    ],
)
def test_missing_or_stray_parameters_are_denied_by_name(cmd: ReceivedCommand, fragment: str) -> None:
    v = request_for(cmd)
    assert isinstance(v, Verdict) and (v.result, v.reason) == (DENIED, BAD_PARAMETER)
    assert v.text is not None and fragment in v.text


def test_other_commands_and_command_int_are_unsupported() -> None:
    for cmd in (command(31015), command(START, 0.5, 1.0, 1.0, kind="COMMAND_INT")):
        v = request_for(cmd)
        assert isinstance(v, Verdict) and (v.result, v.reason) == (UNSUPPORTED, UNSUPPORTED_COMMAND)
    assert request_for(command(GOAL, -50.0, 0.0)) == {"cmd": "mission.goal", "goal": [-50.0, 0.0]}
    assert request_for(command(LAMBDA, 0.2)) == {"cmd": "mission.lambda", "lambda": 0.2}
    assert request_for(command(ABORT, N)) == {"cmd": "mission.abort"}


# --------------------------------------------------------------------------- answers


def test_the_sockets_replies_become_results_and_reason_codes() -> None:
    bad = RequestError("param1 (lambda) must be within [0, 1], got 1.5")
    v = verdict_for({"ok": False, "error": str(bad)}, bad)
    assert (v.result, v.reason, v.text) == (DENIED, BAD_PARAMETER, "param1 (lambda) must be within [0, 1], got 1.5")
    busy = MissionRefused("a mission is already running (transport); abort it first")
    v = verdict_for({"ok": False, "error": str(busy)}, busy)
    assert (v.result, v.reason) == (TEMPORARILY_REJECTED, REFUSED_NOW) and v.text == str(busy)
    bug = KeyError("x")
    v = verdict_for({"ok": False, "error": "internal error handling mission.goal: KeyError at x.py:1"}, bug)
    assert (v.result, v.reason) == (FAILED, INTERNAL_ERROR)
    assert verdict_for({"ok": True, "state": "takeoff"}, None) == Verdict(ACCEPTED, 0, None)
    nothing = verdict_for({"ok": True, "state": "idle", "result": "nothing to abort: no mission is running"}, None)
    assert nothing == Verdict(ACCEPTED, 0, "nothing to abort: no mission is running")


@pytest.mark.parametrize(
    ("cmd", "text"),
    [
        (command(START, 1.5, 10.0, 0.0, 1.0), "param1 (lambda) must be within [0, 1], got 1.5"),
        (command(START, 0.5, 1e6, 0.0, 1.0), "param2 (goal north m) must be a finite number of metres"),
        (command(START, 0.5, 10.0, -2e5, 1.0), "param3 (goal east m) must be a finite number of metres"),
        (command(START, 0.5, 10.0, 0.0, 1.0, 900.0), "param5 (altitude m) must be within [1, 500], got 900.0"),
        (command(START, 0.5, 10.0, 0.0, 1.0, 0.0, 1.2), "param6 (return lambda) must be within [0, 1], got 1.2"),
        (command(START, 0.5, 10.0, 0.0, 1.0, 0.0, 0.3), "param6 (return lambda) needs flag 4 (return) in param4"),
        (command(START, 0.5, 0.1, 0.0, 1.0), "param2, param3 (goal north, east m): the goal is where the vehicle"),
        (command(START, 0.5, 6000.0, 0.0, 1.0), "param2, param3 (goal north, east m): the goal is 6000 m away"),
        (command(GOAL, 1e6, 0.0), "param1 (north m) must be a finite number of metres"),
        (command(GOAL, 0.0, 1e6), "param2 (east m) must be a finite number of metres"),
        (command(LAMBDA, -0.1), "param1 (lambda) must be within [0, 1], got -0.1"),
    ],
)
async def test_a_bad_parameter_is_denied_by_the_request_rules_naming_the_parameter(
    tmp_path: Path, cmd: ReceivedCommand, text: str
) -> None:
    # The socket's rules, checked before any state (the daemon here is not even connected).
    s, link, _ = service(tmp_path)
    v = await s.handle(cmd)
    assert v is not None and (v.result, v.reason) == (DENIED, BAD_PARAMETER)
    assert v.text is not None and v.text.startswith(text), v.text
    assert re.search(r"'\w+(\[\d\])?'", v.text) is None  # no socket field name ('lambda', 'goal[0]') in it
    assert link.acks == [(cmd.command, DENIED, BAD_PARAMETER)]


def test_long_reasons_go_out_in_statustext_chunks() -> None:
    assert chunks("rtdpd: short") == ["rtdpd: short"]
    assert chunks("x" * 50) == ["x" * 50]  # fits one STATUSTEXT (id 0)
    two = chunks("λ " + "y" * 70)
    assert [len(c) for c in two] == [50, 22] and two[0].startswith("? y")  # ASCII for radios and QGC
    exact = chunks("z" * 100)
    assert [len(c) for c in exact] == [50, 50, 0]  # a full last chunk would leave the receiver waiting
    long = chunks("w " * 400)
    assert len(long) == gcs.MAX_CHUNKS and long[-1].endswith("...") and len(long[-1]) < 50


# --------------------------------------------------------------------------- the service, no vehicle


class FakeLink:
    def __init__(self) -> None:
        self.acks: list[tuple[int, int, int]] = []  # (command, result, reason)
        self.texts: list[tuple[str, int, int, int]] = []

    def send_ack(self, cmd: ReceivedCommand, result: int, reason: int, progress: int = 0) -> None:
        self.acks.append((cmd.command, result, reason))

    def send_text(self, text: str, severity: int, text_id: int = 0, chunk_seq: int = 0) -> None:
        self.texts.append((text, severity, text_id, chunk_seq))


def service(
    tmp_path: Path, **gcs_keys: Any
) -> tuple[GroundStationCommands, FakeLink, list[tuple[str, dict[str, Any]]]]:
    cfg = config_from_dict({"service": {"socket_path": str(tmp_path / "s.sock"), "log_dir": str(tmp_path)},
                            "gcs": gcs_keys})  # fmt: skip
    events: list[tuple[str, dict[str, Any]]] = []

    def log(event: str, **fields: Any) -> None:
        events.append((event, fields))

    s = GroundStationCommands(Daemon(cfg), cfg.gcs, log)
    link = FakeLink()
    s.link = link  # type: ignore[assignment]
    return s, link, events


async def test_a_daemon_not_connected_refuses_with_the_sockets_reason(tmp_path: Path) -> None:
    s, link, events = service(tmp_path)
    v = await s.handle(command(START, 0.5, -200.0, 0.0, 1.0))
    assert v is not None and (v.result, v.reason) == (TEMPORARILY_REJECTED, REFUSED_NOW)
    assert link.acks == [(START, TEMPORARILY_REJECTED, REFUSED_NOW)]
    assert link.texts and link.texts[0][0].startswith("rtdpd: ") and link.texts[0][1] == 4  # WARNING
    assert [e for e, _ in events] == ["gcs.command"]  # one journal line per command, the reason in it
    assert events[0][1]["reason"] == link.texts[0][0].removeprefix("rtdpd: ")
    # Abort with nothing to abort: accepted, and said so.
    v = await s.handle(command(ABORT))
    assert v == Verdict(ACCEPTED, 0, "nothing to abort: no mission is running")
    assert link.texts[-1][:2] == ("rtdpd: nothing to abort: no mission is running", 6)


async def test_only_ground_stations_addressing_us_are_answered(tmp_path: Path) -> None:
    s, link, _ = service(tmp_path, ground_stations=[255, 245])
    assert await s.handle(command(ABORT, target=(1, 0))) is None  # a broadcast: PX4 answers it
    assert await s.handle(command(ABORT, target=(1, 1))) is None  # PX4's own
    assert link.acks == []
    v = await s.handle(command(ABORT, source=(1, 195)))  # an onboard component, not a ground station
    assert v is not None and (v.result, v.reason) == (DENIED, NOT_A_GCS)
    assert v.text is not None and "gcs.ground_stations: 255, 245" in v.text
    assert (await s.handle(command(ABORT, source=(245, 190)))) == Verdict(
        ACCEPTED, 0, "nothing to abort: no mission is running"
    )


async def test_a_retransmission_gets_the_first_answer_and_is_not_carried_out_again(tmp_path: Path) -> None:
    s, link, events = service(tmp_path)
    first = await s.handle(command(LAMBDA, 0.4))
    again = await s.handle(command(LAMBDA, 0.4, confirmation=1))
    assert first == again and link.acks == [(LAMBDA, TEMPORARILY_REJECTED, REFUSED_NOW)] * 2
    assert len(link.texts) == 1  # the reason once
    assert len([e for e, _ in events if e == "gcs.command"]) == 1
    # A new command (confirmation 0) with the same values is carried out again.
    await s.handle(command(LAMBDA, 0.4))
    assert len([e for e, _ in events if e == "gcs.command"]) == 2


async def test_a_long_reason_is_chunked_with_one_id(tmp_path: Path) -> None:
    s, link, _ = service(tmp_path, ground_stations=[7])
    await s.handle(command(GOAL, 1.0, 2.0, source=(255, 190)))
    sent = link.texts
    assert len(sent) == 2 and {t[2] for t in sent} == {1} and [t[3] for t in sent] == [0, 1]
    assert "".join(t[0] for t in sent).startswith("rtdpd: system 255 is not a ground station here")


# --------------------------------------------------------------------------- config


def test_gcs_config_keys_are_checked() -> None:
    assert Config().gcs == GcsConfig(enabled=True, component_id=191, ground_stations=(255,))
    assert config_from_dict({"gcs": {"ground_stations": [255, 245], "component_id": 192}}).gcs.ground_stations == (
        255,
        245,
    )
    for data, path in (
        ({"component_id": 1}, "gcs.component_id"),
        ({"component_id": 256}, "gcs.component_id"),
        ({"ground_stations": [0]}, "gcs.ground_stations[0]"),
        ({"ground_stations": 255}, "gcs.ground_stations"),
        ({"enabled": "yes"}, "gcs.enabled"),
    ):
        with pytest.raises(ConfigError) as err:
            config_from_dict({"gcs": data})
        assert err.value.path == path


def test_the_test_vehicle_forwards_to_a_component_only_where_it_was_heard() -> None:
    r = Routes()
    assert r.reaches("offboard", 0, 0)  # STATUSTEXT, HEARTBEAT: every link
    assert not r.reaches("offboard", 1, 191)  # the companion's component has not spoken yet
    r.heard("offboard", 1, 195)
    assert r.reaches("offboard", 1, 0) and not r.reaches("offboard", 1, 191)
    r.heard("offboard", 1, 191)
    assert r.reaches("offboard", 1, 191) and not r.reaches("gcs", 1, 191) and not r.reaches("gcs", 255, 190)


def test_the_shipped_qgroundcontrol_actions_are_commands_the_daemon_carries_out() -> None:
    path = Path(__file__).resolve().parents[1] / "config" / "qgc" / "rtdpd-mavlink-actions.json"
    data = json.loads(path.read_text())
    assert data["fileType"] == "MavlinkActions" and data["version"] == 1
    seen = set()
    for action in data["actions"]:
        assert action["compId"] == GcsConfig().component_id, action["label"]
        # QGroundControl sends 0.0 for every parameter an action leaves out.
        params = tuple(float(action.get(f"param{i}", 0.0)) for i in range(1, 8))
        req = request_for(ReceivedCommand("COMMAND_LONG", action["mavCmd"], params, 0, (255, 190), (1, 191)))
        assert isinstance(req, dict), (action["label"], req)
        if req["cmd"] == "mission.start":
            assert "param1" in action and req["takeoff"], action["label"]  # never λ 0 by omission
        seen.add(req["cmd"])
    assert seen == {"mission.start", "mission.goal", "mission.lambda", "mission.abort", "status"}


async def test_a_bug_below_is_failed_with_an_error_text_and_logged_once(tmp_path: Path) -> None:
    s, link, events = service(tmp_path)

    def broken(lam: float) -> None:
        raise KeyError("boom")

    s.daemon.set_lambda = broken  # type: ignore[method-assign]
    v = await s.handle(command(LAMBDA, 0.3))
    assert v is not None and (v.result, v.reason) == (FAILED, INTERNAL_ERROR)
    assert link.acks == [(LAMBDA, FAILED, INTERNAL_ERROR)] and link.texts[0][1] == 3  # MAV_SEVERITY_ERROR
    assert [e for e, _ in events] == ["gcs.internal_error", "gcs.command"]
    assert "KeyError" in events[0][1]["error"] and events[0][1]["source"] == [255, 190]


async def test_without_a_link_serve_goes_on_without_ground_station_commands(tmp_path: Path) -> None:
    s, _, events = service(tmp_path)
    assert await s.start() is False  # the daemon never connected: no MAVSDK to be a component of
    assert events[0][0] == "gcs.unavailable" and events[0][1]["level"] == "warning"
    assert "not connected" in events[0][1]["error"]
    await s.close()


async def test_status_is_an_info_text_of_the_state_and_its_reason(tmp_path: Path) -> None:
    s, link, _ = service(tmp_path)
    assert request_for(command(STATUS)) == {"cmd": "status"}
    v = await s.handle(command(STATUS))
    assert v is not None and v.result == ACCEPTED and v.text == f"{s.daemon.state.value}: {s.daemon.reason}"
    assert link.texts[-1][1] == 6 and link.texts[-1][0] == "rtdpd: connecting: starting"
