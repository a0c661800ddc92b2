"""A whole delivery in simulated time: the daemon's flight plan and stepper flying the 6-DOF
simulator with PX4's control, PX4's own take-off, Hold and Land as the test vehicle flies them,
and the EPM dropping the payload from the dynamics at B.

The simulator is the stepper's runner here, as the daemon is on a vehicle: it carries out every
request (arm and take off, build a leg, start offboard, release, hand back, hold) and answers
with the event the daemon would feed back, at the simulated time it happens. The result reports
the legs with the daemon's summary field names (``DeliveryResult.to_json``).
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rtdpd.config import Config, replace_in
from rtdpd.errors import SimulationError
from rtdpd.mission import FlightPlan, MissionSettings, PlanStepper, Reply, Sample, Stage, WindLearned
from rtdpd.mission.leg_factory import ConfigLegs
from rtdpd.mission.limits import Px4Limits, bound_config
from rtdpd.mission.model_energy import ModelEnergy
from rtdpd.mission.stepper_io import (
    ArmAndTakeOff,
    BuildLeg,
    Finish,
    HandBack,
    HandedBack,
    Hold,
    LegBuildFailed,
    LegBuilt,
    LegStarted,
    OffboardStarted,
    Output,
    Release,
    Released,
    StageChanged,
    StartOffboard,
    TakeoffDone,
    VehicleEvent,
)
from rtdpd.planner import Planner
from rtdpd.sim.delivery_px4 import Px4Modes
from rtdpd.sim.faults import ACTION_MAX_S
from rtdpd.sim.run import LOG_COLUMNS, SimRig

__all__ = ["LOG_COLUMNS", "DeliveryResult", "OperatorCommand", "simulate_delivery"]


@dataclass(frozen=True)
class OperatorCommand:
    """What an operator asks at ``t_s`` (simulated s): a goal (m north, east of A), a λ, a release
    (``force`` in flight) or an abort; the stepper answers it in the stage it arrives in."""

    t_s: float
    goal_ne_m: tuple[float, float] | None = None
    lam: float | None = None
    release: bool = False
    force: bool = False
    abort: str | None = None

    def send(self, stepper: PlanStepper) -> Reply:
        if self.goal_ne_m is not None:
            return stepper.set_goal(self.goal_ne_m, self.t_s)
        if self.lam is not None:
            return stepper.set_lambda(self.lam, self.t_s)
        if self.release:
            return stepper.release(self.t_s, force=self.force)
        return stepper.abort(self.t_s, self.abort or "abort requested")


@dataclass
class DeliveryResult:
    """One simulated delivery: how it ended, the legs as the daemon's summary has them, the log."""

    outcome: str
    kind: str  # "complete", "abort", "handed over"
    legs: list[dict[str, object]]
    time_s: float  # offboard started → the summary (the daemon's summary ``time_s``)
    energy_measured_j: float  # the simulated electrical energy over that time
    energy_predicted_j: float  # the planner's model over the same ticks
    energy_planned_j: float  # every leg's plan
    released: bool | None
    released_where: str | None
    settings: dict[str, object]
    log: NDArray[np.float64]  # rows of LOG_COLUMNS, the take-off and the landing included
    stages: list[tuple[float, str, str]] = field(default_factory=list)  # (t, stage, why)
    landed_s: float | None = None  # on the ground after our Land (simulated s from the start)
    winds_learned: list[tuple[float, float]] = field(default_factory=list)  # (t, head wind), with mission.learn_wind
    replies: list[tuple[OperatorCommand, bool, str]] = field(default_factory=list)  # each command's answer
    wall_s: float = 0.0

    def to_json(self) -> dict[str, object]:
        """The daemon's summary fields this flight has (``legs`` as its summary's)."""
        first = self.legs[0] if self.legs else {}
        last = self.legs[-1] if self.legs else {}
        replans = sum(int(str(leg["replans"])) for leg in self.legs)
        return {
            "outcome": self.outcome,
            "arrived": self.kind == "complete",
            "released": self.released,
            "released_where": self.released_where,
            "time_s": round(self.time_s, 3),
            "lambda": first.get("lambda"),
            "goal_ne_m": first.get("goal_ne_m"),
            "remaining_m": last.get("remaining_m"),
            "replans": replans,
            "energy_measured_j": round(self.energy_measured_j, 1),
            "energy_predicted_j": round(self.energy_predicted_j, 1),
            "energy_planned_j": round(self.energy_planned_j, 1),
            "energy_ratio": round(self.energy_measured_j / self.energy_predicted_j, 3)
            if self.energy_predicted_j
            else None,
            "energy_source": "measured",
            "energy_j": round(self.energy_measured_j, 1),
            "landed_s": None if self.landed_s is None else round(self.landed_s, 3),
            "settings": self.settings,
            "legs": self.legs,
            "wall_s": round(self.wall_s, 2),
        }


class _Runner:
    """The simulator carrying out the stepper's requests (the daemon's part on a vehicle)."""

    def __init__(self, cfg: Config, rig: SimRig, stepper: PlanStepper, px4: Px4Modes) -> None:
        self.cfg, self.rig, self.stepper, self.px4 = cfg, rig, stepper, px4
        self.queue: collections.deque[VehicleEvent] = collections.deque()
        self.finish: Finish | None = None
        self.finished_s: float | None = None
        self.transport_s: float | None = None
        self.measured0 = 0.0
        self.model_energy: ModelEnergy | None = None
        self.stages: list[tuple[float, str, str]] = []
        self.landed_s: float | None = None
        self.winds: list[tuple[float, float]] = []  # (t, head wind) learned in flight
        self.commands: list[OperatorCommand] = []  # still to send, in time order
        self.replies: list[tuple[OperatorCommand, bool, str]] = []

    def carry(self, t: float, out: Output) -> None:
        if out.setpoint is not None and not out.rejected:  # PX4 flies it in OFFBOARD
            self.px4.offboard_sp = out.setpoint
        for ev in out.events:
            if isinstance(ev, StageChanged):
                self.stages.append((ev.t_s, ev.new.value, ev.reason))
            elif isinstance(ev, WindLearned) and self.stepper.mission is not None:
                self.winds.append((ev.t_s, ev.headwind_mps))
                self.stepper.mission.set_environment(ev.env)  # as the daemon, once its tables exist: its next replan
                if self.model_energy is not None:
                    self.model_energy.headwind_mps = ev.env.headwind_mps
            elif isinstance(ev, LegStarted):
                m = self.stepper.mission
                assert m is not None
                if self.model_energy is None:
                    self.model_energy = ModelEnergy(m.planner.model, m.env.air_density_kgm3, m.env.headwind_mps)
                self.model_energy.use(m.planner.model, m.env.air_density_kgm3, m.env.headwind_mps)
        for req in out.requests:
            self._request(t, req)

    def _request(self, t: float, req: object) -> None:
        ned = self.rig.veh.ned_position()
        if isinstance(req, ArmAndTakeOff):
            self.px4.takeoff(req.altitude_m, ned)
        elif isinstance(req, BuildLeg):
            try:
                self.queue.append(LegBuilt(t, req.index, req.build()))
            except Exception as exc:  # the daemon's bounded build fails the same way: the mission ends safe
                self.queue.append(LegBuildFailed(t, req.index, str(exc)))
        elif isinstance(req, StartOffboard):
            self.px4.offboard_sp = req.setpoint
            self.px4.set_mode("offboard", ned)
            self.transport_s = t
            self.measured0 = self.rig.energy_j
            self.queue.append(OffboardStarted(t))
        elif isinstance(req, Release):
            self.rig.drop_payload()  # the EPM lets go as it hears the command
            self.queue.append(Released(t, True, self.cfg.gripper.release_s))
        elif isinstance(req, HandBack):
            self.px4.set_mode("land" if req.land else "hold", ned)
            self.queue.append(HandedBack(t))
        elif isinstance(req, Hold):
            if self.px4.mode == "offboard":  # only a mode we put PX4 in
                self.px4.set_mode("hold", ned)
        elif isinstance(req, Finish):
            self.finish, self.finished_s = req, t

    def tick(self, t: float) -> None:
        """One mission tick: due events, a sample, PX4's own mode switches, the counters."""
        while self.queue:
            self.carry(t, self.stepper.on_event(self.queue.popleft()))
        while self.commands and self.commands[0].t_s <= t and self.stepper.active:
            cmd = self.commands.pop(0)
            reply = cmd.send(self.stepper)
            self.replies.append((cmd, reply.ok, reply.message))
            self.carry(t, reply.output)
        sample = self.rig.sample(t)
        if self.stepper.active:
            self.carry(t, self.stepper.on_sample(sample))
            while self.queue:
                self.carry(t, self.stepper.on_event(self.queue.popleft()))
        self._account(t, sample)
        pos, vel, yaw, switched = self.px4.command(t, sample.position_ned_m, sample.velocity_ned_mps)
        self.rig.pos_sp, self.rig.vel_sp, self.rig.yaw_sp = pos, vel, yaw
        if switched == "hold" and self.stepper.stage is Stage.TAKING_OFF:
            self.queue.append(TakeoffDone(t))
        if switched == "disarmed" and self.landed_s is None:
            self.landed_s = t

    def _account(self, t: float, sample: Sample) -> None:
        """The daemon's counters: measured and model energy over the streaming stages."""
        st = self.stepper
        if self.transport_s is None or not st.streaming:
            return
        m = st.mission
        me = self.model_energy
        if me is not None and m is not None and m.guard.last_good is sample:
            me.add(t, sample)
        predicted = (me.energy_j, me.covered_s) if me is not None else (0.0, 0.0)
        st.book.account(measured=(self.rig.energy_j - self.measured0, t - self.transport_s), predicted=predicted)

    def over(self, t: float) -> bool:
        """PX4 has done what the end asked: at rest in Hold, or disarmed after the landing."""
        if self.finished_s is None:
            return False
        if t - self.finished_s > ACTION_MAX_S or self.px4.mode == "disarmed":
            return True
        rest = self.px4.at_rest_s
        return self.px4.mode == "hold" and rest is not None and t >= rest + 1.0


def _start_on_ground(rig: SimRig) -> None:
    """On the ground, motors idle, before our take-off (the test vehicle starts there too)."""
    veh = rig.veh
    veh.s = [0.0] * 12
    veh.s[2] = rig.ground.z_m
    rig.ground.landed = True
    rig.ctrl.reset()


def simulate_delivery(
    cfg: Config,
    *,
    distance_m: float,
    lam: float,
    release_at_goal: bool = False,
    return_home: bool = False,
    land: bool = False,
    lambda_return: float | None = None,
    takeoff_altitude_m: float | None = None,
    payload_mass_kg: float | None = None,
    world: Config | None = None,
    vehicle: Config | None = None,
    progress: Callable[[str], None] | None = None,
    commands: Sequence[OperatorCommand] = (),
) -> DeliveryResult:
    """Fly a delivery to B ``distance_m`` north of A in simulated time, as the daemon flies it.

    The plan is the daemon's for the same request (``rtdpd.mission.FlightPlan.delivery``): with
    ``takeoff_altitude_m`` the vehicle starts on the ground and PX4 takes off; otherwise it hovers
    at A in PX4 Hold. ``payload_mass_kg`` overrides ``cfg.payload.mass_kg``; the release at B (with
    ``release_at_goal``) drops the payload from the dynamics and waits the EPM's ``gripper.release_s``.
    ``commands`` are an operator's, each sent at its time. ``SimulationError`` if the plan has not
    ended by ``sim.timeout_s``.
    """
    wall = time.perf_counter()
    if payload_mass_kg is not None:
        cfg = replace_in(cfg, "payload", mass_kg=payload_mass_kg)
    vehicle_cfg = cfg if vehicle is None else vehicle
    if cfg.sim.controller == "px4":  # plan and command within the PX4 limits the vehicle flies with
        cfg, _ = bound_config(cfg, Px4Limits.from_config(cfg.px4))
    plan = FlightPlan.delivery((distance_m, 0.0), lam, takeoff_altitude_m=takeoff_altitude_m,
                               release_at_goal=release_at_goal, return_home=return_home, lambda_return=lambda_return,
                               land=land, payload=cfg.payload.carried)  # fmt: skip
    legs = ConfigLegs(cfg, MissionSettings.from_config(cfg), Planner.from_config(cfg))
    stepper = PlanStepper(plan, legs, payload=cfg.payload.carried, settle_max_s=cfg.mission.handback_settle_max_s)
    rig = SimRig(cfg, vehicle_cfg, world, None)
    px4 = Px4Modes(cfg, rig.ground)
    if takeoff_altitude_m is not None:
        _start_on_ground(rig)
    runner = _Runner(cfg, rig, stepper, px4)
    runner.commands = sorted(commands, key=lambda c: c.t_s)
    px4.set_mode("hold", rig.veh.ned_position())
    runner.carry(0.0, stepper.start(0.0))
    _fly(rig, runner, progress)
    if runner.finish is None:
        raise SimulationError(
            f"the delivery did not end within sim.timeout_s = {cfg.sim.timeout_s:g} s ({stepper.stage.value})"
        )
    settings: dict[str, object] = {"interval_m": cfg.planner.interval_m, "horizon_stages": cfg.planner.horizon_stages,
                "dv_mps": cfg.planner.dv_mps, "takeoff": takeoff_altitude_m is not None, "land": land,
                "release_at_goal": release_at_goal, "return": return_home, "lambda_return": lambda_return}  # fmt: skip
    return _result(runner, settings, time.perf_counter() - wall)


def _fly(rig: SimRig, runner: _Runner, progress: Callable[[str], None] | None) -> tuple[int, float]:
    max_steps = int(runner.cfg.sim.timeout_s / rig.dt)
    stage = runner.stepper.stage
    k, t = 0, 0.0
    for k in range(max_steps + 1):
        t = k * rig.dt
        if rig.mission_due(k):
            runner.tick(t)
            if runner.over(t):
                break
            if progress is not None and runner.stepper.stage is not stage:
                stage = runner.stepper.stage
                progress(f"{t:7.2f} s  {stage.value} ({runner.stepper.leg_name or '-'})")
        rig.advance(k, t)
    return k, t


def _result(runner: _Runner, settings: dict[str, object], wall_s: float) -> DeliveryResult:
    st, finish = runner.stepper, runner.finish
    assert finish is not None and runner.finished_s is not None
    end = runner.finished_s
    t0 = runner.transport_s if runner.transport_s is not None else end
    me = runner.model_energy
    return DeliveryResult(
        outcome=finish.outcome,
        kind=finish.kind,
        legs=st.legs_json(end),
        time_s=end - t0,
        energy_measured_j=st.book.measured[0],
        energy_predicted_j=me.energy_j if me is not None else 0.0,
        energy_planned_j=sum(leg.mission.predicted_energy_j for leg in st.book.legs),
        released=st.released,
        released_where=st.released_where,
        settings=settings,
        log=np.array(runner.rig.rows),
        stages=runner.stages,
        landed_s=runner.landed_s,
        winds_learned=runner.winds,
        replies=runner.replies,
        wall_s=wall_s,
    )
