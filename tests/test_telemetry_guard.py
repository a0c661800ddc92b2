"""The telemetry guard: frozen feeds, jumps and NaN never steer the vehicle."""

from __future__ import annotations

import math

from rtdpd.mission import GuardSettings, Sample, TelemetryGuard


def _flight(guard: TelemetryGuard, t0: float, t1: float, v: float = 8.0, dt: float = 1 / 30, north0: float = 0.0):
    """Feed a straight flight north at ``v``; yield (sample, rejection)."""
    n = round((t1 - t0) / dt)
    for k in range(n):
        t = t0 + k * dt
        s = Sample(t, (north0 + v * (t - t0), 0.0, -10.0), (v, 0.0, 0.0))
        yield s, guard.check(s)


def test_good_flight_passes_and_no_fault() -> None:
    g = TelemetryGuard()
    assert all(rej is None for _, rej in _flight(g, 0.0, 5.0))
    assert g.fault(5.0) is None and g.rejected == 0


def test_a_frozen_position_is_rejected_within_the_frozen_distance() -> None:
    g = TelemetryGuard(GuardSettings(frozen_after_m=0.5))
    for _ in _flight(g, 0.0, 1.0):
        pass
    frozen_at = g.last_good.position_ned_m  # type: ignore[union-attr]
    first_rejected = None
    for k in range(1, 60):
        t = 1.0 + k / 30
        rej = g.check(Sample(t, frozen_at, (8.0, 0.0, 0.0)))
        if rej is not None and first_rejected is None:
            first_rejected = t
            assert rej.field == "position" and "frozen" in rej.reason
    assert first_rejected is not None and 8.0 * (first_rejected - 1.0) <= 0.5 + 8.0 / 30 + 1e-9
    fault = g.fault(first_rejected + g.settings.stale_after_s + 0.1)
    assert fault is not None and "frozen" in fault


def test_a_jump_is_never_adopted_however_long_it_lasts() -> None:
    g = TelemetryGuard()
    for _ in _flight(g, 0.0, 1.0):
        pass
    accepted_false = 0
    for k in range(1, 30 * 60):  # a minute of positions 50 m off, the velocity still true
        t = 1.0 + k / 30
        true_north = 8.0 * t
        rej = g.check(Sample(t, (true_north + 50.0, 0.0, -10.0), (8.0, 0.0, 0.0)))
        accepted_false += rej is None
    assert accepted_false == 0
    # The true position comes back: it agrees with dead reckoning and is taken again.
    t = 61.0
    assert g.check(Sample(t, (8.0 * t, 0.0, -10.0), (8.0, 0.0, 0.0))) is None


def test_nan_and_time_going_back_are_named() -> None:
    g = TelemetryGuard()
    assert g.check(Sample(0.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0))) is None
    rej = g.check(Sample(0.1, (math.nan, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert rej is not None and rej.field == "north"
    rej = g.check(Sample(0.05, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert rej is None or rej.field == "time"
    rej = g.check(Sample(0.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert rej is not None and rej.field == "time"


def test_fault_says_stale_when_samples_stop() -> None:
    g = TelemetryGuard(GuardSettings(stale_after_s=0.5))
    assert g.fault(0.0) == "no position telemetry"
    g.check(Sample(1.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert g.fault(1.4) is None
    fault = g.fault(1.7)
    assert fault is not None and "no position telemetry for 0.7 s" in fault


def test_slow_telemetry_under_packet_loss_is_still_accepted() -> None:
    """Half the samples lost (gaps of 2-6 periods) on an accelerating flight: nothing rejected."""
    import random

    rng = random.Random(3)
    g = TelemetryGuard()
    t, v, north, rejected = 0.0, 0.0, 0.0, 0
    while t < 30.0:
        dt = rng.choice((1, 1, 2, 3, 6)) / 30
        a = 3.0 if t < 3.0 else (-3.0 if 20.0 < t < 23.0 else 0.0)
        north += v * dt + 0.5 * a * dt * dt
        v += a * dt
        t += dt
        rejected += g.check(Sample(t, (north, 0.0, -10.0), (v, 0.0, 0.0))) is not None
    assert rejected == 0
