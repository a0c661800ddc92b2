"""The link policy (rtdpd.io.link_policy) over a fake primitive, in simulated time.

A fake vehicle answers ``send_action`` as PX4 would (or refuses, or loses the ACK) and feeds the
shared VehicleCache; the clock is rtdpd.clock's, advanced by the policy's own pauses.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Callable, Iterator

import pytest

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.errors import CommandFailed, LinkError, LinkTimeout, UnsafeVehicleConfig
from rtdpd.io.link_policy import EndAction, LinkPolicy, ParamKind, VehicleAction
from rtdpd.io.realtime import SenderSettings
from rtdpd.io.vehicle_cache import VehicleCache
from rtdpd.io.vehicle_link import SetpointStream

MODE_OF = {"hold": "HOLD", "land": "LAND", "return_to_launch": "RETURN_TO_LAUNCH", "offboard_start": "OFFBOARD",
           "takeoff": "TAKEOFF"}  # fmt: skip


class SimTime:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


@pytest.fixture
def sim() -> Iterator[SimTime]:
    t = SimTime()
    with clock.installed(t.now):
        yield t


class Stream:
    def __init__(self) -> None:
        self.sent = 0

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        self.sent += 1

    def silence(self) -> None:
        return None

    async def wait_first_send(self, timeout_s: float) -> None:
        return None


class FakeLink(LinkPolicy):
    """The primitives over a scripted vehicle: ``answers`` are popped per attempt (None: the ACK
    is lost after ``lag_s``; a str: that failure result); an empty script means SUCCESS, and the
    mode the command asks for is heard at once (``obeys``)."""

    def __init__(self, sim: SimTime, command_retry_s: float = 6.0, connect_timeout_s: float = 30.0) -> None:
        cfg = dataclasses.replace(Config().link, command_retry_s=command_retry_s, connect_timeout_s=connect_timeout_s)
        self.events: list[tuple[str, dict[str, object]]] = []
        super().__init__(cfg, lambda event, **kw: self.events.append((event, kw)), VehicleCache(cfg.lost_after_s))
        self.sim = sim
        self.sent: list[VehicleAction] = []
        self.nowait: list[VehicleAction] = []
        self.answers: list[str | None] = []
        self.obeys = True
        self.lag_s = 1.0
        self.params: dict[str, float | int | None] = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4}
        self.heard("OFFBOARD")

    def heard(self, mode: str) -> None:
        """A heartbeat with ``mode`` and a position sample, now."""
        self.cache.flight_mode(types.SimpleNamespace(name=mode))
        self.cache.local_position((self.sim.t, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))

    async def pause(self, seconds: float) -> None:
        self.sim.t += seconds
        self.cache.local_position((self.sim.t, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))

    async def send_action(self, action: VehicleAction, *, what: str, timeout_s: float) -> None:
        self.sent.append(action)
        self.sim.t += 0.05
        answer = self.answers.pop(0) if self.answers else "SUCCESS"
        if answer is None:
            self.sim.t += min(self.lag_s, timeout_s)
            raise LinkTimeout(f"{what}: no answer from the vehicle within {timeout_s:g} s")
        if answer != "SUCCESS":
            raise CommandFailed(what, answer)
        if self.obeys and action.name in MODE_OF:
            self.heard(MODE_OF[action.name])
        if action.name == "arm":
            self.cache.armed(True)

    def send_action_nowait(self, action: VehicleAction, on_result: Callable[[str], None] | None) -> bool:
        self.nowait.append(action)
        return True

    async def read_param(self, name: str, kind: ParamKind, *, timeout_s: float) -> float | int:
        value = self.params.get(name)
        if value is None:
            self.sim.t += timeout_s
            raise LinkTimeout(f"reading PX4 parameter {name}: no answer from the vehicle within {timeout_s:g} s")
        return value

    def open_stream(self, sender: SenderSettings | None = None) -> SetpointStream:
        return Stream()


def names(link: FakeLink) -> list[str]:
    return [a.name for a in link.sent]


# --------------------------------------------------------------------------- the retry loop


async def test_a_lost_ack_is_retried_and_the_effect_ends_it(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.answers = [None, None]
    await link.land()
    assert names(link) == ["land"] * 3
    assert [e for e, _ in link.events] == ["link.retry", "link.retry"]


async def test_a_command_carried_out_without_its_ack_is_not_sent_again(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.answers = [None]

    async def carried_out(action: VehicleAction, *, what: str, timeout_s: float) -> None:
        link.sent.append(action)
        sim.t += 0.1
        link.heard("LAND")  # PX4 lands; the ACK is lost
        raise LinkTimeout("lost")

    link.send_action = carried_out  # type: ignore[method-assign]
    await link.land()
    assert names(link) == ["land"]


async def test_a_refusal_is_final_and_names_the_result(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.answers = ["COMMAND_DENIED"]
    with pytest.raises(LinkError, match=r"land: PX4 refused \(COMMAND_DENIED\)") as err:
        await link.land()
    assert isinstance(err.value.__cause__, CommandFailed) and names(link) == ["land"]


async def test_a_transient_failure_is_retried_until_the_budget_ends(sim: SimTime) -> None:
    link = FakeLink(sim, command_retry_s=1.0)
    link.answers = ["BUSY"] * 100
    t0 = sim.t
    with pytest.raises(LinkError, match=r"no success after \d+ attempts in 1 s \(last: BUSY\)"):
        await link.hold()
    assert 1.0 <= sim.t - t0 < 1.5 and len(link.sent) >= 4


async def test_offboard_refusals_are_retried_once_the_stream_has_sent(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("HOLD")
    stream = link.open_stream()
    for _ in range(10):
        stream.post((0.0, 0.0, 0.0), 0.0)
    link.answers = ["COMMAND_DENIED"]  # PX4 had not seen a set-point yet
    acked = await link.start_offboard(stream)
    assert names(link) == ["offboard_start"] * 2 and acked == sim.t
    assert link.sent[0].stream is stream


async def test_offboard_start_waits_for_the_stream_but_not_for_ever(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("HOLD")
    t0 = sim.t
    await link.start_offboard(link.open_stream())  # a stream that never sends: 3 s, then try
    assert 3.0 <= sim.t - t0 < 3.2 and names(link) == ["offboard_start"]


async def test_takeoff_sets_the_altitude_then_takes_off(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("HOLD")
    t0 = await link.takeoff(12.5)
    assert names(link) == ["set_takeoff_altitude", "takeoff"] and link.sent[0].value == 12.5
    assert link.snapshot().reports("TAKEOFF", t0)


async def test_arm_is_done_when_armed(sim: SimTime) -> None:
    link = FakeLink(sim)
    await link.arm()
    assert names(link) == ["arm"] and link.snapshot().armed


# --------------------------------------------------------------------------- may we command?


async def test_hold_only_over_our_own_mode(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("RETURN_TO_LAUNCH")
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "not sent: PX4 in RETURN_TO_LAUNCH"
    link.heard("OFFBOARD")
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "sent"
    assert names(link) == ["hold"]


async def test_hold_waits_for_a_fresh_mode_then_gives_up(sim: SimTime) -> None:
    link = FakeLink(sim)
    sim.t += 5.0  # telemetry stopped: the link is down
    t0 = sim.t
    assert await link.hold_if_offboard("test", wait_mode_s=1.0) == "not sent: link down"
    assert link.sent == [] and sim.t - t0 >= 1.0
    assert link.events[-1][0] == "vehicle.hold_skipped"


async def test_a_hold_stops_when_px4_takes_over(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.obeys = False
    link.answers = [None]

    async def failsafe(action: VehicleAction, *, what: str, timeout_s: float) -> None:
        link.sent.append(action)
        sim.t += 0.1
        link.heard("LAND")  # PX4's own failsafe began: never override it
        raise LinkTimeout("lost")

    link.send_action = failsafe  # type: ignore[method-assign]
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "sent"
    assert names(link) == ["hold"]


async def test_a_mode_heard_before_our_switch_is_the_one_px4_left(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("HOLD")
    switched = sim.t + 0.01  # PX4 acknowledged OFFBOARD after that heartbeat
    sim.t += 0.02
    assert link.hold_nowait(switched_s=switched) and names(link) == [] and len(link.nowait) == 1
    assert not link.hold_nowait(switched_s=None)  # HOLD heard, no switch of ours: not ours
    assert len(link.nowait) == 1


async def test_takeoff_is_ours_while_it_climbs(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.heard("TAKEOFF")
    out = await link.hold_if_offboard("abort", wait_mode_s=0.0, ours=("TAKEOFF", "HOLD"))
    assert out == "sent"


@pytest.mark.parametrize(("action", "sent"), [("land", ["land"]), ("return", ["return_to_launch"]), ("hold", ["hold"])])
async def test_end_actions_go_out_over_offboard(sim: SimTime, action: EndAction, sent: list[str]) -> None:
    link = FakeLink(sim)
    landing = await link.act_if_offboard(action, "battery low", switched_s=None, event="vehicle.battery_action")
    assert names(link) == sent and landing is (action != "hold")


@pytest.mark.parametrize("action", ["land", "return", "hold"])
async def test_end_actions_leave_a_failsafe_alone(sim: SimTime, action: EndAction) -> None:
    link = FakeLink(sim)
    link.heard("RETURN_TO_LAUNCH")  # PX4's own battery failsafe
    assert not await link.act_if_offboard(action, "battery low", switched_s=None)
    assert link.sent == [] and link.events[-1][0] == "vehicle.left_alone"


async def test_end_action_failure_is_logged_not_raised(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.answers = ["COMMAND_DENIED"]
    assert not await link.land_if_offboard("envelope", switched_s=None)
    event, kw = link.events[-1]
    assert event == "vehicle.envelope_land_failed" and "COMMAND_DENIED" in str(kw["error"])


async def test_end_action_never_on_a_stale_mode(sim: SimTime) -> None:
    link = FakeLink(sim)
    sim.t += 3.0  # an outage: telemetry resumes, but no heartbeat since
    link.cache.local_position((sim.t, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert not link.snapshot().mode_trusted
    assert not await link.land_if_offboard("envelope", switched_s=None)
    assert link.sent == [] and not link.hold_nowait()


# --------------------------------------------------------------------------- offboard safety


async def test_safe_parameters_pass_and_are_reported(sim: SimTime) -> None:
    assert await FakeLink(sim).check_offboard_safety() == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4}


@pytest.mark.parametrize(
    ("params", "why"),
    [
        ({"COM_OF_LOSS_T": 0.0}, r"COM_OF_LOSS_T is 0 s; set it to at most 2 s"),
        ({"COM_OF_LOSS_T": float("nan")}, r"COM_OF_LOSS_T is nan s"),
        ({"COM_OF_LOSS_T": 5.0}, r"COM_OF_LOSS_T is 5 s"),
        ({"COM_OBL_RC_ACT": 0}, r"COM_OBL_RC_ACT is 0 \(Position\).*COM_OBL_RC_ACT=4"),
        ({"COM_OBL_RC_ACT": 5}, r"COM_OBL_RC_ACT is 5 \(Hold\)"),
    ],
)
async def test_unsafe_parameters_are_refused(sim: SimTime, params: dict[str, float | int], why: str) -> None:
    link = FakeLink(sim)
    link.params.update(params)
    with pytest.raises(UnsafeVehicleConfig, match=why):
        await link.check_offboard_safety()


async def test_an_unread_parameter_refuses_after_the_connection_budget(sim: SimTime) -> None:
    link = FakeLink(sim, connect_timeout_s=20.0)
    link.params["COM_OBL_RC_ACT"] = None
    t0 = sim.t
    with pytest.raises(UnsafeVehicleConfig, match="cannot read PX4 parameter COM_OBL_RC_ACT") as err:
        await link.check_offboard_safety()
    assert isinstance(err.value.__cause__, LinkTimeout) and 20.0 <= sim.t - t0 < 31.0


async def test_tuning_floats_skip_the_unanswered(sim: SimTime) -> None:
    link = FakeLink(sim)
    link.params.update({"MPC_XY_VEL_MAX": 1.7999999523162842, "MPC_Z_VEL_MAX_UP": float("inf")})
    out = await link.read_floats(("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MISSING"))
    assert out == {"MPC_XY_VEL_MAX": 1.8}


def test_link_timeout_is_a_timeout_error() -> None:
    assert issubclass(LinkTimeout, TimeoutError) and issubclass(LinkTimeout, LinkError)
