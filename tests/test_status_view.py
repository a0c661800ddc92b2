"""What ``rtdpd status`` and the journal tell beyond the daemon's own state (issue 17, item 4),
all in simulated time: the phase (PX4's landing or failsafe after a mission, the return leg's
hover at A), the plan's ETA on a mission flown on its own set-points, λ per leg, both frames,
the flight log's path, the landed/disarmed events, the ground station's texts of the return
leg, PX4's parameter values as set, the in-place redraw of ``--follow``, the start-up line,
the vehicle's firmware read (bounded, retried) and MAVSDK's teardown noise."""

from __future__ import annotations

import asyncio
import math
import struct
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from rtdpd.config import Config
from rtdpd.io.px4_values import px4_float
from rtdpd.io.vehicle_info import VehicleInfoReader, firmware_text
from rtdpd.mission import MissionSettings, Phase, Sample, TransportMission
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.ground import mission_text
from rtdpd.service.mavsdk_noise import mavsdk_level
from rtdpd.service.startup import startup_fields
from rtdpd.service.status_follow import frame, rows
from rtdpd.service.status_text import format_status
from rtdpd.service.status_view import (
    goal_ned_m,
    headline,
    legs_lambda_text,
    mission_eta_s,
    phase,
    plan_eta_s,
    position_ne_m,
    px4_activity,
)
from rtdpd.service.vehicle_events import GroundWatch

# --------------------------------------------------------------------------- the phase


@pytest.mark.parametrize(
    ("mode", "armed", "in_air", "ours", "expected"),
    [
        ("LAND", True, True, True, "landing (PX4)"),  # the mission's own --land, PX4 still descending
        ("LAND", True, True, False, "PX4 landing (failsafe or pilot)"),
        ("OFFBOARD", True, True, True, "landing (PX4)"),  # Land acknowledged, the heartbeat not yet sent
        ("OFFBOARD", True, True, False, "PX4 flying in OFFBOARD"),
        ("RETURN_TO_LAUNCH", True, True, True, "PX4 RTL (failsafe or pilot)"),  # taken from our landing
        ("RETURN_TO_LAUNCH", True, True, False, "PX4 RTL (failsafe or pilot)"),
        ("POSCTL", True, True, False, "PX4 flying in Position"),
        ("TAKEOFF (stale)", True, True, False, "PX4 taking off"),
        ("HOLD", True, True, False, None),  # holding: idle is the truth
        ("LAND", True, False, True, None),  # down
        ("LAND", False, True, True, None),  # disarmed
        ("UNKNOWN", True, True, False, None),
        (None, None, None, False, None),  # nothing heard yet
    ],
)
def test_px4_activity_names_what_px4_does(mode: Any, armed: Any, in_air: Any, ours: bool, expected: str | None) -> None:
    assert px4_activity(mode, armed, in_air, landing_ours=ours) == expected


def test_phase_is_idle_only_when_px4_is_down_or_holding_and_names_the_place() -> None:
    assert phase("idle", None, "landing (PX4)") == "landing (PX4)"
    assert phase("aborted", None, "PX4 RTL (failsafe or pilot)") == "PX4 RTL (failsafe or pilot)"
    assert phase("idle", None, None) == "idle"
    assert phase("hover at B", "return", None) == "hover at A"
    assert phase("hover at B", "outbound", None) == "hover at B"
    assert phase("transport", "return", None) == "transport (return leg to A)"
    assert phase("final horizon", "outbound", None) == "final horizon"
    # A flying mission's state is the daemon's, whatever PX4's mode says (the mode watch judges that).
    assert phase("transport", "outbound", "PX4 flying in Position") == "transport"


def test_headline_puts_px4_first_and_keeps_the_daemons_state() -> None:
    status = {"state": "idle", "reason": "mission complete", "phase": "landing (PX4)"}
    assert headline(status) == "landing (PX4) — daemon idle: mission complete"
    assert headline({"state": "hover at B", "reason": "within 0.26 m of A", "phase": "hover at A"}) == (
        "hover at A: within 0.26 m of A"
    )
    assert headline({"state": "idle", "reason": "ready", "phase": "idle"}) == "idle: ready"
    assert headline({"state": "connecting", "reason": "starting"}) == "connecting: starting"  # an older daemon
    assert headline({}) == "—: —"


# --------------------------------------------------------------------------- ETA from the plan


def test_plan_eta_counts_the_planned_intervals_ahead_and_the_rest_at_cruise() -> None:
    # Three 10 m intervals of 4, 2 and 1 s from 0 m, the goal 100 m away: 70 m beyond at 10 m/s.
    policy, lengths, times = [0.0, 5.0, 10.0, 10.0], [10.0, 10.0, 10.0], [4.0, 2.0, 1.0]
    assert plan_eta_s(policy, lengths, times, 0.0, 0.0, 100.0) == pytest.approx(7.0 + 7.0)
    assert plan_eta_s(policy, lengths, times, 0.0, 15.0, 100.0) == pytest.approx(1.0 + 1.0 + 7.0)  # half of the 2nd
    assert plan_eta_s(policy, lengths, times, 0.0, 30.0, 30.0) == 0.0  # at the goal
    assert plan_eta_s(policy, lengths, times, 20.0, 20.0, 50.0) == pytest.approx(7.0)  # a final plan: no rest
    assert plan_eta_s([], [], [], 0.0, 0.0, 100.0) is None
    assert plan_eta_s([0.0, 0.0], [10.0], [math.inf], 0.0, 0.0, 100.0) is None
    assert plan_eta_s([0.0, 0.05], [10.0], [4.0], 0.0, 0.0, 100.0) is None  # no cruise speed to finish on
    # Beyond the horizon at the planner's steady cruise (faster than a first horizon from rest
    # reaches), plus the stop: 70 m at 14 m/s and 14 / (2 × 3.5) s of braking.
    assert plan_eta_s(policy, lengths, times, 0.0, 0.0, 100.0, 14.0, 3.5) == pytest.approx(7.0 + 5.0 + 2.0)


def test_the_planners_cruise_is_the_least_cost_per_metre() -> None:
    cfg = Config()
    planner, env = Planner.from_config(cfg), environment_from_config(cfg)
    fastest, frugal, between = (planner.cruise_speed(env, lam) for lam in (0.0, 1.0, 0.7))
    assert fastest == pytest.approx(float(planner.grid.speeds[-1]))  # time alone: as fast as the grid goes
    t = planner.tables(env)
    per_m_energy = t.cruise_power_w[1:] / t.speeds[1:]
    assert frugal == pytest.approx(float(t.speeds[1:][per_m_energy.argmin()]))  # energy alone: least J/m
    assert frugal < between <= fastest


TAU_S = 1.5  # the velocity loop's lag of a loaded multi-rotor, roughly


def _fly(goal_m: float) -> tuple[list[tuple[float, float | None, float]], float]:
    """A mission on the default airframe flown on its own set-points through a first-order lag
    (no PX4, no clock): (t, plan ETA, speed) at each sample, and the time it arrived."""
    cfg = Config()
    planner = Planner.from_config(cfg)
    m = TransportMission(planner, environment_from_config(cfg), MissionSettings.from_config(cfg, "paper"), 0.7,
                         (goal_m, 0.0))  # fmt: skip
    dt, t, north, v = 0.05, 0.0, 0.0, 0.0
    seen: list[tuple[float, float | None, float]] = []
    while t < 300.0:
        result = m.step(Sample(t, (north, 0.0, -10.0), (v, 0.0, 0.0)))
        seen.append((t, mission_eta_s(m), v))
        if m.phase is Phase.ARRIVED or m.remaining_m < cfg.mission.arrival_tolerance_m:
            return seen, t
        v += (result.setpoint.velocity_ned_mps[0] - v) * dt / TAU_S  # PX4's velocity loop, to first order
        north += v * dt
        t += dt
    raise AssertionError("the kinematic flight did not arrive")


def test_eta_at_the_start_of_a_transport_is_the_plans_not_the_speeds() -> None:
    seen, arrived_s = _fly(200.0)
    assert seen[0][2] == 0.0 and seen[0][1] is not None  # at rest: a speed-based ETA has nothing to divide by
    flown, said_before = 0.0, 0.0
    for t, eta, v in seen:
        left = arrived_s - t
        if left > 3.0:  # the last seconds are the approach's creep onto B
            assert eta is not None and abs(eta - left) <= 0.1 * left + 1.0, (t, eta, left)
        if t == pytest.approx(1.0):  # what status said before: the distance over the current speed
            said_before = (200.0 - flown) / v
            assert said_before > 3.0 * left
        flown += v * 0.05
    assert said_before > 0


# --------------------------------------------------------------------------- λ per leg, frames, the log


def test_lambda_per_leg_and_both_frames() -> None:
    legs = [{"leg": "outbound", "lambda": 0.7}, {"leg": "return", "lambda": 0.3}]
    assert legs_lambda_text(legs) == "λ 0.7 outbound, 0.3 return"
    assert legs_lambda_text(legs[:1]) is None  # one leg, one λ: the plain λ
    assert legs_lambda_text([{"leg": "outbound", "lambda": None}, legs[1]]) is None
    changed = [{"leg": "outbound", "lambda": 0.4, "lambdas": [0.7, 0.4]}]  # `rtdpd mission lambda 0.4` in flight
    assert legs_lambda_text(changed) == "λ 0.7→0.4 outbound"
    assert legs_lambda_text([*changed, {"leg": "return", "lambda": 0.5, "lambdas": [0.5]}]) == (
        "λ 0.7→0.4 outbound, 0.5 return"
    )
    assert legs_lambda_text([{"leg": "outbound", "lambdas": [0.7, float("nan")]}]) is None
    assert position_ne_m((105.0, -3.0, -10.0), (5.0, 2.0, -10.0)) == [100.0, -5.0]
    assert goal_ned_m((-200.0, 0.0), (5.0, 2.0, -10.0)) == [-195.0, 2.0]
    assert position_ne_m((1.0, 2.0, 3.0), None) is None and goal_ned_m((1.0, 2.0), None) is None


FLYING_BACK: dict[str, Any] = {
    "state": "hover at B", "reason": "within 0.26 m of A", "phase": "hover at A", "link_url": "udpin://0.0.0.0:14540",
    "autopilot_found": True, "connected": True, "flight_mode": "OFFBOARD", "armed": True, "in_air": True,
    "battery_pct": 71.0, "battery_v": 15.4, "lambda": 0.3, "leg": "return", "remaining_m": 0.26, "speed_mps": 0.1,
    "eta_s": 0.0, "goal_ne_m": [0.0, 0.0], "energy_j": 41000.0, "energy_source": "px4",
    "legs": [{"leg": "outbound", "lambda": 0.7}, {"leg": "return", "lambda": 0.3}],
    "log_path": "/var/lib/rtdpd/flights/20261220T004400Z.csv",
    "vehicle": {"firmware": "v1.15.4", "autopilot": "PX4", "vehicle": "MULTICOPTER", "error": None},
}  # fmt: skip


def test_status_text_names_the_return_legs_place_its_lambdas_and_the_log() -> None:
    lines = format_status(FLYING_BACK).splitlines()
    assert lines[0] == "hover at A: within 0.26 m of A"
    assert lines[2].startswith("return leg   λ 0.7 outbound, 0.3 return   to A 0.3 m (goal 0 N 0 E)   ")
    assert "flight log: /var/lib/rtdpd/flights/20261220T004400Z.csv" in lines
    assert "vehicle: PX4 v1.15.4, multicopter" in lines
    last = {"outcome": "arrived", "time_s": 61.0, "energy_j": 50e3, "energy_source": "px4", "lambda": 0.7,
            "remaining_m": 0.2, "legs": FLYING_BACK["legs"]}  # fmt: skip
    idle = {**FLYING_BACK, "state": "idle", "reason": "mission complete", "phase": "landing (PX4)", "last_flight": last}
    for key in ("lambda", "leg", "legs"):
        del idle[key]
    text = format_status(idle).splitlines()
    assert text[0] == "landing (PX4) — daemon idle: mission complete"
    assert text[2] == "last flight: arrived   61.0 s   50.0 kJ px4   λ 0.7 outbound, 0.3 return   0.20 m from A"


# --------------------------------------------------------------------------- the journal


def test_ground_watch_logs_landed_and_disarmed_once_each_and_never_before_px4_spoke() -> None:
    w = GroundWatch()
    assert w.observe(heard=False, in_air=False, armed=False, flight_mode="UNKNOWN", state="connecting") == []
    assert w.observe(heard=True, in_air=True, armed=True, flight_mode="HOLD", state="idle") == []  # the first word
    same = w.observe(heard=True, in_air=True, armed=True, flight_mode="HOLD", state="idle")
    assert same == []
    landed = w.observe(heard=True, in_air=False, armed=True, flight_mode="LAND", state="idle", log_path="/f/a.csv")
    assert landed == [("vehicle.landed", {"flight_mode": "LAND", "state": "idle", "log_path": "/f/a.csv"})]
    disarmed = w.observe(heard=True, in_air=False, armed=False, flight_mode="LAND", state="idle", log_path="/f/a.csv")
    assert [e for e, _ in disarmed] == ["vehicle.disarmed"] and disarmed[0][1]["log_path"] == "/f/a.csv"
    assert w.observe(heard=True, in_air=False, armed=False, flight_mode="LAND", state="idle") == []
    up = w.observe(heard=True, in_air=True, armed=True, flight_mode="TAKEOFF", state="takeoff")
    assert [e for e, _ in up] == ["vehicle.airborne", "vehicle.armed"] and "log_path" not in up[0][1]


def test_ground_station_hears_the_return_leg_and_the_arrival_at_a() -> None:
    start_back = {"old": "hover at B", "new": "transport", "reason": "return leg to A: λ 0.5, without the payload"}
    assert mission_text("mission.state", start_back) == "rtdpd: return leg to A: lambda 0.5, no payload"
    after_release = {**start_back, "old": "releasing payload"}
    assert mission_text("mission.state", after_release) == mission_text("mission.state", start_back)
    at_a = {"old": "transport", "new": "hover at B", "reason": "within 0.26 m of A"}
    assert mission_text("mission.state", at_a) == "rtdpd: arrived at A (within 0.26 m of A)"
    at_b = {"old": "final horizon", "new": "hover at B", "reason": "within 0.31 m of B"}
    assert mission_text("mission.state", at_b) == "rtdpd: arrived at B (within 0.31 m of B)"
    moved = {"old": "hover at B", "new": "transport", "reason": "goal changed at A"}
    assert mission_text("mission.state", moved) == "rtdpd: transport: goal changed at A"
    assert mission_text("mission.lambda", {"lambda": 0.3}) == "rtdpd: lambda 0.3"


def test_mavsdk_teardown_noise_is_debug_and_real_errors_stay_errors() -> None:
    assert mavsdk_level("error", "recvfrom error: Bad file descriptor") == "debug"
    assert mavsdk_level("error", "Connection failed: bind error: Address in use") == "error"
    assert mavsdk_level("warning", "heartbeats timed out") == "warning"


def test_startup_line_names_version_config_airframe_and_link(tmp_path: Path) -> None:
    import rtdpd

    cfg = Config()
    fields = startup_fields(cfg, tmp_path / "rtdpd.yaml", "sih_quadx")
    assert fields["version"] == rtdpd.__version__ and fields["config"] == str((tmp_path / "rtdpd.yaml").resolve())
    assert fields["airframe"] == f"{cfg.airframe.name} (--airframe sih_quadx)" and fields["link"] == cfg.link.url
    assert startup_fields(cfg, None, None)["config"] == "embedded defaults"


# --------------------------------------------------------------------------- PX4's values, the vehicle


def _float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


@pytest.mark.parametrize("typed", [1.8, 0.2, 12.0, 1e-5, 0.15, 3.1415927, 45.0, 0.7, 1e30, -2.5])
def test_px4_float_is_the_value_as_set(typed: float) -> None:
    wire = _float32(typed)  # what MAVSDK hands back: 1.8 -> 1.7999999523162842
    assert px4_float(wire) == typed and _float32(px4_float(wire)) == wire


def test_px4_float_keeps_what_it_cannot_shorten() -> None:
    assert math.isnan(px4_float(math.nan)) and px4_float(math.inf) == math.inf
    assert px4_float(1e300) == 1e300  # not a float32 at all


class _FakeLink:
    """``call`` runs the function at once; the version is refused ``fails`` times first."""

    def __init__(self, fails: int) -> None:
        self.fails = fails
        self.heartbeats = 0  # MAVSDK says GENERIC until it has processed the autopilot's HEARTBEAT
        self.system = SimpleNamespace(autopilot_type=lambda: self._type("PX4"),
                                      vehicle_type=lambda: self._type("MULTICOPTER"))  # fmt: skip

    def _type(self, name: str) -> Any:
        self.heartbeats += 1
        return SimpleNamespace(name=name if self.heartbeats > 2 else "GENERIC")

    async def call(self, fn: Any, *args: Any, what: str, timeout_s: float | None = None) -> Any:
        return fn(*args)

    def get_version(self) -> Any:
        if self.fails > 0:
            self.fails -= 1
            raise RuntimeError("INFORMATION_NOT_RECEIVED_YET")
        return SimpleNamespace(flight_sw_major=1, flight_sw_minor=15, flight_sw_patch=4, flight_sw_git_hash="0" * 40)


async def test_vehicle_info_retries_until_px4_answers_and_gives_up_with_the_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr("rtdpd.io.vehicle_info.RETRY_S", 0.0)
    link = _FakeLink(fails=2)
    reader = VehicleInfoReader(link)
    reader.plugin = link  # MAVSDK's info plugin, faked
    info = await reader.read(timeout_s=5.0)
    assert (info.firmware, info.autopilot, info.vehicle, info.error) == ("v1.15.4", "PX4", "MULTICOPTER", None)
    never = VehicleInfoReader(_FakeLink(fails=10**9))
    never.plugin = never.link
    monkeypatch.setattr("rtdpd.io.vehicle_info.RETRY_S", 0.01)
    late = await asyncio.wait_for(never.read(timeout_s=0.05), 5.0)
    assert late.firmware is None and late.error == "INFORMATION_NOT_RECEIVED_YET" and late.autopilot == "PX4"


def test_firmware_text_shows_the_git_hash_when_px4_sends_one() -> None:
    v = SimpleNamespace(flight_sw_major=1, flight_sw_minor=16, flight_sw_patch=0, flight_sw_git_hash="3f2a9bc01d")
    assert firmware_text(v) == "v1.16.0 (3f2a9bc0)"


# --------------------------------------------------------------------------- --follow


def test_follow_redraws_in_place_over_the_rows_it_drew() -> None:
    first, drawn = frame("a\nbb", 0, 80)
    assert first == "\x1b[Ja\nbb\n" and drawn == 2
    second, drawn = frame("x" * 100 + "\ny", drawn, 80)
    assert second.startswith("\x1b[2F\x1b[J") and drawn == 3  # the 100 columns wrap onto two rows
    assert rows("", 80) == 1 and rows("abc", 0) == 3


@pytest.fixture
async def unstarted_socket(tmp_path: Path) -> Any:
    """A real control socket around a daemon that never connects (it stays CONNECTING)."""
    from rtdpd.config import replace_in
    from rtdpd.service.control import ControlServer
    from rtdpd.service.daemon import Daemon

    cfg = replace_in(Config(), "service", socket_path=str(tmp_path / "c.sock"))
    server = ControlServer(Daemon(cfg), cfg.service.socket_path)
    await server.start()
    yield cfg.service.socket_path
    await server.close()


@pytest.mark.parametrize("tty", [True, False])
async def test_status_follow_redraws_on_a_terminal_and_prints_blocks_when_piped(
    tty: bool, unstarted_socket: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import sys
    import time

    from rtdpd.cli import main

    sleeps: list[float] = []

    def sleep(s: float) -> None:  # the third update is the last: Ctrl-C, as a user ends it
        sleeps.append(s)
        if len(sleeps) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(time, "sleep", sleep)
    monkeypatch.setattr(sys.stdout, "isatty", lambda: tty)
    monkeypatch.setenv("COLUMNS", "500")  # no line wraps: one row per line
    assert await asyncio.to_thread(main, ["status", "--follow", "--socket", unstarted_socket]) == 130
    out = capsys.readouterr().out
    if tty:
        assert out.count("\x1b[J") == 3 and out.count("\x1b[") == 5  # every update clears; the 2nd and 3rd go back
        first = out.removeprefix("\x1b[J").split("\x1b[")[0]
        assert first.startswith("connecting: ") and out.count(f"\x1b[{first.count(chr(10))}F\x1b[J") == 2
    else:
        assert "\x1b" not in out and out.count("connecting: ") == 3 and out.count("\n\n") == 3


def test_mission_view_gives_both_frames_and_falls_back_to_the_speed_without_a_plan() -> None:
    from rtdpd.service.status_view import mission_view

    m = SimpleNamespace(plan=None, distance_m=50.0, plan_origin_m=None, remaining_m=2.0, start_ned=(5.0, 2.0, -10.0),
                        goal_rel=(50.0, 0.0))  # fmt: skip
    view = mission_view(m, leg_lambdas=[("outbound", [0.7, 0.4])], position_ned=(53.0, 2.0, -10.0), speed_mps=0.5)
    assert view == {"eta_s": 4.0, "legs": [{"leg": "outbound", "lambda": 0.4, "lambdas": [0.7, 0.4]}],
                    "goal_ned_m": [55.0, 2.0], "position_ne_m": [48.0, 0.0]}  # fmt: skip
    assert mission_view(m, leg_lambdas=[], position_ned=None, speed_mps=0.1)["eta_s"] is None  # hovering: unknown
