"""The flight-envelope supervisor: synthetic samples for every check and the flights it must
leave alone, then whole 6-DOF flights (simulated time) with the faults of the field table."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from rtdpd.config import Config, config_from_dict, replace_in
from rtdpd.errors import ConfigError, SimulationError
from rtdpd.mission.envelope import EnvelopeFault, EnvelopeSettings, EnvelopeSupervisor
from rtdpd.mission.transport import Phase
from rtdpd.mission.types import Sample, Setpoint
from rtdpd.paper import paper_config
from rtdpd.planner import Planner, environment_from_config
from rtdpd.sim import GoalChange, simulate_transport
from rtdpd.sim.faults import SimFaults

DT = 0.05  # 20 Hz, the daemon's tick
HEIGHT = -10.0  # commanded down (m)


@dataclass
class Leg:
    """What the supervisor reads of a TransportMission."""

    phase: Phase = Phase.TRANSPORT
    origin: tuple[float, float] = (0.0, 0.0)
    unit: tuple[float, float] = (1.0, 0.0)
    distance_m: float = 200.0
    down_hold: float = HEIGHT
    goal: tuple[float, float] = (200.0, 0.0)
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def goal_ned(self) -> tuple[float, float, float]:
        return (self.goal[0], self.goal[1], self.down_hold)

    def retarget(self, here: tuple[float, float], goal: tuple[float, float]) -> None:
        """A goal change: a new track from ``here``."""
        dn, de = goal[0] - here[0], goal[1] - here[1]
        d = math.hypot(dn, de)
        self.origin, self.unit, self.distance_m, self.goal = here, (dn / d, de / d), d, goal


def level(pitch_deg: float = 0.0, roll_deg: float = 0.0) -> tuple[float, float, float]:
    """Attitude tilted forward (towards north, B) by ``pitch_deg``, right (east) by ``roll_deg``."""
    return (math.radians(roll_deg), -math.radians(pitch_deg), 0.0)


class Flight:
    """Feeds a supervisor kinematic samples: velocity per tick, integrated into position."""

    def __init__(self, settings: EnvelopeSettings | None = None, leg: Leg | None = None) -> None:
        self.sup = EnvelopeSupervisor(settings or EnvelopeSettings(reach_mps=13.5))
        self.leg = leg or Leg()
        self.t = 0.0
        self.pos = [0.0, 0.0, HEIGHT]
        self.faults: list[EnvelopeFault] = []

    def fly(self, seconds: float, v: tuple[float, float, float], sp: tuple[float, float, float] | None = None,
            *, accel: tuple[float, float] = (0.0, 0.0), pitch_deg: float = 0.0, roll_deg: float = 0.0,
            in_air: bool | None = True) -> EnvelopeFault | None:  # fmt: skip
        vel = list(v)
        for _ in range(round(seconds / DT)):
            self.t += DT
            vel[0] += accel[0] * DT
            vel[1] += accel[1] * DT
            for i in range(3):
                self.pos[i] += vel[i] * DT
            here = (self.pos[0], self.pos[1], self.pos[2])
            sample = Sample(self.t, here, (vel[0], vel[1], vel[2]), level(pitch_deg, roll_deg))
            cmd = Setpoint(sp if sp is not None else (vel[0], vel[1], 0.0), 0.0, "test")
            fault = self.sup.update(self.leg, sample, cmd, in_air)
            if fault is not None:
                return fault
        return None


# --------------------------------------------------------------------------- what ends a leg


def test_sink_beyond_the_command_lands_and_names_the_figure() -> None:
    f = Flight()
    assert f.fly(5.0, (8.0, 0.0, 0.0)) is None
    fault = f.fly(3.0, (8.0, 0.0, 2.5), sp=(8.0, 0.0, -1.0))
    assert fault is not None and fault.kind == "sink" and fault.action == "land"
    assert "sinking 2.5 m/s" in fault.message and "below the commanded height" in fault.message
    assert fault.t_s - 5.0 == pytest.approx(1.0, abs=0.1)  # vz_err_time_s after the onset


def test_ground_contact_lands() -> None:
    f = Flight()
    assert f.fly(2.0, (5.0, 0.0, 0.0), in_air=None) is None  # unknown is not "on the ground"
    fault = f.fly(1.0, (0.0, 0.0, 0.0), sp=(5.0, 0.0, 0.0), in_air=False)
    assert fault is not None and fault.kind == "ground" and fault.action == "land"
    assert fault.t_s - 2.0 <= 0.4


def test_uncommanded_climb_and_height_hold() -> None:
    f = Flight()
    fault = f.fly(3.0, (5.0, 0.0, -2.0), sp=(5.0, 0.0, 0.0))
    assert fault is not None and (fault.kind, fault.action) == ("climb", "hold") and "climbing 2.0 m/s" in fault.message
    # Slowly (within the vertical bound) 3 m high: the height bound.
    f = Flight()
    fault = f.fly(10.0, (5.0, 0.0, -0.5), sp=(5.0, 0.0, -0.3))
    assert fault is not None and fault.kind == "height" and fault.action == "hold"
    assert "3.3 m above the commanded height" in fault.message  # 3 m, held alt_err_time_s


def test_below_and_still_sinking_while_climbing_is_commanded_lands() -> None:
    f = Flight()
    fault = f.fly(10.0, (5.0, 0.0, 0.9), sp=(5.0, 0.0, -0.5))  # 1.4 m/s short of the climb: under the bound
    assert fault is not None and fault.kind == "height" and fault.action == "land"


def test_overspeed_holds() -> None:
    f = Flight()
    fault = f.fly(10.0, (9.0, 0.0, 0.0), sp=(5.0, 0.0, 0.0))
    assert fault is not None and fault.kind == "overspeed" and fault.action == "hold"
    assert "ground speed 9.0 m/s" in fault.message and "commanded 5.0 m/s" in fault.message


def test_receding_from_b_holds() -> None:
    f = Flight()
    assert f.fly(4.0, (5.0, 0.0, 0.0)) is None
    fault = f.fly(10.0, (-2.0, 0.0, 0.0), sp=(3.0, 0.0, 0.0))
    assert fault is not None and fault.kind == "receding" and fault.action == "hold"
    assert "distance to B grew" in fault.message


def test_no_progress_holds_after_the_bound() -> None:
    f = Flight()
    assert f.fly(5.0, (5.0, 0.0, 0.0)) is None
    fault = f.fly(30.0, (0.0, 0.0, 0.0), sp=(4.0, 0.0, 0.0))
    assert fault is not None and fault.kind == "progress" and fault.action == "hold"
    assert fault.t_s - 5.0 == pytest.approx(15.0, abs=0.2)
    assert "no progress towards B for 15 s" in fault.message


def test_stuck_near_b_in_the_final_horizon_is_no_progress() -> None:
    """The field's "stayed 'final horizon' 80 s": 1.5 m before B, not moving."""
    f = Flight(leg=Leg(phase=Phase.FINAL, distance_m=20.0, goal=(20.0, 0.0)))
    assert f.fly(1.85, (10.0, 0.0, 0.0)) is None
    fault = f.fly(30.0, (0.0, 0.0, 0.0), sp=(0.5, 0.0, 0.0))
    assert fault is not None and fault.kind == "progress"


def test_wind_beyond_reach_lands_and_names_the_wind() -> None:
    f = Flight()
    fault = f.fly(10.0, (-6.0, 0.0, 0.0), sp=(8.0, 0.0, 0.0), pitch_deg=44.0)
    assert fault is not None and fault.kind == "wind" and fault.action == "land"
    assert "wind about 19.5 m/s from 0 deg" in fault.message and "-6.0 m/s the way full tilt" in fault.message
    # Already 6 m/s away at the leg's start: a third of the braking grace (2 s), then wind_time_s.
    assert fault.t_s == pytest.approx(4.0, abs=0.15)


def test_cross_and_tail_winds_beyond_reach_land_too() -> None:
    f = Flight()  # full tilt west (into a wind from the west), blown east at 5 m/s
    fault = f.fly(10.0, (3.0, 5.0, 0.0), sp=(8.0, 0.0, 0.0), pitch_deg=0.0, roll_deg=-44.0)
    assert fault is not None and fault.kind == "wind" and "from 261 deg" in fault.message  # (3, 18.5) m/s
    f = Flight()  # full tilt back (south) and still running north faster than asked: a tail wind
    fault = f.fly(10.0, (12.0, 0.0, 0.0), sp=(6.0, 0.0, 0.0), pitch_deg=-44.0)
    assert fault is not None and fault.kind == "wind" and "from 180 deg" in fault.message


def test_a_fault_is_latched_and_disabled_means_nothing() -> None:
    f = Flight()
    first = f.fly(3.0, (8.0, 0.0, 2.5), sp=(8.0, 0.0, 0.0))
    assert first is not None and f.fly(1.0, (8.0, 0.0, 0.0)) is first
    off = Flight(EnvelopeSettings(enabled=False))
    assert off.fly(5.0, (8.0, 0.0, 5.0), in_air=False) is None


# --------------------------------------------------------------------------- what must not


def test_take_off_hover_and_a_slow_start_pass() -> None:
    f = Flight()
    assert f.fly(10.0, (0.0, 0.0, 0.0), sp=(0.0, 0.0, 0.0)) is None  # hovering at A before the plan moves
    assert f.fly(4.0, (0.0, 0.0, 0.0), accel=(2.0, 0.0), pitch_deg=12.0) is None


def test_braking_and_the_final_approach_pass() -> None:
    leg = Leg(phase=Phase.FINAL, distance_m=60.0, goal=(60.0, 0.0))
    f = Flight(leg=leg)
    assert f.fly(2.0, (12.0, 0.0, 0.0)) is None
    # The set-point drops to zero at once; PX4 brakes at 2.5 m/s² (softer than the limit).
    assert f.fly(4.8, (12.0, 0.0, 0.0), sp=(0.0, 0.0, 0.0), accel=(-2.5, 0.0), pitch_deg=-14.0) is None
    # The linear approach to B: speed = 1/s × distance left, for 20 s.
    for _ in range(400):
        rem = leg.goal[0] - f.pos[0]
        assert f.fly(DT, (1.0 * rem, 0.0, 0.0)) is None


def test_a_goal_moved_behind_the_vehicle_passes() -> None:
    f = Flight()
    assert f.fly(10.0, (12.0, 0.0, 0.0)) is None
    f.leg.retarget((f.pos[0], f.pos[1]), (f.pos[0] - 30.0, 0.0))  # 30 m behind, at 12 m/s
    v = 12.0
    for _ in range(round(20.0 / DT)):  # brake at 3 m/s² (full tilt towards the new B), then fly back
        v = max(-6.0, v - 3.0 * DT)
        assert f.fly(DT, (v, 0.0, 0.0), sp=(-6.0, 0.0, 0.0), pitch_deg=-44.0 if v > 0 else 0.0) is None


def test_a_turn_of_the_goal_and_a_lambda_change_pass() -> None:
    f = Flight()
    assert f.fly(8.0, (10.0, 0.0, 0.0)) is None
    f.leg.retarget((f.pos[0], f.pos[1]), (f.pos[0], 100.0))  # 90° to the east
    vn, ve = 10.0, 0.0
    for _ in range(round(12.0 / DT)):
        vn, ve = max(0.0, vn - 3.0 * DT), min(8.0, ve + 3.0 * DT)
        assert f.fly(DT, (vn, ve, 0.0), sp=(0.0, 8.0, 0.0)) is None
    f.leg.retarget((f.pos[0], f.pos[1]), f.leg.goal)  # λ changed: the same goal, a new track
    assert f.fly(3.0, (0.0, 8.0, 0.0)) is None


def test_overshooting_b_and_coming_back_passes() -> None:
    leg = Leg(phase=Phase.FINAL, distance_m=40.0, goal=(40.0, 0.0))
    f = Flight(leg=leg)
    assert f.fly(4.0, (10.0, 0.0, 0.0)) is None
    v = 10.0
    for _ in range(round(16.0 / DT)):  # brakes late: passes B at 10 m/s, 25 m beyond (2 m/s²), comes back
        rem = leg.goal[0] - f.pos[0]
        v = max(v - 2.0 * DT, 1.0 * rem) if v > 6.0 or rem < 0 else v
        assert f.fly(DT, (v, 0.0, 0.0), sp=(1.0 * rem, 0.0, 0.0)) is None


def test_set_back_by_a_gust_then_creeping_on_is_progress() -> None:
    f = Flight()
    assert f.fly(2.0, (-1.0, 0.0, 0.0), sp=(1.0, 0.0, 0.0)) is None  # blown 2 m behind A
    assert f.fly(30.0, (0.15, 0.0, 0.0), sp=(0.3, 0.0, 0.0)) is None  # 1 m per 6.7 s


def test_a_known_head_wind_below_the_tilt_limit_passes() -> None:
    f = Flight()
    assert f.fly(30.0, (3.0, 0.0, 0.0), pitch_deg=35.0) is None  # 35° is PX4's 45° with margin


def test_settings_from_config_read_px4_and_the_airframe() -> None:
    cfg = replace_in(Config(), "px4", MPC_TILTMAX_AIR=35.0)
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)
    st = EnvelopeSettings.from_config(cfg, planner.model, env.air_density_kgm3)
    assert st.tilt_max_rad == pytest.approx(math.radians(35.0))
    wide = EnvelopeSettings.from_config(Config(), planner.model, env.air_density_kgm3)
    assert 8.0 < st.reach_mps < wide.reach_mps < 30.0
    assert st.accel_mps2 == min(cfg.px4.MPC_ACC_HOR, cfg.airframe.max_accel_mps2)


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [("alt_err_max_m", 0.1, "alt_err_max_m"), ("progress_timeout_s", "x", "progress_timeout_s"),
     ("wind_tilt_fraction", 1.5, "wind_tilt_fraction"), ("nonsense", 1, "unknown key")],
)  # fmt: skip
def test_envelope_config_is_validated(key: str, value: object, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        config_from_dict({"envelope": {key: value}})


# --------------------------------------------------------------------------- 6-DOF flights


@pytest.mark.sim
def test_sim_thrust_cap_lands_within_seconds() -> None:
    """The field's "thrust capped: ground contact at 9 m/s, still 'transport' 64 s later"."""
    cfg = Config()
    cap = SimFaults(t_s=5.0, thrust_fraction=0.3)
    off = replace_in(replace_in(cfg, "envelope", enabled=False), "sim", timeout_s=20.0)  # contact at 8 s
    before = simulate_transport(off, 0.5, 150.0, faults=cap, strict=False)
    assert not before.arrived and before.envelope is None and before.ground_contact_mps is not None
    r = simulate_transport(cfg, 0.5, 150.0, faults=cap, strict=False)
    f = r.envelope
    assert f is not None and f.kind == "sink" and f.action == "land"
    assert f.t_s - cap.t_s < 2.5  # detected well before the ground (10 m below)
    assert f.t_s < r.ground_contact_s  # type: ignore[operator]
    assert r.ended_s is not None and r.ended_s < 20.0
    with pytest.raises(SimulationError, match=r"envelope .* sinking"):
        simulate_transport(cfg, 0.5, 150.0, faults=cap)


@pytest.mark.sim
def test_sim_head_wind_beyond_reach_lands() -> None:
    """The field's "20 m/s head wind: blown 490 m backwards in 60 s, no warning"."""
    cfg = paper_config()
    world = replace_in(cfg, "environment", wind_speed_mps=20.0, wind_from_deg=0.0)
    off = replace_in(replace_in(cfg, "envelope", enabled=False), "sim", timeout_s=60.0)
    before = simulate_transport(off, 0.5, 150.0, world=world, strict=False)
    assert before.log[-1][1] < -300.0  # blown back over 300 m in the minute, unflagged
    r = simulate_transport(cfg, 0.5, 150.0, world=world, strict=False)
    f = r.envelope
    assert f is not None and f.kind == "wind" and f.action == "land"
    assert f.t_s < 6.0 and f.figures["wind_mps"] > 15.0
    assert r.ground_contact_s is not None and r.ground_contact_mps is not None and r.ground_contact_mps < 2.0
    assert r.log[-1][1] > -100.0  # down within 100 m of A, not 490 m away
    side = replace_in(world, "environment", wind_from_deg=90.0)  # from the side: blown west
    f = simulate_transport(cfg, 0.5, 150.0, world=side, strict=False).envelope
    assert f is not None and f.kind == "wind" and f.action == "land" and 15.0 < f.figures["wind_mps"] < 25.0


@pytest.mark.sim
def test_sim_flown_into_the_ground_lands() -> None:
    """The field's "reported height drifts: flew into the ground at B, stayed 'final horizon' 80 s".

    The telemetry windows see the drift first (Hold before the ground); with them blind to it
    (tolerances wide open) the envelope is the backstop: ground contact ends the leg in Land."""
    cfg = Config()
    drift = SimFaults(t_s=2.0, reported_up_drift_mps=0.4)
    blind = replace_in(cfg, "telemetry", height_tolerance_m=100.0, height_growth_mps=10.0)
    off = replace_in(replace_in(blind, "envelope", enabled=False), "sim", timeout_s=32.0)  # contact at 28 s
    before = simulate_transport(off, 0.7, 250.0, faults=drift, strict=False)
    assert not before.arrived and before.ground_contact_s is not None
    r = simulate_transport(blind, 0.7, 250.0, faults=drift, strict=False)
    f = r.envelope
    assert f is not None and f.kind == "ground" and f.action == "land"
    assert f.t_s - r.ground_contact_s < 1.5  # type: ignore[operator]
    seen = simulate_transport(cfg, 0.7, 250.0, faults=drift, strict=False)
    assert seen.envelope is not None and seen.envelope.kind == "telemetry" and seen.envelope.action == "hold"
    assert seen.ground_contact_s is None and seen.envelope.t_s < 2.0 + 10.0


@pytest.mark.parametrize(
    ("what", "kw", "env"),
    [
        ("λ 0.2, 250 m", {"lam": 0.2, "distance_m": 250.0}, {}),
        ("Table 1's payload, λ 0.5", {"lam": 0.5, "distance_m": 150.0, "payload_mass_kg": 0.586}, {}),
        ("goal moved behind the vehicle", {"lam": 0.2, "distance_m": 150.0,
                                           "goal_change": GoalChange(9.0, (20.0, 0.0))}, {}),
        ("goal turned sideways", {"lam": 0.5, "distance_m": 120.0, "goal_change": GoalChange(6.0, (60.0, 60.0))}, {}),
        ("a 6 m/s head wind the planner knows", {"lam": 0.5, "distance_m": 120.0}, {"wind_speed_mps": 6.0}),
        ("a 6 m/s tail wind the planner knows", {"lam": 0.5, "distance_m": 120.0},
         {"wind_speed_mps": 6.0, "wind_from_deg": 180.0}),
    ],
)  # fmt: skip
@pytest.mark.sim
def test_sim_normal_flights_are_left_alone(what: str, kw: dict[str, object], env: dict[str, float]) -> None:
    cfg = replace_in(Config(), "environment", **env) if env else Config()
    r = simulate_transport(cfg, **kw)  # type: ignore[arg-type]
    assert r.arrived and r.envelope is None, what


@pytest.mark.sim
def test_sim_ending_brakes_then_holds_and_lands_at_px4s_speeds() -> None:
    from rtdpd.sim.faults import Ending, Ground

    cfg = Config()
    ground = Ground(cfg)
    hold = Ending(EnvelopeFault(0.0, "progress", "hold", "test"), 0.0, (5.0, 0.0))
    pos, vel = hold.command(cfg, 0.1, (5.0, 0.0, -10.0), (4.0, 0.0, 0.0), ground)
    assert vel == (0.0, 0.0, 0.0) and all(math.isnan(p) for p in pos)  # braking: zero velocity
    pos, vel = hold.command(cfg, 2.0, (8.0, 0.0, -10.0), (0.1, 0.0, 0.0), ground)
    assert pos == (8.0, 0.0, -10.0) and all(math.isnan(v) for v in vel)  # at rest: PX4 Hold there
    assert not hold.finished(2.5) and hold.finished(3.0)
    land = Ending(EnvelopeFault(0.0, "sink", "land", "test"), 0.0, (5.0, 1.0))
    # The simulator's NED is from A, at the transport height: 10 m above the ground by default.
    pos, vel = land.command(cfg, 0.1, (6.0, 1.0, 0.0), (3.0, 0.0, 1.0), ground)
    assert pos[:2] == (5.0, 1.0) and vel[2] == cfg.px4.MPC_Z_VEL_MAX_DN  # 10 m up: the fast descent
    _, vel = land.command(cfg, 5.0, (5.0, 1.0, 7.0), (0.0, 0.0, 1.0), ground)  # 3 m up
    assert vel[2] == cfg.px4.MPC_LAND_SPEED and not land.finished(5.0)
