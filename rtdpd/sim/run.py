"""A whole transport in closed loop: the mission logic flying the 6-DOF hex-rotor.

The mission sees telemetry at ``sim.mission_rate_hz`` and its velocity set-point drives the
simulator's velocity loop, exactly as the daemon's set-points drive PX4's.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rtdpd.config import Config
from rtdpd.errors import SimulationError
from rtdpd.mission import (
    Event,
    MissionSettings,
    Phase,
    PlanFailed,
    Replanned,
    Sample,
    Setpoint,
    TransportMission,
    WindLearned,
)
from rtdpd.mission.cruise import CruiseMission
from rtdpd.mission.envelope import EnvelopeFault, EnvelopeSettings, EnvelopeSupervisor
from rtdpd.mission.limits import Px4Limits, bound_config
from rtdpd.planner import Planner, environment_from_config
from rtdpd.sim.control import make_control
from rtdpd.sim.faults import Ending, Ground, SimFaults
from rtdpd.sim.multirotor import Environment6Dof, Multirotor, MultirotorParams

__all__ = ["LOG_COLUMNS", "GoalChange", "SimResult", "SimRig", "SimulationError", "simulate_transport"]

LOG_COLUMNS = (
    "t_s",
    "north_m",
    "east_m",
    "down_m",
    "v_north_mps",
    "v_east_mps",
    "v_down_mps",
    "sp_north_mps",
    "sp_east_mps",
    "pitch_deg",
    "roll_deg",
    "drag_n",
    "power_w",
    "energy_j",
)


@dataclass(frozen=True)
class GoalChange:
    """At ``t_s`` seconds, move the goal to ``goal_ne_m`` (m north, east of A)."""

    t_s: float
    goal_ne_m: tuple[float, float]


@dataclass
class SimResult:
    lam: float
    time_s: float
    energy_j: float
    max_speed_mps: float
    replans: int
    sweep_ms_max: float
    final_error_m: float
    log: NDArray[np.float64]  # rows of LOG_COLUMNS
    decisions: list[tuple[float, float, float]] = field(default_factory=list)  # (t, s, v decided)
    plan_failures: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    winds_learned: list[tuple[float, float]] = field(default_factory=list)  # (t, head wind) announced
    arrived: bool = True  # False: ended by the envelope, or (``strict=False``) out of time
    envelope: EnvelopeFault | None = None  # the fault that ended the leg, with PX4's action flown after it
    ended_s: float | None = None  # when that action was done (at rest in Hold, on the ground after Land)
    flown_after_fault_m: float = 0.0  # horizontal distance from the fault to the end
    ground_contact_s: float | None = None  # first touch of the ground, and its vertical speed
    ground_contact_mps: float | None = None

    def to_json(self) -> dict[str, float | int]:
        return {
            "time_s": round(self.time_s, 3),
            "energy_kj": round(self.energy_j / 1000.0, 4),
            "max_speed_mps": round(self.max_speed_mps, 3),
            "replans": self.replans,
            "sweep_ms_max": round(self.sweep_ms_max, 3),
            "final_error_m": round(self.final_error_m, 3),
        }

    def column(self, name: str) -> NDArray[np.float64]:
        return self.log[:, LOG_COLUMNS.index(name)]


class SimRig:
    """The simulated vehicle: the 6-DOF multirotor flown by PX4's control (or the paper's) at the
    simulator's rates, with the ground under it, its electrical energy and the flight log.

    A runner (a transport, a delivery) sets ``pos_sp``/``vel_sp``/``yaw_sp`` when
    :meth:`mission_due` and calls :meth:`advance` once per physics step.
    """

    def __init__(self, cfg: Config, vehicle_cfg: Config, world: Config | None, payload_mass_kg: float | None,
                 faults: SimFaults | None = None) -> None:  # fmt: skip
        sim = cfg.sim
        self.dt = dt = sim.dt_s
        self.att_every = max(1, round(1.0 / (sim.attitude_rate_hz * dt)))
        self.params = MultirotorParams.from_config(vehicle_cfg, payload_mass_kg)
        self.bare_mass_kg = vehicle_cfg.airframe.mass_kg
        self.veh = Multirotor(self.params, Environment6Dof(world or vehicle_cfg), dt, self.att_every * dt)
        self.ctrl_every = max(1, round(1.0 / (sim.control_rate_hz * dt)))
        self.mission_every = max(1, round(1.0 / (sim.mission_rate_hz * dt)))
        self.log_every = max(1, round(1.0 / (sim.log_rate_hz * dt)))
        self.ctrl = make_control(vehicle_cfg, self.veh)
        self.ground = Ground(world or cfg)
        self.faults = faults
        self.pos_sp: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self.vel_sp: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.yaw_sp = 0.0
        self.energy_j = 0.0
        self.power_w = self.veh.electrical_power_w()
        self.max_speed_mps = 0.0
        self.rows: list[list[float]] = []

    def mission_due(self, k: int) -> bool:
        return k % self.mission_every == 0

    def sample(self, t: float) -> Sample:
        """Telemetry now; the simulator's frame is x north / y west / z up (see the test vehicle's ATTITUDE)."""
        veh = self.veh
        attitude = (veh.s[6], -veh.s[7], -veh.s[8])
        sample = Sample(t, veh.ned_position(), veh.ned_velocity(), attitude)
        return self.faults.reported(sample) if self.faults is not None else sample

    def drop_payload(self) -> None:
        """The EPM let go: the payload's mass and drag leave the dynamics (as the test vehicle's)."""
        p = dataclasses.replace(self.veh.p, mass_kg=self.bare_mass_kg, payload_cd_area=0.0)
        self.veh.set_params(p)
        if hasattr(self.ctrl, "mass_kg"):
            self.ctrl.mass_kg = p.mass_kg  # PX4's hover-thrust estimate, taken as converged

    def advance(self, k: int, t: float) -> None:
        """Control (at its rate), the log, attitude control and one physics step at ``t``."""
        veh, dt = self.veh, self.dt
        if k % self.ctrl_every == 0:
            dt_ctrl = self.ctrl_every * dt
            self.ctrl.update(veh, self.pos_sp, self.vel_sp, self.yaw_sp, dt_ctrl)
            self.power_w = veh.electrical_power_w()
            self.energy_j += self.power_w * dt_ctrl
            self.max_speed_mps = max(self.max_speed_mps, math.hypot(veh.s[3], veh.s[4]))
        if k % self.log_every == 0:
            n, e, d = veh.ned_position()
            vn, ve, vd = veh.ned_velocity()
            sp = self.vel_sp
            self.rows.append([t, n, e, d, vn, ve, vd, sp[0], sp[1], math.degrees(veh.s[7]), math.degrees(veh.s[6]),
                              veh.drag_force_n(), self.power_w, self.energy_j])  # fmt: skip
        if k % self.att_every == 0:
            self.ctrl.attitude(veh, self.att_every * dt)
        veh.step()
        self.ground.after_step(veh, t + dt)


def _transport_mission(
    cfg: Config, lam: float, distance_m: float, payload_mass_kg: float | None, cruise_mps: float | None
) -> tuple[Config, Planner, TransportMission | CruiseMission]:
    if cfg.sim.controller == "px4":  # plan and command within the PX4 limits the vehicle flies with
        cfg, _ = bound_config(cfg, Px4Limits.from_config(cfg.px4))
    planner = Planner.from_config(cfg, payload_mass_kg=payload_mass_kg)
    env = environment_from_config(cfg)
    settings = MissionSettings.from_config(cfg)
    if cruise_mps is None:
        return cfg, planner, TransportMission(planner, env, settings, lam, (distance_m, 0.0))
    mission = CruiseMission(planner, env, settings, (distance_m, 0.0), cruise_mps, cfg.airframe.max_accel_mps2)
    return cfg, planner, mission


class _TransportRun:
    """One transport's mission ticks on a :class:`SimRig`: events, the envelope, the ending."""

    def __init__(self, cfg: Config, rig: SimRig, mission: TransportMission | CruiseMission, planner: Planner,
                 *, goal_change: GoalChange | None, strict: bool, progress: Callable[[float], None] | None,
                 distance_m: float) -> None:  # fmt: skip
        self.cfg, self.rig, self.mission, self.strict = cfg, rig, mission, strict
        env = mission.env
        self.supervisor = EnvelopeSupervisor(EnvelopeSettings.from_config(cfg, planner.model, env.air_density_kgm3))
        self.pending_goal = goal_change
        self.progress, self.distance_m, self.next_progress = progress, distance_m, 0.0
        self.decisions: list[tuple[float, float, float]] = []
        self.failures: list[str] = []
        self.winds: list[tuple[float, float]] = []
        self.sweep_max = 0.0
        self.arrived_t: float | None = None
        self.ending: Ending | None = None

    def tick(self, t: float) -> bool:
        """One mission tick; True when the run is over."""
        rig, mission = self.rig, self.mission
        if self.ending is not None:
            rig.pos_sp, rig.vel_sp = self.ending.command(self.cfg, t, rig.veh.ned_position(), rig.veh.ned_velocity(),
                                                         rig.ground)  # fmt: skip
            return self.ending.finished(t)
        if self.pending_goal is not None and t >= self.pending_goal.t_s:
            mission.set_goal(self.pending_goal.goal_ne_m)
            self.pending_goal = None
        sample = rig.sample(t)
        out = mission.step(sample)
        rig.vel_sp = out.setpoint.velocity_ned_mps
        rig.pos_sp = out.setpoint.position_ned_m or (math.nan, math.nan, math.nan)
        rig.yaw_sp = math.radians(out.setpoint.yaw_deg)
        self._events(t, out.events)
        if mission.phase is Phase.ARRIVED:
            self.arrived_t = t
            return True
        self._supervise(t, sample, out.setpoint)
        if self.progress is not None and t >= self.next_progress:
            self.progress(1.0 - mission.remaining_m / max(self.distance_m, 1e-9))
            self.next_progress = t + 0.5
        return False

    def _events(self, t: float, events: list[Event]) -> None:
        for ev in events:
            if isinstance(ev, Replanned):
                self.sweep_max = max(self.sweep_max, ev.result.sweep_s)
                self.decisions.append((t, ev.s_m, ev.result.decision_mps))
            elif isinstance(ev, PlanFailed):
                self.failures.append(ev.message)
            elif isinstance(ev, WindLearned) and isinstance(self.mission, TransportMission):
                self.winds.append((t, ev.headwind_mps))
                self.mission.set_environment(ev.env)  # no event loop here: its next replan builds the tables

    def _supervise(self, t: float, sample: Sample, setpoint: Setpoint) -> None:
        mission = self.mission
        fault = None
        if mission.guard.last_good is sample:
            fault = self.supervisor.update(mission, sample, setpoint, in_air=not self.rig.ground.landed)
        elif (why := mission.guard.fault(t)) is not None:  # as the daemon: no trusted position, Hold
            fault = EnvelopeFault(t, "telemetry", "hold", f"telemetry: {why}")
        if fault is not None:
            if self.strict:
                raise SimulationError(f"envelope at t = {t:.1f} s: {fault}")
            n, e, _ = self.rig.veh.ned_position()
            self.ending = Ending(fault, t, (n, e))
        if mission.phase is Phase.FAILED:
            raise SimulationError(
                f"the transport stopped {mission.remaining_m:.1f} m before B at t = {t:.1f} s: "
                f"no feasible plan ({self.failures[-1] if self.failures else 'no reason given'})"
            )

    def result(self, lam: float, end_t: float, wall_s: float) -> SimResult:
        rig, mission, ending = self.rig, self.mission, self.ending
        if self.arrived_t is None and self.strict:
            raise SimulationError(
                f"the transport did not arrive within sim.timeout_s = {self.cfg.sim.timeout_s:g} s "
                f"({mission.remaining_m:.1f} m short of B)"
            )
        goal = mission.goal_ned
        assert goal is not None
        n, e, _ = rig.veh.ned_position()
        return SimResult(
            lam=lam,
            time_s=self.arrived_t if self.arrived_t is not None else end_t,
            energy_j=rig.energy_j,
            max_speed_mps=rig.max_speed_mps,
            replans=mission.replans,
            sweep_ms_max=self.sweep_max * 1e3,
            final_error_m=math.hypot(goal[0] - n, goal[1] - e),
            log=np.array(rig.rows),
            decisions=self.decisions,
            plan_failures=self.failures,
            wall_s=wall_s,
            winds_learned=self.winds,
            arrived=self.arrived_t is not None,
            envelope=ending.fault if ending is not None else None,
            ended_s=end_t if ending is not None else None,
            flown_after_fault_m=math.dist((n, e), ending.start_ne) if ending is not None else 0.0,
            ground_contact_s=rig.ground.contact_t_s,
            ground_contact_mps=rig.ground.contact_mps,
        )


def simulate_transport(
    cfg: Config,
    lam: float,
    distance_m: float,
    *,
    goal_change: GoalChange | None = None,
    payload_mass_kg: float | None = None,
    cruise_mps: float | None = None,
    progress: Callable[[float], None] | None = None,
    world: Config | None = None,
    faults: SimFaults | None = None,
    strict: bool = True,
    vehicle: Config | None = None,
) -> SimResult:
    """Fly A → B (B ``distance_m`` north of A) and return time, energy and the flight log.

    The vehicle starts hovering at A at the transport altitude. The journey ends when the
    mission declares it has arrived (within ``sim.arrival_tolerance_m`` and slower than
    ``sim.arrival_speed_mps``); ``SimulationError`` if that has not happened by
    ``sim.timeout_s``. ``progress`` is called with the fraction of the distance covered.
    With ``cruise_mps`` the vehicle flies the PX4-style constant-speed leg instead of the
    RTDP (``lam`` is then ignored). ``world`` is the config whose environment (wind) the
    vehicle flies in, when it differs from what the mission is told (``cfg``).

    The flight-envelope supervisor (``cfg.envelope``) watches every sample, as in the daemon;
    a fault raises ``SimulationError`` naming it, or with ``strict=False`` PX4's action (brake
    and Hold, or Land) is flown and the result says what happened (``envelope``, ``ended_s``);
    ``strict=False`` also returns a flight out of time instead of raising. ``vehicle`` is the
    config whose airframe and PX4 gains the simulated vehicle really has, when the mission's
    model is another (a wrong airframe model: the F550 defaults flying PX4 SIH's quad). ``faults`` injects
    a thrust cap or a drifting reported height. A telemetry fault (no trusted position for
    ``mission.stale_after_s``) ends the leg in Hold as the daemon's does (``envelope.kind``
    "telemetry").
    """
    wall = time.perf_counter()
    vehicle_cfg = cfg if vehicle is None else vehicle
    cfg, planner, mission = _transport_mission(cfg, lam, distance_m, payload_mass_kg, cruise_mps)
    rig = SimRig(cfg, vehicle_cfg, world, payload_mass_kg, faults)
    run = _TransportRun(cfg, rig, mission, planner, goal_change=goal_change, strict=strict, progress=progress,
                        distance_m=distance_m)  # fmt: skip
    max_steps = int(cfg.sim.timeout_s / rig.dt)
    k = 0
    for k in range(max_steps + 1):
        t = k * rig.dt
        if faults is not None and t >= faults.t_s:
            rig.veh.cap_thrust(faults.thrust_fraction)
        if rig.mission_due(k) and run.tick(t):
            break
        rig.advance(k, t)
    return run.result(lam, k * rig.dt, time.perf_counter() - wall)
