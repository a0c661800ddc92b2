"""Telemetry consistency over windows and on the autopilot's clock (simulated time, synthetic streams).

Each fault stream is a true straight flight (north at 8 m/s, 10 m up) whose *reported* position
carries the fault while the reported velocity stays the vehicle's own: the companion's position
loop steers the reported position onto the track, so the vehicle ends where the fault's offset
says. The figures asserted (time to detection, offset when flagged) have margins.
"""

from __future__ import annotations

import csv
import math
import random
from collections.abc import Callable, Iterator
from pathlib import Path

from rtdpd.mission import GuardSettings, Sample, TelemetryGuard
from rtdpd.mission.consistency import (
    ESTIMATOR_GPS_GLITCH,
    ESTIMATOR_POS_HORIZ_REL,
    ESTIMATOR_VELOCITY_HORIZ,
    ConsistencyMonitor,
)

TRACE = Path(__file__).parent / "data" / "px4_v1.15.4_sih_velocity_steps.csv"
RATE_HZ = 30.0
Offset = Callable[[float], tuple[float, float, float]]


def _stream(offset: Offset, t_end: float = 60.0, v: float = 8.0, fault_from: float = 5.0,
            reset_at: dict[float, int] | None = None) -> Iterator[tuple[float, Sample]]:  # fmt: skip
    """(fault time, sample) of a flight north at ``v`` whose reported position has ``offset(t - fault_from)``."""
    n = round(t_end * RATE_HZ)
    counter = 0
    for k in range(n):
        t = k / RATE_HZ
        f = t - fault_from
        off = offset(f) if f >= 0 else (0.0, 0.0, 0.0)
        if reset_at:
            for at, c in reset_at.items():
                if f >= at:
                    counter = c
        pos = (v * t + off[0], off[1], -10.0 + off[2])
        yield f, Sample(100.0 + t, pos, (v, 0.0, 0.0), autopilot_t_s=t, reset_counter=counter)


def _first_fault(offset: Offset, **kw: object) -> tuple[float, tuple[float, float, float], str]:
    """(time after the fault began, offset then, the fault) when the guard first calls a fault."""
    g = TelemetryGuard()
    for f, s in _stream(offset, **kw):  # type: ignore[arg-type]
        g.check(s)
        fault = g.fault(s.t_s)
        if fault is not None:
            return f, offset(f), fault
    raise AssertionError(f"never flagged; worst window residual {g.consistency.worst_m:.2f} m")


def test_a_sideways_walk_whose_velocity_disagrees_is_flagged() -> None:
    f, off, fault = _first_fault(lambda f: (0.0, 0.5 * f, 0.0))
    assert "inconsistent" in fault and "moved" in fault
    assert 12.0 <= f <= 15.5  # PX4 SIH's own EKF2 disagrees by 4.9 m over 10 s: the bound lies above that
    assert abs(off[1]) <= 7.8  # the flight ended 11.3 m off the track, flagged only at B


def test_a_staircase_of_sub_tolerance_steps_is_flagged() -> None:
    f, off, fault = _first_fault(lambda f: (1.5 * (math.floor(f) + 1), 0.0, 0.0))
    assert "inconsistent" in fault
    assert f <= 1.5 and off[0] <= 3.0  # at the second 1.5 m step (the ended 13.2 m short of B)


def test_altitude_drifting_down_or_up_is_flagged_within_seconds() -> None:
    down = _first_fault(lambda f: (0.0, 0.0, 0.5 * f))  # reported height falls 0.5 m/s
    up = _first_fault(lambda f: (0.0, 0.0, -0.4 * f))  # ... rises 0.4 m/s
    assert "height fell" in down[2] and down[0] <= 3.5 and abs(down[1][2]) <= 1.7
    assert "height rose" in up[2] and up[0] <= 5.0 and abs(up[1][2]) <= 2.0  # PX4's 0.15 m/s cruise bias passes


def test_an_announced_estimator_reset_is_not_a_fault() -> None:
    for step in (1.5, 5.0):
        g = TelemetryGuard()
        flagged = None
        # The reset's counter arrives with the sample after the step (ODOMETRY comes after LOCAL_POSITION_NED).
        for _f, s in _stream(lambda f, step=step: (step, 3.0 * step, 0.0), reset_at={1 / RATE_HZ: 1}, t_end=40.0):
            g.check(s)
            flagged = flagged or g.fault(s.t_s)
        assert flagged is None and g.consistency.resets == 1, (step, flagged)
        # The same step unannounced is a fault.
        with_fault = _first_fault(lambda f, step=step: (step, 3.0 * step, 0.0), t_end=40.0)
        assert with_fault[0] <= 1.5


def test_queued_samples_delivered_late_in_a_burst_are_no_jump() -> None:
    """6 CPU-bound processes: the companion stalls 0.6 s, then gets the queued samples at once.
    Stamped on arrival they read as a jump (the issue's false 'position jumped 2.9 m'); on PX4's
    clock they keep their spacing and nothing is rejected."""

    def feed(autopilot: bool) -> list[str]:
        g = TelemetryGuard()
        rejections, queued = [], []
        for k in range(round(20 * RATE_HZ)):
            t = k / RATE_HZ
            north = 6.0 * t - 6.0 * (math.cos(0.5 * t) - 1.0)  # 6-12 m/s, accelerating and braking
            queued.append((t, north, 6.0 + 3.0 * math.sin(0.5 * t)))
            if k % 90 in range(60, 78):
                continue  # every 3 s the companion is stalled for 0.6 s: samples queue up ...
            for i, (tj, nj, vj) in enumerate(queued):  # ... and arrive all at once, 0.5 ms apart
                s = Sample(t + 0.005 + 0.0005 * i, (nj, 0.0, -10.0), (vj, 0.0, 0.0),
                           autopilot_t_s=tj if autopilot else None)  # fmt: skip
                if (rej := g.check(s)) is not None:
                    rejections.append(str(rej))
            queued = []
        return rejections

    assert feed(autopilot=True) == []
    stamped_on_arrival = feed(autopilot=False)
    assert any("jumped" in r for r in stamped_on_arrival)


def test_staleness_is_judged_by_when_the_sample_was_valid() -> None:
    g = TelemetryGuard(GuardSettings(stale_after_s=1.0))
    for k in range(30):
        t = k / RATE_HZ
        assert g.check(Sample(50.0 + t + 0.01, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), autopilot_t_s=t)) is None
    # A sample 1.5 s old on arrival (queued behind a stalled link) is not news ...
    late = Sample(52.5, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), autopilot_t_s=1.0)
    rej = g.check(late)
    assert rej is not None and rej.field == "time" and "old" in rej.reason
    # ... and "no news" counts from when the last good one was valid, on this computer's clock.
    assert g.last_good_valid_s is not None and abs(g.last_good_valid_s - (50.0 + 29 / RATE_HZ + 0.01)) < 1e-9
    assert g.fault(50.0 + 29 / RATE_HZ + 1.1) is not None


def _trace_samples(keep: Callable[[int], bool] = lambda k: True) -> list[Sample]:
    rows = list(csv.DictReader(TRACE.open()))
    return [
        Sample(float(r["t_s"]), (float(r["north_m"]), float(r["east_m"]), float(r["down_m"])),
               (float(r["vn"]), float(r["ve"]), float(r["vd"])))
        for k, r in enumerate(rows)
        if keep(k)
    ]


def test_recorded_px4_sitl_flight_passes_with_margin() -> None:
    """Real PX4 v1.15.4 SIH (velocity steps to 8 m/s, stops, a position trapezoid), whole and at 50 % loss."""
    rng = random.Random(5)
    for samples in (_trace_samples(), _trace_samples(lambda k: rng.random() < 0.5)):
        g = TelemetryGuard()
        rejected = [str(r) for s in samples if (r := g.check(s)) is not None]
        assert rejected == [] and g.fault(samples[-1].t_s) is None
        assert g.consistency.worst_fraction <= 0.9  # at least 10 % below every window's bound


def test_takeoff_and_climb_with_packet_loss_pass() -> None:
    rng = random.Random(9)
    g = TelemetryGuard()
    t, z, vz = 0.0, 0.0, 0.0
    while t < 20.0:
        dt = rng.choice((1, 1, 2, 3, 6)) / RATE_HZ
        a = -3.0 if t < 0.5 else (3.0 if 3.5 < t < 4.0 else 0.0)  # up to 1.5 m/s, then level off at ~5 m
        z += vz * dt + 0.5 * a * dt * dt
        vz += a * dt
        t += dt
        assert g.check(Sample(t, (0.0, 0.0, z), (0.0, 0.0, vz), autopilot_t_s=t)) is None
    assert g.fault(t) is None


def test_px4_estimator_flags_and_a_second_height_source() -> None:
    ok = ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_POS_HORIZ_REL
    m = ConsistencyMonitor()

    def at(t: float, flags: int) -> str | None:
        return m.check(Sample(t, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), estimator_flags=flags))

    assert at(0.0, ok) is None
    assert at(1.0, ok | ESTIMATOR_GPS_GLITCH) is None and at(2.0, ok) is None  # one flicker is no fault
    assert at(3.0, ok | ESTIMATOR_GPS_GLITCH) is None and at(4.0, ok | ESTIMATOR_GPS_GLITCH) is None
    glitch = at(5.0, ok | ESTIMATOR_GPS_GLITCH)  # reported for 2 s
    assert glitch is not None and "GPS glitch" in glitch
    m = ConsistencyMonitor()
    assert at(0.0, ok) is None and at(1.0, ESTIMATOR_VELOCITY_HORIZ) is None
    lost = at(3.0, ESTIMATOR_VELOCITY_HORIZ)
    assert lost is not None and "horizontal position" in lost
    # A bit never present is not a loss (an estimator that does not report it).
    m2 = ConsistencyMonitor()
    assert m2.check(Sample(0.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), estimator_flags=ESTIMATOR_VELOCITY_HORIZ)) is None
    # The local height leaves PX4's global altitude behind (both with a constant offset before).
    m3 = ConsistencyMonitor()
    verdict = None
    for k in range(300):
        t = k / RATE_HZ
        local_down = -10.0 - (0.8 * (t - 2.0) if t > 2.0 else 0.0)  # the local feed climbs, its velocity says no
        verdict = verdict or m3.check(Sample(t, (0.0, 0.0, local_down), (0.0, 0.0, 0.0), height_alt_m=12.0))
    assert verdict is not None and ("global altitude" in verdict or "height rose" in verdict)


def test_an_autopilot_clock_slower_than_real_time_is_no_stale_feed() -> None:
    """A lockstep SITL on a loaded computer runs at 0.8 x real time: its stamps fall behind this
    computer's clock by 12 s in a minute, which is no queue (the offset follows the clocks)."""
    g = TelemetryGuard()
    for k in range(round(60 * RATE_HZ)):
        arrival = k / RATE_HZ
        t = 0.8 * arrival
        north = 5.0 * t
        assert g.check(Sample(arrival, (north, 0.0, -10.0), (5.0, 0.0, 0.0), autopilot_t_s=t)) is None
    assert g.fault(arrival + 0.1) is None
