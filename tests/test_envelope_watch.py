"""The daemon's side of the envelope: one supervisor per leg fed from the tick, PX4's "not in
air" believed only once it has said "in air", and Land sent only while PX4 is in OFFBOARD."""

from __future__ import annotations

from typing import Any

from rtdpd.config import Config
from rtdpd.mission import MissionSettings, Sample, TransportMission
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.envelope_watch import END_LAND, EnvelopeWatch, end_kind


def _mission(cfg: Config) -> TransportMission:
    planner = Planner.from_config(cfg)
    return TransportMission(planner, environment_from_config(cfg), MissionSettings.from_config(cfg, "px4"), 0.5,
                            (80.0, 0.0))  # fmt: skip


def _feed(watch: EnvelopeWatch, mission: TransportMission, t0: float, seconds: float, in_air: bool | None) -> Any:
    t = t0
    while t < t0 + seconds:
        t += 0.05
        out = mission.step(Sample(t, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        fault = watch.check(mission, out.setpoint, in_air)
        if fault is not None:
            return fault
    return None


def test_not_in_air_counts_only_after_in_air_and_each_leg_starts_afresh() -> None:
    cfg = Config()
    watch = EnvelopeWatch(cfg)
    outbound = _mission(cfg)
    assert _feed(watch, outbound, 0.0, 2.0, False) is None  # never heard "in air": no EXTENDED_SYS_STATE
    assert _feed(watch, outbound, 2.0, 1.0, True) is None
    fault = _feed(watch, outbound, 3.0, 1.0, False)
    assert fault is not None and fault.kind == "ground" and end_kind(fault) == END_LAND
    assert _feed(watch, outbound, 4.0, 1.0, False) is None  # reported once
    back = _mission(cfg)  # the return leg: a new supervisor, nothing carried over
    assert _feed(watch, back, 5.0, 1.0, False) is None


def test_disabled_watches_nothing() -> None:
    cfg = Config()
    from rtdpd.config import replace_in

    off = replace_in(cfg, "envelope", enabled=False)
    watch = EnvelopeWatch(off)
    m = _mission(off)
    assert _feed(watch, m, 0.0, 1.0, True) is None and _feed(watch, m, 1.0, 2.0, False) is None


