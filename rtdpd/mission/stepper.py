"""One stepper that flies a :class:`~rtdpd.mission.plan.FlightPlan`, in every phase, with no I/O.

It consumes telemetry samples (:meth:`PlanStepper.on_sample`), vehicle events (:meth:`on_event`:
take-off done, a leg built, offboard acknowledged, released, PX4 left OFFBOARD, ...) and operator
commands (:meth:`set_goal`, :meth:`set_lambda`, :meth:`release`, :meth:`abort`); it returns the
set-point to fly and the requests its runner carries out (arm and take off, build a leg, start
offboard, release the gripper, hand back, hold, finish). Each leg's velocity profile is a
:class:`~rtdpd.mission.transport.TransportMission`; the stage and the leg are explicit states.

Commands are answered in the stage they arrive in, as ``rtdpd.service.admission`` tabulates:
a goal changed while hovering at B is flown (the leg goes on; its drop happens at the new B),
the return leg still goes to A; a λ at B is the next leg's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rtdpd.errors import InvalidArgument
from rtdpd.mission.events import Phase
from rtdpd.mission.legs import LegBook
from rtdpd.mission.plan import Drop, FlightPlan, HandBack, TakeOff, TransportLeg
from rtdpd.mission.settings import check_goal, check_lambda
from rtdpd.mission.stepper_io import (
    STREAMING,
    ArmAndTakeOff,
    BuildLeg,
    EndKind,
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
    Reply,
    Stage,
    StageChanged,
    StartOffboard,
    TakeoffDone,
    VehicleEvent,
    VehicleFailed,
)
from rtdpd.mission.stepper_io import HandBack as HandBackRequest
from rtdpd.mission.transport import TransportMission
from rtdpd.mission.types import Sample


@dataclass(frozen=True)
class LegSpec:
    """What a leg factory builds: leg ``index`` of the plan, flown at ``lam`` with (``payload``)
    or without the payload to ``goal_ne_m`` (m from home), starting ``from_ne_m`` from home."""

    index: int
    leg: TransportLeg
    lam: float
    payload: bool
    goal_ne_m: tuple[float, float]
    from_ne_m: tuple[float, float]


#: Builds a leg's mission and its planner tables (seconds of work: the runner calls it off its loop).
LegFactory = Callable[[LegSpec], TransportMission]


class PlanStepper:
    """Flies one plan. Not thread-safe: one owner calls it (the daemon's loop, or the simulator)."""

    def __init__(self, plan: FlightPlan, factory: LegFactory, *, payload: bool, settle_max_s: float) -> None:
        self.plan = plan
        self.factory = factory
        self.settle_max_s = settle_max_s
        self.stage = Stage.READY
        self.step_index = -1  # the plan step being flown
        self.leg_index: int | None = None  # the plan step of the current leg
        self.mission: TransportMission | None = None
        self.book = LegBook()
        self.payload_aboard = payload  # the vehicle carries the payload now
        self.released: bool | None = None  # the drop's release: True, False (failed), None (not asked)
        self.released_where: str | None = None
        self.outcome: str | None = None
        self.home_ned: tuple[float, float, float] | None = None
        self.last: Sample | None = None
        self.now_s = math.nan
        self._streaming = False  # StartOffboard acknowledged: the stream flies
        self._offboard_asked = False
        self._pending_lambda: float | None = None  # the next leg's λ, asked at a drop
        self._building: int | None = None  # the leg whose BuildLeg is out
        self._next: TransportMission | None = None  # a built leg waiting for its first sample
        self._wait_until: float | None = None  # the EPM settles until then (RELEASING)
        self._settle_t0: float | None = None
        self._release_by: str | None = None  # "drop" or "operator": who asked the Release that is out

    # ------------------------------------------------------------------ views

    @property
    def leg(self) -> TransportLeg | None:
        if self.leg_index is None:
            return None
        step = self.plan.steps[self.leg_index]
        assert isinstance(step, TransportLeg)
        return step

    @property
    def leg_name(self) -> str | None:
        leg = self.leg
        return leg.name if leg is not None else None

    @property
    def active(self) -> bool:
        return self.stage not in (Stage.READY, Stage.DONE)

    def legs_json(self, now_s: float | None = None) -> list[dict[str, object]]:
        """Every leg's summary fields (the daemon's ``legs``)."""
        return self.book.figures(self.now_s if now_s is None else now_s)

    def _later_leg(self) -> int | None:
        """The plan step of the next transport leg after the current step, if any."""
        for i in range(self.step_index + 1, len(self.plan.steps)):
            if isinstance(self.plan.steps[i], TransportLeg):
                return i
        return None

    # ------------------------------------------------------------------ starting, events

    def start(self, t_s: float) -> Output:
        """Begin the plan: take off, or build the first leg."""
        if self.stage is not Stage.READY:
            raise InvalidArgument("the plan has already started")
        out = Output()
        self.now_s = t_s
        self._advance(t_s, out, "mission accepted")
        return out

    def on_event(self, ev: VehicleEvent) -> Output:
        out = Output()
        self.now_s = max(self.now_s, ev.t_s) if math.isfinite(self.now_s) else ev.t_s
        if self.stage is Stage.DONE:
            return out
        if isinstance(ev, TakeoffDone) and self.stage is Stage.TAKING_OFF:
            self._advance(ev.t_s, out, "take-off done")
        elif isinstance(ev, LegBuilt) and ev.index == self._building:
            self._built(ev, out)
        elif isinstance(ev, LegBuildFailed) and ev.index == self._building:
            self._building = None
            if self.stage is Stage.PREPARING:  # (an in-flight rebuild that failed: the leg flies on as it was)
                self._end(ev.t_s, out, "abort", f"mission failed: building the leg's tables: {ev.message}", hold=True)
        elif isinstance(ev, OffboardStarted) and self.stage is Stage.STARTING:
            assert self.mission is not None and self.leg_index is not None
            self._streaming = True
            self._begin_leg(ev.t_s, self.mission, out)
            self._to(Stage.TRANSPORT, ev.t_s, "offboard started", out)
        elif isinstance(ev, Released):
            self._released(ev, out)
        elif isinstance(ev, LeftOffboard) and self._streaming and self.stage is not Stage.HANDBACK:
            self._end(ev.t_s, out, "handed over", f"PX4 left OFFBOARD ({ev.mode}): handed over", hold=False)
        elif isinstance(ev, HandedBack) and self.stage is Stage.HANDBACK:
            self._end(ev.t_s, out, "complete", self._arrived_outcome(), hold=False)
        elif isinstance(ev, VehicleFailed):
            self._end(ev.t_s, out, "abort", f"mission failed: {ev.message}", hold=True)
        return out

    # ------------------------------------------------------------------ the tick

    def on_sample(self, sample: Sample) -> Output:
        """One telemetry sample: the set-point to fly now, and whatever the plan asks next."""
        out = Output()
        self.now_s = sample.t_s
        if self.stage in (Stage.READY, Stage.DONE, Stage.TAKING_OFF, Stage.HANDBACK):
            return out
        if self._next is not None:  # a built leg after a drop: it flies from this sample
            self._fly_next(sample, out)
            return out
        m = self.mission
        if m is None:
            return out  # the first leg is still being built
        self._step(m, sample, out)
        if self.home_ned is None and m.start_ned is not None:
            self.home_ned = m.start_ned
        if self.stage is Stage.STARTING and not self._offboard_asked and not out.rejected:
            self._offboard_asked = True
            assert out.setpoint is not None
            out.requests.append(StartOffboard(out.setpoint))
        if m.phase is Phase.FAILED and self.stage in STREAMING:
            why = f"no feasible plan, stopped {m.remaining_m:.1f} m before the goal"
            self._end(sample.t_s, out, "abort", f"mission failed: {why}", hold=True)
        elif self.stage is Stage.TRANSPORT and m.phase is Phase.ARRIVED:
            self._arrived(sample.t_s, out)
        elif self.stage is Stage.RELEASING and self._wait_until is not None and sample.t_s >= self._wait_until:
            self._wait_until = None
            self._begin_settle(sample.t_s, out, "the EPM has settled")
        elif self.stage is Stage.SETTLING:
            assert self._settle_t0 is not None
            settled = m.handback_ready or sample.t_s - self._settle_t0 >= self.settle_max_s
            if settled and self._release_by is None:  # an operator's release decides the next leg's payload
                self._advance(sample.t_s, out, "settled" if m.handback_ready else "settle limit reached")
        return out

    def _step(self, m: TransportMission, sample: Sample, out: Output) -> None:
        self.last = sample
        result = m.step(sample)
        out.setpoint = result.setpoint
        out.events.extend(result.events)
        out.rejected = m.guard.last_good is not sample

    # ------------------------------------------------------------------ operator commands

    def set_goal(self, goal_ne_m: tuple[float, float], t_s: float) -> Reply:
        """A new goal (m north, east of home) for the leg flying, or the one just arrived at."""
        check_goal(goal_ne_m)
        why = self._refuse_goal()
        if why is not None:
            return Reply(False, why)
        m = self.mission
        assert m is not None and self.leg_index is not None  # _refuse_goal: a leg is flying or at its goal
        m.set_goal(goal_ne_m)
        out = Output()
        if self.stage in (Stage.AT_GOAL, Stage.SETTLING):  # the leg goes on to the new goal
            rec = self.book.current
            if rec is not None:
                rec.arrived_s = None
            self.step_index = self.leg_index
            self._settle_t0 = None
            self._to(Stage.TRANSPORT, t_s, f"goal changed at {self._goal_word()}", out)
        return Reply(True, f"goal {goal_ne_m[0]:g} N {goal_ne_m[1]:g} E flown", out)

    def _refuse_goal(self) -> str | None:
        s = self.stage
        if s in (Stage.READY, Stage.DONE):
            return "no transport in flight"
        if s is Stage.TAKING_OFF or self.mission is None or self.leg_index is None:
            return "the vehicle is still taking off: change the goal once the transport has begun"
        if s is Stage.HANDBACK:
            return "the mission is over (handing the vehicle back to PX4); start a new mission for another goal"
        leg = self.leg
        if leg is not None and not leg.retarget:
            return "the return leg flies back to A (--return); abort and start a new mission for another goal"
        if s is Stage.PREPARING or self._next is not None:
            return "the return leg to A is starting; start a new mission for another goal"
        if s is Stage.RELEASING or (s is Stage.SETTLING and self.released is True and self._release_by is None):
            then = "returns to A" if self._later_leg() is not None else "hands back"
            return (
                f"the payload was released at B (delivered): the mission {then}; start a new mission for another goal"
            )
        return None

    def set_lambda(self, lam: float, t_s: float) -> Reply:
        """A new λ: the leg flying's, or at a drop the next leg's."""
        check_lambda(lam)
        s = self.stage
        if s in (Stage.READY, Stage.DONE):
            return Reply(False, "no transport in flight")
        if s is Stage.TAKING_OFF or (s is Stage.PREPARING and self.mission is None):
            return Reply(False, "the vehicle is still taking off: change λ once the transport has begun")
        if s is Stage.HANDBACK:
            return Reply(
                False, "the mission is over (handing the vehicle back to PX4): there is no transport left for λ"
            )
        m = self.mission
        if s in (Stage.STARTING, Stage.TRANSPORT) and m is not None and self._next is None:
            m.set_lambda(lam)
            rec = self.book.current
            if rec is not None and rec.mission is m:
                rec.lambdas.append(lam)
            return Reply(True, f"λ {lam:g} flown")
        if self._later_leg() is None and s is not Stage.PREPARING and self._next is None:
            if self.leg is not None and not self.leg.retarget:
                return Reply(False, "arrived back at A: there is no transport left for λ")
            return Reply(False, "arrived at B (no --return): there is no transport left for λ; it holds B until the "
                                "hand-back")  # fmt: skip
        self._pending_lambda = lam
        return Reply(True, f"λ {lam:g} is the return leg's")

    def release(self, t_s: float, *, force: bool = False) -> Reply:
        """The operator's release: allowed hovering at a goal; in flight only with ``force``."""
        self.now_s = t_s
        s = self.stage
        if s is Stage.RELEASING or self._release_by is not None:
            return Reply(False, "the payload is being released right now")
        moving = s in (Stage.TAKING_OFF, Stage.STARTING, Stage.TRANSPORT, Stage.HANDBACK) or (
            s is Stage.PREPARING and self.mission is None)  # fmt: skip
        if moving and not force:
            return Reply(False, "the vehicle is flying: a release now drops the payload in flight; add --force")
        self._release_by = "operator"
        return Reply(True, "releasing", Output(requests=[Release("operator")]))

    def abort(self, t_s: float, reason: str = "abort requested", *, hold: bool = True) -> Reply:
        """End now: with PX4 Hold (the runner commands it only while PX4 is in a mode we put it in),
        or with ``hold=False`` leaving the action to the runner (an envelope fault's Land, a battery action)."""
        out = Output()
        self.now_s = t_s
        if not self.active:
            return Reply(False, "no mission in flight", out)
        self._end(t_s, out, "abort", f"aborted: {reason}", hold=hold)
        return Reply(True, self.outcome or "aborted", out)

    # ------------------------------------------------------------------ internals

    def _to(self, new: Stage, t_s: float, reason: str, out: Output) -> None:
        if new is not self.stage:
            out.events.append(StageChanged(t_s, self.stage, new, self.leg_name, reason))
            self.stage = new

    def _goal_word(self) -> str:
        return "A" if self.leg is not None and not self.leg.retarget else "B"

    def _advance(self, t_s: float, out: Output, reason: str) -> None:
        """Go on to the next step of the plan."""
        self.step_index += 1
        step = self.plan.steps[self.step_index]
        if isinstance(step, TakeOff):
            self._to(Stage.TAKING_OFF, t_s, f"take-off to {step.altitude_m:g} m", out)
            out.requests.append(ArmAndTakeOff(step.altitude_m))
        elif isinstance(step, TransportLeg):
            self._prepare(self.step_index, step, t_s, out, reason)
        elif isinstance(step, Drop):  # only reached by arriving (see _arrived)
            raise AssertionError("a drop is entered by arriving at the leg's goal")
        elif isinstance(step, HandBack):
            if self.book.end(t_s) is not None:
                out.events.append(self._leg_ended(t_s))
            self._to(Stage.HANDBACK, t_s, "land" if step.land else "hold", out)
            out.requests.append(HandBackRequest(step.land))

    def _prepare(self, index: int, leg: TransportLeg, t_s: float, out: Output, reason: str) -> None:
        lam = leg.lam
        if self._pending_lambda is not None:
            lam, self._pending_lambda = self._pending_lambda, None
        payload = {"carried": True, "bare": False}.get(leg.payload, self.payload_aboard)
        here = (0.0, 0.0)
        if self.last is not None and self.home_ned is not None:
            p = self.last.position_ned_m
            here = (p[0] - self.home_ned[0], p[1] - self.home_ned[1])
        goal = leg.goal_ne_m if leg.frame == "home" else (here[0] + leg.goal_ne_m[0], here[1] + leg.goal_ne_m[1])
        spec = LegSpec(index, leg, lam, payload, goal, here)
        self._building = index
        self._to(Stage.PREPARING, t_s, f"{reason}: planning the {leg.name} leg", out)
        out.requests.append(BuildLeg(index, leg.name, lambda: self.factory(spec)))

    def _built(self, ev: LegBuilt, out: Output) -> None:
        self._building = None
        m, old = ev.mission, self.mission
        if self.stage is not Stage.PREPARING:  # an in-flight rebuild without the payload: adopt it
            if old is not None and self.stage is Stage.TRANSPORT:
                _adopt(old, m)
                self.mission = m
                if self.book.current is not None:
                    self.book.current.mission = m
            return
        self.leg_index = ev.index
        if old is None:  # the first leg: its first set-point opens the stream
            self.mission = m
            self._to(Stage.STARTING, ev.t_s, "leg planned", out)
            return
        m.start_ned = self.home_ned  # goals stay metres from home
        if m.lead is not None and old.lead is not None:
            m.lead.integral_ne = list(old.lead.integral_ne)  # PX4's integrator flies on from the goal
        self._next = m

    def _fly_next(self, sample: Sample, out: Output) -> None:
        m = self._next
        assert m is not None
        if self._pending_lambda is not None:  # asked while the leg was being built: its λ from the start
            m.set_lambda(self._pending_lambda)
            self._pending_lambda = None
        self._step(m, sample, out)
        if out.rejected:
            return  # the old leg's hold goes on until a trusted sample starts the new one
        self._next = None
        if self.book.end(sample.t_s) is not None:
            out.events.append(self._leg_ended(sample.t_s))
        self.mission = m
        self._begin_leg(sample.t_s, m, out)
        what = "with the payload" if self.book.legs[-1].payload else "without the payload"
        self._to(Stage.TRANSPORT, sample.t_s, f"{self.leg_name} leg: λ {m.lam:g}, {what}", out)

    def _begin_leg(self, t_s: float, m: TransportMission, out: Output) -> None:
        leg = self.leg
        assert leg is not None and self.leg_index is not None
        payload = {"carried": True, "bare": False}.get(leg.payload, self.payload_aboard)
        rec = self.book.begin(t_s, self.leg_index, leg.name, m, payload=payload)
        out.events.append(LegStarted(t_s, self.leg_index, leg.name, m.lam, payload, rec.mass_kg))

    def _leg_ended(self, t_s: float) -> LegEnded:
        rec = self.book.legs[-1]
        return LegEnded(t_s, rec.index, rec.figures(t_s, self.book.measured, self.book.predicted))

    def _arrived(self, t_s: float, out: Output) -> None:
        rec = self.book.current
        if rec is not None and rec.arrived_s is None:
            rec.arrived_s = t_s
        self.step_index = (self.leg_index or 0) + 1
        drop = self.plan.steps[self.step_index]
        m = self.mission
        assert m is not None
        self._to(Stage.AT_GOAL, t_s, f"within {m.remaining_m:.2f} m of {self._goal_word()}", out)
        if not isinstance(drop, Drop):  # no drop after this leg: straight on
            self.step_index -= 1
            self._advance(t_s, out, "arrived")
        elif drop.release and self.released is not True and self.payload_aboard:
            self._release_by = "drop"
            self._to(Stage.RELEASING, t_s, "release at goal", out)
            out.requests.append(Release("drop"))
        elif drop.settle:
            self._begin_settle(t_s, out, "holding the goal")
        else:
            self._advance(t_s, out, "arrived")

    def _begin_settle(self, t_s: float, out: Output, reason: str) -> None:
        self._settle_t0 = t_s
        self._to(Stage.SETTLING, t_s, reason, out)

    def _released(self, ev: Released, out: Output) -> None:
        by, self._release_by = self._release_by, None
        rec = self.book.current
        if by == "operator":
            if ev.ok:
                in_flight = self.stage not in (Stage.AT_GOAL, Stage.SETTLING)
                self._payload_gone("mid-transport" if in_flight else f"at {self._goal_word()} (operator)")
                if in_flight and rec is not None and rec.payload and self.stage is Stage.TRANSPORT:
                    self._rebuild_bare(ev.t_s, out)
            return
        if by != "drop" or self.stage is not Stage.RELEASING:
            return
        if ev.ok:
            self._payload_gone("at B")
            if rec is not None:
                rec.released = True
            self._wait_until = ev.t_s + ev.settle_s
            return
        self.released = False
        if rec is not None:
            rec.released = False
        if self._later_leg() is not None:
            if rec is not None:
                rec.note = "not released: returning with the payload"
            self._begin_settle(ev.t_s, out, f"release failed: {ev.message or 'no answer'}")
            return
        self._end(ev.t_s, out, "abort", f"arrived, not released: {ev.message or 'no answer'}", hold=True)

    def _payload_gone(self, where: str) -> None:
        self.released, self.released_where, self.payload_aboard = True, where, False
        rec = self.book.current
        if rec is not None and where != "at B":
            rec.note = f"released {where}"
            self.book.legs[0].released = True

    def _rebuild_bare(self, t_s: float, out: Output) -> None:
        m, leg = self.mission, self.leg
        assert m is not None and leg is not None and self.leg_index is not None
        here = (0.0, 0.0)
        if self.last is not None and self.home_ned is not None:
            p = self.last.position_ned_m
            here = (p[0] - self.home_ned[0], p[1] - self.home_ned[1])
        spec = LegSpec(self.leg_index, leg, m.lam, False, m.goal_rel, here)
        self._building = self.leg_index
        out.requests.append(BuildLeg(self.leg_index, leg.name, lambda: self.factory(spec)))

    def _arrived_outcome(self) -> str:
        if self.released is False:
            return "arrived, not released: returned with the payload"
        return "arrived"

    def _end(self, t_s: float, out: Output, kind: EndKind, outcome: str, *, hold: bool) -> None:
        """The mission ends now: freeze the leg, ask PX4 to hold if ours to ask, say how it ended."""
        if self.book.end(t_s) is not None:
            out.events.append(self._leg_ended(t_s))
        if hold:
            out.requests.append(Hold(outcome))
        self.outcome = outcome
        out.requests.append(Finish(kind, outcome))
        self._to(Stage.DONE, t_s, outcome, out)
        self._next = None


def _adopt(old: TransportMission, new: TransportMission) -> None:
    """The rest of a leg on a new model: continue from where ``old`` is (same goal, guard, lead)."""
    new.start_ned = old.start_ned
    new.guard = old.guard
    new.replans, new.predicted_energy_j = old.replans, old.predicted_energy_j
    if new.lead is not None and old.lead is not None:
        new.lead.integral_ne = list(old.lead.integral_ne)
        new.lead.bias_ne = list(old.lead.bias_ne)
        new.lead.drag_scale = old.lead.drag_scale
