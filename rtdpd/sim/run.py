"""A whole transport in closed loop: the mission logic flying the 6-DOF hex-rotor.

The mission sees telemetry at ``sim.mission_rate_hz`` and its velocity set-point drives the
simulator's velocity loop, exactly as the daemon's set-points drive PX4's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rtdpd.config import Config
from rtdpd.errors import SimulationError
from rtdpd.mission import MissionSettings, Phase, PlanFailed, Replanned, Sample, TransportMission, WindLearned
from rtdpd.mission.cruise import CruiseMission
from rtdpd.mission.envelope import EnvelopeFault, EnvelopeSettings, EnvelopeSupervisor
from rtdpd.mission.limits import Px4Limits, bound_config
from rtdpd.planner import Planner, environment_from_config
from rtdpd.sim.control import make_control
from rtdpd.sim.faults import Ending, Ground, SimFaults
from rtdpd.sim.multirotor import Environment6Dof, Multirotor, MultirotorParams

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
    if cfg.sim.controller == "px4":  # plan and command within the PX4 limits the vehicle flies with
        cfg, _ = bound_config(cfg, Px4Limits.from_config(cfg.px4))
    planner = Planner.from_config(cfg, payload_mass_kg=payload_mass_kg)
    env = environment_from_config(cfg)
    settings = MissionSettings.from_config(cfg)
    if cruise_mps is None:
        mission = TransportMission(planner, env, settings, lam, (distance_m, 0.0))
    else:
        mission = CruiseMission(planner, env, settings, (distance_m, 0.0), cruise_mps, cfg.airframe.max_accel_mps2)
    sim = cfg.sim
    dt = sim.dt_s
    att_every = max(1, round(1.0 / (sim.attitude_rate_hz * dt)))
    params = MultirotorParams.from_config(vehicle_cfg, payload_mass_kg)
    veh = Multirotor(params, Environment6Dof(world or vehicle_cfg), dt, att_every * dt)
    ctrl_every = max(1, round(1.0 / (sim.control_rate_hz * dt)))
    mission_every = max(1, round(1.0 / (sim.mission_rate_hz * dt)))
    log_every = max(1, round(1.0 / (sim.log_rate_hz * dt)))
    dt_ctrl = ctrl_every * dt
    max_steps = int(sim.timeout_s / dt)

    ctrl = make_control(vehicle_cfg, veh)
    nan3 = (math.nan, math.nan, math.nan)
    setpoint = (0.0, 0.0, 0.0)
    pos_sp = nan3
    yaw_sp = 0.0
    energy = 0.0
    power = veh.electrical_power_w()
    rows: list[list[float]] = []
    decisions: list[tuple[float, float, float]] = []
    failures: list[str] = []
    winds: list[tuple[float, float]] = []
    sweep_max = 0.0
    max_speed = 0.0
    arrived_t: float | None = None
    pending_goal = goal_change
    next_progress = 0.0
    supervisor = EnvelopeSupervisor(EnvelopeSettings.from_config(cfg, planner.model, env.air_density_kgm3))
    ground = Ground(world or cfg)
    ending: Ending | None = None

    for k in range(max_steps + 1):
        t = k * dt
        if faults is not None and t >= faults.t_s:
            veh.cap_thrust(faults.thrust_fraction)
        if ending is not None and k % mission_every == 0:
            pos_sp, setpoint = ending.command(cfg, t, veh.ned_position(), veh.ned_velocity(), ground)
            if ending.finished(t):
                break
        elif k % mission_every == 0:
            if pending_goal is not None and t >= pending_goal.t_s:
                mission.set_goal(pending_goal.goal_ne_m)
                pending_goal = None
            # The simulator's frame is x north / y west / z up (see the test vehicle's ATTITUDE).
            attitude = (veh.s[6], -veh.s[7], -veh.s[8])
            sample = Sample(t, veh.ned_position(), veh.ned_velocity(), attitude)
            if faults is not None:
                sample = faults.reported(sample)
            out = mission.step(sample)
            setpoint = out.setpoint.velocity_ned_mps
            pos_sp = out.setpoint.position_ned_m or nan3
            yaw_sp = math.radians(out.setpoint.yaw_deg)
            for ev in out.events:
                if isinstance(ev, Replanned):
                    sweep_max = max(sweep_max, ev.result.sweep_s)
                    decisions.append((t, ev.s_m, ev.result.decision_mps))
                elif isinstance(ev, PlanFailed):
                    failures.append(ev.message)
                elif isinstance(ev, WindLearned) and isinstance(mission, TransportMission):
                    winds.append((t, ev.headwind_mps))
                    mission.set_environment(ev.env)  # no event loop here: its next replan builds the tables
            if mission.phase is Phase.ARRIVED:
                arrived_t = t
                break
            fault = None
            if mission.guard.last_good is sample:
                fault = supervisor.update(mission, sample, out.setpoint, in_air=not ground.landed)
            elif (why := mission.guard.fault(t)) is not None:  # as the daemon: no trusted position, Hold
                fault = EnvelopeFault(t, "telemetry", "hold", f"telemetry: {why}")
            if fault is not None:
                if strict:
                    raise SimulationError(f"envelope at t = {t:.1f} s: {fault}")
                n, e, _ = veh.ned_position()
                ending = Ending(fault, t, (n, e))
            if mission.phase is Phase.FAILED:
                raise SimulationError(
                    f"the transport stopped {mission.remaining_m:.1f} m before B at t = {t:.1f} s: "
                    f"no feasible plan ({failures[-1] if failures else 'no reason given'})"
                )
            if progress is not None and t >= next_progress:
                progress(1.0 - mission.remaining_m / max(distance_m, 1e-9))
                next_progress = t + 0.5
        if k % ctrl_every == 0:
            ctrl.update(veh, pos_sp, setpoint, yaw_sp, dt_ctrl)
            power = veh.electrical_power_w()
            energy += power * dt_ctrl
            speed = math.hypot(veh.s[3], veh.s[4])
            max_speed = max(max_speed, speed)
        if k % log_every == 0:
            n, e, d = veh.ned_position()
            vn, ve, vd = veh.ned_velocity()
            rows.append(
                [
                    t,
                    n,
                    e,
                    d,
                    vn,
                    ve,
                    vd,
                    setpoint[0],
                    setpoint[1],
                    math.degrees(veh.s[7]),
                    math.degrees(veh.s[6]),
                    veh.drag_force_n(),
                    power,
                    energy,
                ]
            )
        if k % att_every == 0:
            ctrl.attitude(veh, att_every * dt)
        veh.step()
        ground.after_step(veh, t + dt)

    if arrived_t is None and strict:
        raise SimulationError(
            f"the transport did not arrive within sim.timeout_s = {sim.timeout_s:g} s "
            f"({mission.remaining_m:.1f} m short of B)"
        )
    goal = mission.goal_ned
    assert goal is not None
    n, e, _ = veh.ned_position()
    end_t = k * dt
    return SimResult(
        lam=lam,
        time_s=arrived_t if arrived_t is not None else end_t,
        energy_j=energy,
        max_speed_mps=max_speed,
        replans=mission.replans,
        sweep_ms_max=sweep_max * 1e3,
        final_error_m=math.hypot(goal[0] - n, goal[1] - e),
        log=np.array(rows),
        decisions=decisions,
        plan_failures=failures,
        wall_s=time.perf_counter() - wall,
        winds_learned=winds,
        arrived=arrived_t is not None,
        envelope=ending.fault if ending is not None else None,
        ended_s=end_t if ending is not None else None,
        flown_after_fault_m=math.dist((n, e), ending.start_ne) if ending is not None else 0.0,
        ground_contact_s=ground.contact_t_s,
        ground_contact_mps=ground.contact_mps,
    )
