"""The flight plan and its stepper, pure: every stage and every command, on a point vehicle that
flies its set-points exactly (the paper's controller settings: no PX4 lead, PX4 holds at once)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from rtdpd.config import Config, replace_in
from rtdpd.errors import InvalidArgument
from rtdpd.mission import FlightPlan, MissionSettings, PlanStepper, Sample, Stage, TransportLeg
from rtdpd.mission.leg_factory import ConfigLegs
from rtdpd.mission.plan import Drop, HandBack, TakeOff
from rtdpd.mission.stepper_io import (
    ArmAndTakeOff,
    BuildLeg,
    Finish,
    HandedBack,
    Hold,
    LeftOffboard,
    LegBuildFailed,
    LegBuilt,
    LegEnded,
    LegStarted,
    OffboardStarted,
    Output,
    Release,
    Released,
    Request,
    StartOffboard,
    TakeoffDone,
)
from rtdpd.mission.stepper_io import HandBack as HandBackRequest
from rtdpd.planner import Planner

DT = 0.05


def _legs(cfg: Config | None = None) -> ConfigLegs:
    cfg = cfg or replace_in(Config(), "payload", mass_kg=0.586)  # Table 1's cube
    return ConfigLegs(cfg, MissionSettings.from_config(cfg, "paper"), Planner.from_config(cfg))


@dataclass
class Flyer:
    """Carries out the stepper's requests at once and flies its set-points exactly."""

    stepper: PlanStepper
    t: float = 0.0
    pos: list[float] = field(default_factory=lambda: [0.0, 0.0, -10.0])
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    done: list[Request] = field(default_factory=list)
    events: list[object] = field(default_factory=list)
    release_ok: bool = True
    settle_s: float = 1.0
    pending: list[object] = field(default_factory=list)

    def carry(self, out: Output) -> None:
        self.events += out.events
        for req in out.requests:
            self.done.append(req)
            if isinstance(req, ArmAndTakeOff):
                self.pending.append(TakeoffDone(self.t + 3.0))
            elif isinstance(req, BuildLeg):
                self.pending.append(LegBuilt(self.t, req.index, req.build()))
            elif isinstance(req, StartOffboard):
                self.pending.append(OffboardStarted(self.t + 0.1))
            elif isinstance(req, Release):
                self.pending.append(
                    Released(self.t + 0.2, self.release_ok, self.settle_s, "" if self.release_ok else "stuck")
                )
            elif isinstance(req, HandBackRequest):
                self.pending.append(HandedBack(self.t + 0.1))
        if out.setpoint is not None and self.stepper.stage not in (Stage.HANDBACK, Stage.DONE):
            self.vel = out.setpoint.velocity_ned_mps

    def tick(self) -> None:
        due = [e for e in self.pending if e.t_s <= self.t]  # type: ignore[attr-defined]
        for ev in due:
            self.pending.remove(ev)
            self.carry(self.stepper.on_event(ev))  # type: ignore[arg-type]
        self.carry(self.stepper.on_sample(Sample(self.t, (self.pos[0], self.pos[1], self.pos[2]), self.vel)))
        for i in range(3):
            self.pos[i] += self.vel[i] * DT
        self.t += DT

    def until(self, cond: object, max_s: float = 120.0) -> None:
        t0 = self.t
        while not cond():  # type: ignore[operator]
            assert self.t - t0 < max_s, f"stuck in {self.stepper.stage}"
            self.tick()

    def kinds(self) -> list[str]:
        return [type(r).__name__ for r in self.done]


def _delivery(**kw: object) -> tuple[PlanStepper, Flyer]:
    plan = FlightPlan.delivery((20.0, 0.0), 0.5, **kw)  # type: ignore[arg-type]
    st = PlanStepper(plan, _legs(), payload=True, settle_max_s=5.0)
    f = Flyer(st)
    f.carry(st.start(0.0))
    return st, f


def test_a_plan_is_a_list_of_steps_built_from_the_request() -> None:
    plan = FlightPlan.delivery((30.0, 5.0), 0.7, takeoff_altitude_m=10.0, release_at_goal=True, return_home=True,
                               lambda_return=0.4, land=True)  # fmt: skip
    assert plan.steps == (
        TakeOff(10.0),
        TransportLeg("outbound", (30.0, 5.0), 0.7, "carried"),
        Drop(release=True),
        TransportLeg("return", (0.0, 0.0), 0.4, "as left", retarget=False),
        Drop(release=False),
        HandBack(land=True),
    )
    assert [leg.name for leg in plan.legs] == ["outbound", "return"] and plan.handback.land
    one = FlightPlan.delivery((30.0, 0.0), 0.7)
    assert len(one.legs) == 1 and one.takeoff is None and not one.handback.land
    with pytest.raises(InvalidArgument, match="needs return"):
        FlightPlan.delivery((30.0, 0.0), 0.7, lambda_return=0.5)
    with pytest.raises(InvalidArgument, match="lambda"):
        FlightPlan.delivery((30.0, 0.0), 1.5)
    with pytest.raises(InvalidArgument, match="hand-back"):
        FlightPlan((TransportLeg("a", (1.0, 0.0), 0.5),))


def test_a_whole_delivery_takes_off_flies_both_legs_releases_and_lands() -> None:
    st, f = _delivery(takeoff_altitude_m=10.0, release_at_goal=True, return_home=True, lambda_return=0.3, land=True)
    assert st.stage is Stage.TAKING_OFF and f.kinds() == ["ArmAndTakeOff"]
    assert st.set_goal((30.0, 0.0), f.t).ok is False  # still taking off
    assert "taking off" in st.set_lambda(0.2, f.t).message
    f.until(lambda: st.stage is Stage.TRANSPORT)
    assert f.kinds() == ["ArmAndTakeOff", "BuildLeg", "StartOffboard"]
    started = [e for e in f.events if isinstance(e, LegStarted)]
    assert [(e.name, e.lam, e.payload) for e in started] == [("outbound", 0.5, True)]
    assert started[0].t_s == pytest.approx(3.1 + DT, abs=DT)  # the offboard acknowledgement begins the leg
    f.until(lambda: st.stage is Stage.RELEASING)
    assert isinstance(f.done[-1], Release) and f.done[-1].by == "drop"
    assert "delivered" in st.set_goal((25.0, 0.0), f.t).message  # released at B: refused
    assert st.set_lambda(0.35, f.t).message == "λ 0.35 is the return leg's"
    f.until(lambda: st.leg_name == "return" and st.stage is Stage.TRANSPORT)
    assert st.released is True and not st.payload_aboard
    assert st.mission is not None and st.mission.lam == 0.35 and st.mission.goal_rel == (0.0, 0.0)
    assert "back to A" in st.set_goal((5.0, 0.0), f.t).message
    f.until(lambda: st.stage is Stage.DONE)
    assert f.kinds()[-2:] == ["HandBack", "Finish"] and f.done[-2] == HandBackRequest(land=True)
    assert st.outcome == "arrived" and math.hypot(f.pos[0], f.pos[1]) < 0.5
    out, back = st.legs_json()
    assert (out["leg"], out["payload"], out["released"], out["lambdas"]) == ("outbound", True, True, [0.5])
    assert (back["leg"], back["payload"], back["lambda"], back["goal_ne_m"]) == ("return", False, 0.35, [0.0, 0.0])
    assert back["mass_kg"] < out["mass_kg"]  # the return leg's model flies without the payload
    for leg in (out, back):
        assert leg["time_s"] > leg["arrived_after_s"] > 0 and leg["replans"] > 0  # type: ignore[operator]
    # The outbound leg holds B through the release, the EPM's settle and the return leg's planning.
    assert out["time_s"] - out["arrived_after_s"] >= f.settle_s  # type: ignore[operator]
    ended = [e for e in f.events if isinstance(e, LegEnded)]
    assert [e.figures["leg"] for e in ended] == ["outbound", "return"]


def test_legs_share_the_energy_counters_the_runner_accounts() -> None:
    st, f = _delivery(return_home=True)
    energy = 0.0
    while st.stage is not Stage.DONE:
        energy += 100.0 * DT
        st.book.account(measured=(energy, f.t), predicted=(0.9 * energy, f.t))
        f.tick()
        assert f.t < 120.0
    out, back = st.legs_json()
    total = st.book.measured[0]
    assert out["energy_measured_j"] + back["energy_measured_j"] == pytest.approx(total, abs=300.0)  # type: ignore[operator]
    assert out["energy_measured_j"] == pytest.approx(100.0 * out["time_s"], rel=0.02)  # type: ignore[operator]
    assert back["energy_predicted_j"] == pytest.approx(90.0 * back["time_s"], rel=0.02)  # type: ignore[operator]


def test_a_goal_changed_at_b_is_flown_and_the_return_leg_still_goes_to_a() -> None:
    st, f = _delivery(return_home=True)
    f.until(lambda: st.stage is Stage.SETTLING)
    reply = st.set_goal((30.0, 0.0), f.t)
    assert reply.ok and st.stage is Stage.TRANSPORT and st.leg_name == "outbound"
    f.until(lambda: st.leg_name == "return")
    assert f.pos[0] == pytest.approx(30.0, abs=0.5)  # the outbound leg went on to the new B
    f.until(lambda: st.stage is Stage.DONE)
    out, back = st.legs_json()
    assert out["goal_ne_m"] == [30.0, 0.0] and back["goal_ne_m"] == [0.0, 0.0]
    assert abs(f.pos[0]) < 0.5


def test_lambda_in_flight_is_the_legs_and_at_b_without_return_is_refused() -> None:
    st, f = _delivery()
    f.until(lambda: st.stage is Stage.TRANSPORT)
    assert st.set_lambda(0.9, f.t).ok and st.mission is not None and st.mission.lam == 0.9
    f.until(lambda: st.stage is Stage.SETTLING)
    assert "no --return" in st.set_lambda(0.2, f.t).message
    f.until(lambda: st.stage is Stage.DONE)
    assert st.legs_json()[0]["lambdas"] == [0.5, 0.9]
    assert isinstance(f.done[-2], HandBackRequest) and not f.done[-2].land


def test_a_failed_release_without_return_ends_in_hold_and_with_return_comes_home_with_it() -> None:
    st, f = _delivery(release_at_goal=True)
    f.release_ok = False
    f.until(lambda: st.stage is Stage.DONE)
    assert isinstance(f.done[-2], Hold) and f.done[-1] == Finish("abort", "arrived, not released: stuck")
    st, f = _delivery(release_at_goal=True, return_home=True)
    f.release_ok = False
    f.until(lambda: st.stage is Stage.DONE)
    assert st.outcome == "arrived, not released: returned with the payload"
    out, back = st.legs_json()
    assert out["released"] is False and out["note"] == "not released: returning with the payload"
    assert back["payload"] is True and back["mass_kg"] == out["mass_kg"]


def test_abort_holds_and_px4_leaving_offboard_is_a_hand_over_without_hold() -> None:
    st, f = _delivery()
    f.until(lambda: st.stage is Stage.TRANSPORT)
    reply = st.abort(f.t, "operator")
    assert reply.ok and [type(r) for r in reply.output.requests] == [Hold, Finish] and st.stage is Stage.DONE
    assert st.legs_json()[0]["time_s"] > 0 and not st.abort(f.t).ok
    st, f = _delivery()
    f.until(lambda: st.stage is Stage.TRANSPORT)
    out = st.on_event(LeftOffboard(f.t, "RTL"))
    assert [type(r) for r in out.requests] == [Finish] and out.requests[0] == Finish(
        "handed over", "PX4 left OFFBOARD (RTL): handed over")  # fmt: skip


def test_a_forced_release_in_flight_flies_the_rest_of_the_leg_bare() -> None:
    st, f = _delivery(return_home=True)
    f.until(lambda: st.stage is Stage.TRANSPORT)
    f.until(lambda: f.pos[0] > 5.0)
    assert "--force" in st.release(f.t).message
    reply = st.release(f.t, force=True)
    assert reply.ok and reply.output.requests == [Release("operator")]
    f.carry(reply.output)
    heavy = st.mission
    f.until(lambda: st.mission is not heavy)
    assert st.released is True and st.released_where == "mid-transport"
    assert (
        st.mission is not None and heavy is not None and st.mission.planner.model.mass_kg < heavy.planner.model.mass_kg
    )
    f.until(lambda: st.stage is Stage.DONE)
    out, back = st.legs_json()
    assert out["note"] == "released mid-transport" and back["payload"] is False


def test_a_leg_that_cannot_be_built_ends_the_mission_safe() -> None:
    plan = FlightPlan.delivery((20.0, 0.0), 0.5)
    st = PlanStepper(plan, _legs(), payload=True, settle_max_s=5.0)
    out = st.start(0.0)
    (req,) = out.requests
    assert isinstance(req, BuildLeg) and st.stage is Stage.PREPARING
    assert st.on_sample(Sample(0.1, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0))).setpoint is None  # nothing to fly yet
    end = st.on_event(LegBuildFailed(0.5, 0, "took more than 10 s"))
    assert [type(r) for r in end.requests] == [Hold, Finish] and "took more than 10 s" in (st.outcome or "")


def test_commands_while_the_return_leg_is_being_planned_and_at_a() -> None:
    st, f = _delivery(return_home=True)
    f.until(lambda: st.stage is Stage.TRANSPORT)
    built: list[object] = []

    def hold_back(out: Output) -> None:  # the return leg's BuildLeg stays out: the runner is still building
        for req in out.requests:
            if isinstance(req, BuildLeg):
                built.append(req)
        out.requests[:] = [r for r in out.requests if not isinstance(r, BuildLeg)]
        Flyer.carry(f, out)

    f.carry = hold_back  # type: ignore[method-assign]
    f.until(lambda: st.stage is Stage.PREPARING)
    assert st.leg_name == "outbound"
    assert "return leg to A is starting" in st.set_goal((30.0, 0.0), f.t).message
    assert st.set_lambda(0.8, f.t).message == "λ 0.8 is the return leg's"
    f.tick()  # the hold at B goes on while the tables are built
    assert st.mission is not None and st.mission.lam == 0.5 and st.stage is Stage.PREPARING
    (req,) = built
    assert isinstance(req, BuildLeg) and req.name == "return"
    del f.carry
    f.carry(st.on_event(LegBuilt(f.t, req.index, req.build())))
    f.until(lambda: st.stage is Stage.SETTLING and st.leg_name == "return")
    back = st.legs_json()[1]
    assert (back["lambda"], back["lambdas"]) == (0.8, [0.8])  # asked while it was built: its λ from the start
    assert "arrived back at A" in st.set_lambda(0.3, f.t).message
    assert st.release(f.t).ok  # hovering at A: the operator may release


def test_an_operator_release_at_b_and_px4_leaving_offboard_before_the_stream_are_handled() -> None:
    st, f = _delivery(return_home=True)
    assert st.on_event(LeftOffboard(f.t, "HOLD")).requests == []  # not streaming yet: nothing of ours to judge
    f.until(lambda: st.stage is Stage.SETTLING)
    reply = st.release(f.t)
    assert reply.ok and reply.output.requests == [Release("operator")]
    assert "right now" in st.release(f.t).message
    f.carry(reply.output)
    f.until(lambda: st.leg_name == "return")  # the drop waits for the gripper's answer: the return leg is bare
    assert st.released_where == "at B (operator)" and st.legs_json()[0]["released"] is True
    f.until(lambda: st.stage is Stage.DONE)
    assert st.legs_json()[1]["payload"] is False
    st, f = _delivery()
    f.until(lambda: st.stage is Stage.TRANSPORT)
    reply = st.abort(f.t, "envelope: land", hold=False)
    assert [type(r) for r in reply.output.requests] == [Finish] and st.outcome == "aborted: envelope: land"
