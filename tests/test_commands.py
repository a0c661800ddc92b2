"""Commands do what their reply says (issue 16, items 7 and 8), in simulated time: the admission
rules per state, the serial EPM's replies matched to the command on a fake port, and which
autopilot on the link is flown. The flights that need the vehicle are in test_commands_flight.py."""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import pytest

from rtdpd.config import GripperConfig
from rtdpd.errors import LinkError
from rtdpd.io.discovery import Heard
from rtdpd.io.gripper import GripperError, GripperState, SerialGripper, reply_matches
from rtdpd.service.admission import MissionView, refuse_goal, refuse_gripper, refuse_lambda, release_in_flight
from rtdpd.service.state import State

# --------------------------------------------------------------------------- admission per state

OUT, BACK = "outbound", "return"


@pytest.mark.parametrize(
    ("view", "goal", "lam"),
    [
        (MissionView(State.IDLE), "no transport in flight (idle)", "no transport in flight (idle)"),
        (MissionView(State.TAKEOFF), "still taking off", "still taking off"),
        (MissionView(State.STARTING), None, None),
        (MissionView(State.TRANSPORT, OUT, remaining_m=40.0), None, None),
        (MissionView(State.FINAL, OUT), None, None),
        # Hovering at B: a new goal is flown; λ is the return leg's, or has nothing left to shape.
        (MissionView(State.AT_GOAL, OUT), None, "there is no transport left for λ"),
        (MissionView(State.AT_GOAL, OUT, return_home=True), None, None),
        (MissionView(State.AT_GOAL, OUT, goal_pending=True), None, None),
        (MissionView(State.RELEASING, OUT, return_home=True), "released at B (delivered): the mission returns to A",
         None),
        (MissionView(State.RELEASING, OUT), "the mission hands back", "there is no transport left for λ"),
        (MissionView(State.AT_GOAL, OUT, return_home=True, closed_for="the return leg to A is starting"),
         "the return leg to A is starting; start a new mission", None),
        # The return leg flies to A whatever goal is asked; its λ is flown.
        (MissionView(State.TRANSPORT, BACK, return_home=True), "the return leg flies back to A", None),
        (MissionView(State.AT_GOAL, BACK, return_home=True), "flies back to A", "arrived back at A"),
        (MissionView(State.HANDBACK, OUT), "handing the vehicle back", "handing the vehicle back"),
    ],
)  # fmt: skip
def test_goal_and_lambda_are_taken_only_where_flown(view: MissionView, goal: str | None, lam: str | None) -> None:
    for rule, want in ((refuse_goal, goal), (refuse_lambda, lam)):
        got = rule(view)
        assert (got is None) == (want is None), (rule.__name__, view, got)
        if want is not None:
            assert want in str(got)


@pytest.mark.parametrize("state", [State.TAKEOFF, State.STARTING, State.TRANSPORT, State.FINAL, State.HANDBACK])
def test_release_in_flight_needs_force(state: State) -> None:
    view = MissionView(state, OUT, remaining_m=49.8)
    why = refuse_gripper(view, "release", force=False)
    assert why is not None and "drops the payload in flight; add --force" in why
    if state is State.TRANSPORT:
        assert "transport, 50 m to go" in why
    assert refuse_gripper(view, "release", force=True) is None and release_in_flight(view)
    assert refuse_gripper(view, "grab", force=False) is None and refuse_gripper(view, "status", force=False) is None


@pytest.mark.parametrize("state", [State.IDLE, State.AT_GOAL, State.ABORTED, State.HANDED_OVER])
def test_release_at_a_goal_or_on_the_ground_is_allowed(state: State) -> None:
    view = MissionView(state, OUT)
    assert refuse_gripper(view, "release", force=False) is None and not release_in_flight(view)


def test_nothing_but_status_while_the_daemon_itself_releases() -> None:
    view = MissionView(State.RELEASING, OUT)
    for action, force in (("release", False), ("release", True), ("grab", False)):
        assert "releasing the payload at B right now" in str(refuse_gripper(view, action, force))
    assert refuse_gripper(view, "status", False) is None


# --------------------------------------------------------------------------- the EPM's replies


class FakePort:
    """A serial port whose far end is scripted: ``waiting`` lines sit in the input buffer before
    a command (flushed by reset_input_buffer), ``answers[cmd]`` arrive after it, in order."""

    def __init__(self, answers: dict[str, list[bytes]], waiting: list[bytes] | None = None) -> None:
        self.answers = answers
        self.input: deque[bytes] = deque(waiting or [])
        self.written: list[bytes] = []
        self.flushed: list[bytes] = []

    def reset_input_buffer(self) -> None:
        self.flushed.extend(self.input)
        self.input.clear()

    def write(self, data: bytes) -> int:
        self.written.append(data)
        self.input.extend(self.answers.get(data.decode().strip(), []))
        return len(data)

    def flush(self) -> None:
        return None

    def readline(self) -> bytes:
        return self.input.popleft() if self.input else b""

    def close(self) -> None:
        return None


def _gripper(port: FakePort) -> SerialGripper:
    cfg = dataclasses.replace(GripperConfig(), backend="serial", port="/dev/fake", reply_timeout_s=0.05)
    return SerialGripper(cfg, serial_factory=lambda _cfg: port)


async def test_a_release_is_confirmed_only_by_a_reply_that_says_released() -> None:
    # A late "OK GRABBED" (the answer to an earlier GRAB) and noise come before the real answer: skipped.
    port = FakePort({"RELEASE": [b"OK GRABBED\n", b"\xfe\xff#\n", b"OK RELEASED\n"]}, waiting=[b"OK RELEASED\n"])
    g = _gripper(port)
    result = await g.release()
    assert result.state is GripperState.RELEASED and result.reply == "RELEASED"
    assert port.flushed == [b"OK RELEASED\n"]  # stale input never read as this command's answer


@pytest.mark.parametrize(
    ("lines", "said"),
    [
        ([b"OK GRABBED\n"], "with 'OK GRABBED', not OK RELEASED: not released"),
        ([b"OK\xfe\xff\x00\n"], "not OK RELEASED: not released"),  # noise that starts like an OK
        ([b"\xfe\xff garbage\n"], "an unknown line"),
        ([], "did not answer 'RELEASE' within 0.05 s"),
    ],
)
async def test_anything_else_is_not_a_release(lines: list[bytes], said: str) -> None:
    g = _gripper(FakePort({"RELEASE": lines}, waiting=[b"OK RELEASED\n"]))  # a stale "released" before it
    with pytest.raises(GripperError, match=said):
        await g.release()
    assert g.state is GripperState.UNKNOWN and not g.health().ok


async def test_a_refusal_answers_and_status_takes_any_ok() -> None:
    g = _gripper(FakePort({"RELEASE": [b"ERR coil open\n"], "STATUS": [b"OK GRABBED\n"], "GRAB": [b"OK GRABBED\n"]}))
    with pytest.raises(GripperError, match="refused 'RELEASE': ERR coil open"):
        await g.release()
    assert (await g.status()).state is GripperState.GRABBED
    assert (await g.grab()).state is GripperState.GRABBED


def test_reply_matching() -> None:
    assert reply_matches("OK RELEASED", "OK", "ERR", GripperState.RELEASED)
    assert not reply_matches("OK GRABBED", "OK", "ERR", GripperState.RELEASED)
    assert reply_matches("ERR stuck", "OK", "ERR", GripperState.RELEASED)
    assert reply_matches("OK whatever", "OK", "ERR", None) and not reply_matches("HELLO", "OK", "ERR", None)


# --------------------------------------------------------------------------- which autopilot


def test_auto_flies_the_only_autopilot_and_refuses_two_naming_them() -> None:
    heard = Heard("udpin://0.0.0.0:14540")
    assert heard.add(255, False, now=0.0) and heard.choice() is None  # a ground station is no autopilot
    assert heard.add(2, True, now=0.1) and heard.choice() == 2
    assert not heard.add(2, True, now=0.2)  # nothing new
    heard.check()
    assert heard.listened_s(now=1.1) == pytest.approx(1.0)
    heard.add(1, True, now=1.2)
    assert heard.choice() is None and heard.named() == "1 (autopilot), 2 (autopilot), 255"
    with pytest.raises(LinkError, match=r"2 autopilots answer on udpin://0.0.0.0:14540: system ids 1, 2 .*set link"):
        heard.check()


def test_a_configured_id_flies_that_one_and_names_the_others() -> None:
    heard = Heard("udpin://0.0.0.0:14540", wanted=1)
    heard.add(2, True, now=0.0)
    assert heard.choice() is None  # not the one configured
    heard.add(1, False, now=0.1)
    assert heard.choice() is None  # heard, but not (yet) known as an autopilot
    assert heard.add(1, True, now=0.2) and heard.choice() == 1
    heard.check()  # two autopilots are fine when the id is configured
    assert heard.autopilots == [1, 2] and math.isclose(heard.listened_s(now=1.0), 1.0)


class _System:
    def __init__(self, sid: int, autopilot: bool) -> None:
        self.sid, self.autopilot = sid, autopilot

    def get_system_id(self) -> int:
        return self.sid

    def has_autopilot(self) -> bool:
        return self.autopilot


async def test_the_link_names_every_id_and_refuses_a_second_autopilot() -> None:
    from rtdpd.config import LinkConfig
    from rtdpd.io.link import MavsdkLink

    events: list[tuple[str, dict[str, Any]]] = []
    link = MavsdkLink(LinkConfig(url="udpin://127.0.0.1:14999", connect_timeout_s=1.0, health_timeout_s=1.0),
                      log=lambda e, level="info", **kw: events.append((e, {"level": level, **kw})))  # fmt: skip
    systems = [_System(2, True)]

    class _Mavsdk:
        def get_systems(self) -> list[_System]:
            return list(systems)

    class _Health:
        is_local_position_ok, is_global_position_ok, is_home_position_ok, is_armable = False, True, True, True

    class _Telemetry:
        def health(self) -> _Health:
            systems.append(_System(1, True))  # the second autopilot's heartbeat arrives meanwhile
            return _Health()

    link._mavsdk = _Mavsdk()
    chosen = await link._autopilot(1.0)
    assert chosen is systems[0] and link.system_id == 2
    link.telemetry = _Telemetry()
    waits: list[str] = []
    with pytest.raises(LinkError, match="system ids 1, 2"):
        await link.wait_healthy(5.0, on_wait=waits.append)
    assert waits == ["autopilot system id 2: local position not OK"]
    heard = [kw for e, kw in events if e == "link.system_heard"]
    assert [h["system_id"] for h in heard] == [2, 1]
    await link.close()


def test_the_cli_sends_force_only_when_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    from rtdpd import cli
    from rtdpd.cli import client

    sent: list[dict[str, Any]] = []

    def ask(args: Any, payload: dict[str, Any]) -> dict[str, Any]:
        sent.append(payload)
        return {"ok": True, "gripper": "released", "reply": "RELEASED", "settle_s": 1.2}

    monkeypatch.setattr(client, "ask", ask)
    assert cli.main(["gripper", "release", "--force"]) == 0 and cli.main(["gripper", "release"]) == 0
    assert sent == [{"cmd": "gripper", "action": "release", "force": True}, {"cmd": "gripper", "action": "release"}]


def test_the_ground_station_hears_where_the_payload_went() -> None:
    from rtdpd.service.ground import mission_text

    text = mission_text("payload.released", {"where": "mid-transport (transport, 24.9 m to B)", "remaining_m": 24.9})
    assert text == "rtdpd: payload released in flight, 24.9 m to go"
    assert mission_text("payload.released", {"where": "at B (operator)"}) == "rtdpd: payload released"


def test_a_mission_start_is_refused_once_a_second_autopilot_was_heard() -> None:
    from rtdpd.config import Config
    from rtdpd.errors import MissionRefused
    from rtdpd.service.daemon import Daemon
    from rtdpd.service.summary import MissionRequest

    daemon = Daemon(Config())
    daemon.sm.state = State.IDLE  # started (the link's part is what is tested)
    daemon.link.heard.add(1, True, now=0.0)
    daemon.link.heard.add(2, True, now=5.0)  # appeared after start: the watch named it
    with pytest.raises(MissionRefused, match=r"2 autopilots answer on .*system ids 1, 2"):
        daemon.start_mission(MissionRequest(lam=0.5, goal_ne_m=(20.0, 0.0), takeoff=True))
