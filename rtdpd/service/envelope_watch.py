"""The daemon's side of the flight-envelope supervisor (:mod:`rtdpd.mission.envelope`): one
supervisor per leg, fed from the set-point tick with the guard's newest trustworthy sample, the
set-point being flown and PX4's ``in_air``; and PX4's Land for the faults holding cannot
answer, sent only while PX4 is still in OFFBOARD (its own failsafe or a pilot's mode stands).
"""

from __future__ import annotations

from typing import Any

from rtdpd.config import Config
from rtdpd.mission.envelope import EnvelopeFault, EnvelopeSettings, EnvelopeSupervisor
from rtdpd.mission.types import Setpoint

#: ``Daemon._request_end`` kinds for the two actions.
END_HOLD, END_LAND = "envelope_hold", "envelope_land"


class EnvelopeWatch:
    """The supervisor of the leg being flown; a new leg (another mission object) gets a new one."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self._leg: tuple[Any, EnvelopeSupervisor] | None = None
        self._seen_in_air = False  # PX4 said "in air" during this leg: its "not in air" then means it

    def check(self, mission: Any, setpoint: Setpoint | None, in_air: bool | None) -> EnvelopeFault | None:
        """The leg's first envelope fault (once), from the guard's newest good sample."""
        if not self.cfg.envelope.enabled or mission is None:
            return None
        sample = mission.guard.last_good
        if sample is None:
            return None
        leg = self._leg
        if leg is None or leg[0] is not mission:
            env = mission.env
            settings = EnvelopeSettings.from_config(self.cfg, mission.planner.model, env.air_density_kgm3)
            leg = self._leg = (mission, EnvelopeSupervisor(settings))
            self._seen_in_air = False
        self._seen_in_air = self._seen_in_air or in_air is True
        if in_air is False and not self._seen_in_air:
            in_air = None  # never heard in the air: a link without EXTENDED_SYS_STATE, not a landing
        supervisor = leg[1]
        if supervisor.fault is not None:
            return None  # reported once; the mission is ending
        return supervisor.update(mission, sample, setpoint, in_air)


def end_kind(fault: EnvelopeFault) -> str:
    return END_LAND if fault.action == "land" else END_HOLD


