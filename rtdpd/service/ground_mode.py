"""PX4 left in OFFBOARD on the ground: made ready for the next mission without a ground station.

PX4 v1.15 returns, on disarming, to the last mode a user chose that does not prevent arming
(commander's UserModeIntention::onDisarm). After an offboard mission ended by Land that is
OFFBOARD: the vehicle is disarmed and landed, nothing controls it, but the mode reads OFFBOARD,
PX4 reports it not armable (no offboard signal) and a mission start would be refused. While it
is disarmed on the ground the daemon switches it to Hold (PX4 allows any mode change while
disarmed), logs why, and never does so in the air or while armed: there the mode is PX4's or
the pilot's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from rtdpd.errors import LinkError
from rtdpd.io.link import VehicleSnapshot

#: Fastest vertical speed (m/s) of a vehicle taken to be at rest on the ground.
AT_REST_MPS = 0.5
#: Seconds between two attempts (a refusal, or a heartbeat that still shows OFFBOARD).
RETRY_S = 5.0


def offboard_on_ground(snap: VehicleSnapshot) -> bool:
    """PX4 freshly reports OFFBOARD, disarmed, landed, and the vehicle is not moving vertically."""
    if not (snap.mode_trusted and snap.flight_mode == "OFFBOARD") or snap.armed or snap.in_air:
        return False
    sample = snap.sample
    if sample is None:
        return False
    vd = sample.velocity_ned_mps[2]
    return math.isfinite(vd) and abs(vd) <= AT_REST_MPS


class GroundModeReset:
    """When to switch PX4 from OFFBOARD to Hold on the ground: at most once every ``retry_s``."""

    def __init__(self, retry_s: float = RETRY_S) -> None:
        self.retry_s = retry_s
        self._last_s = -math.inf
        self.resets = 0

    def due(self, snap: VehicleSnapshot, now_s: float) -> bool:
        if not offboard_on_ground(snap) or now_s - self._last_s < self.retry_s:
            return False
        self._last_s = now_s
        return True

    async def reset(self, link: Any, log: Callable[..., None]) -> str:
        """Command Hold while the vehicle is still disarmed on the ground in OFFBOARD; say what was done."""
        if not offboard_on_ground(link.snapshot()):
            return "not needed"
        log(
            "vehicle.ready_on_ground",
            level="warning",
            message="PX4 shows OFFBOARD disarmed on the ground (its mode after a Land): switching to Hold "
            "so the next mission can start",
        )
        try:
            await link.hold("Hold on the ground", still_wanted=offboard_on_ground)
        except LinkError as exc:
            log("vehicle.ready_on_ground_failed", level="warning", error=str(exc))
            return f"failed: {exc}"
        self.resets += 1
        return "sent"
