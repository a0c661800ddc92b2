"""Arrival figures of one mission from the test vehicle's own recorded track (simulated time)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rtdpd.errors import InvalidArgument
from rtdpd.mission.arrival import arrival


def transport_figures(track: Sequence[tuple[Any, ...]] | None, goal_ne_m: tuple[float, float]) -> dict[str, float]:
    """``overshoot_m``, ``settle_s`` and ``transport_s`` (OFFBOARD start → settled at B) of the
    OFFBOARD part of a track (:attr:`TestVehicle.track`); B is ``goal_ne_m`` from where OFFBOARD began."""
    offboard = [row for row in track or () if row[7] == "OFFBOARD"]
    if not offboard:
        raise InvalidArgument("the track has no OFFBOARD part (was record_track on, and did the mission fly?)")
    t0, n0, e0 = offboard[0][0], offboard[0][1], offboard[0][2]
    a = arrival(
        [r[0] for r in offboard],
        [(r[1], r[2]) for r in offboard],
        [(r[4], r[5]) for r in offboard],
        (n0, e0),
        (n0 + goal_ne_m[0], e0 + goal_ne_m[1]),
    )
    return {"overshoot_m": a.overshoot_m, "settle_s": a.settle_s, "transport_s": a.settled_s - t0}
