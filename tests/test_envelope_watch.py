"""The daemon's side of the envelope: one supervisor per leg fed from the tick, PX4's "not in
air" believed only once it has said "in air", and Land sent only while PX4 is in OFFBOARD."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from rtdpd.config import Config
from rtdpd.io.link import VehicleSnapshot
from rtdpd.mission import MissionSettings, Sample, TransportMission
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.envelope_watch import END_HOLD, END_LAND, EnvelopeWatch, end_kind, land_if_offboard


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


class _Link:
    def __init__(self, mode: str, mode_t_s: float) -> None:
        self.snap = replace(VehicleSnapshot(100.0, 1.5), sample=Sample(99.9, (0, 0, 0), (0, 0, 0)),
                            flight_mode=mode, mode_t_s=mode_t_s, regained_t_s=0.0)  # fmt: skip
        self.commands: list[str] = []

    def snapshot(self) -> VehicleSnapshot:
        return self.snap

    async def land(self) -> None:
        self.commands.append("land")


async def test_land_only_from_offboard() -> None:
    logged: list[tuple[str, dict[str, Any]]] = []

    def log(event: str, **kw: Any) -> None:
        logged.append((event, kw))

    link = _Link("OFFBOARD", 99.0)
    assert await land_if_offboard(link, log, "envelope: test", switched_s=50.0) is True
    assert link.commands == ["land"]
    pilot = _Link("POSCTL", 99.0)  # a pilot's (or a failsafe's) mode since our switch: theirs stands
    assert await land_if_offboard(pilot, log, "envelope: test", switched_s=50.0) is False
    assert pilot.commands == [] and logged[-1][0] == "vehicle.left_alone"
    early = _Link("HOLD", 40.0)  # heard before PX4 acknowledged OFFBOARD: the mode it has left
    assert await land_if_offboard(early, log, "envelope: test", switched_s=50.0) is True
    assert END_HOLD != END_LAND and math.isfinite(link.snap.telemetry_age_s)
