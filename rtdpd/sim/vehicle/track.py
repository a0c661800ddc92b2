"""Arrival figures of one mission from the test vehicle's own recorded track (simulated time)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rtdpd.errors import InvalidArgument
from rtdpd.mission.arrival import arrival

#: How long after the mission hands back (OFFBOARD ends at the arrival) the track still counts (s):
#: the vehicle is judged where it settles, and any drift after the handback counts as overshoot.
AFTER_HANDBACK_S = 5.0


def transport_figures(track: Sequence[tuple[Any, ...]] | None, goal_ne_m: tuple[float, float]) -> dict[str, float]:
    """``overshoot_m``, ``settle_s`` and ``transport_s`` (OFFBOARD start → settled at B) of one
    mission in a track (:attr:`TestVehicle.track`): its OFFBOARD part and the
    :data:`AFTER_HANDBACK_S` after it; B is ``goal_ne_m`` from where OFFBOARD began."""
    rows = list(track or ())
    idx = [i for i, row in enumerate(rows) if row[7] == "OFFBOARD"]
    if not idx:
        raise InvalidArgument("the track has no OFFBOARD part (was record_track on, and did the mission fly?)")
    end_t = rows[idx[-1]][0] + AFTER_HANDBACK_S
    offboard = [row for row in rows[idx[0] :] if row[0] <= end_t]
    t0, n0, e0 = offboard[0][0], offboard[0][1], offboard[0][2]
    a = arrival(
        [r[0] for r in offboard],
        [(r[1], r[2]) for r in offboard],
        [(r[4], r[5]) for r in offboard],
        (n0, e0),
        (n0 + goal_ne_m[0], e0 + goal_ne_m[1]),
    )
    return {"overshoot_m": a.overshoot_m, "settle_s": a.settle_s, "transport_s": a.settled_s - t0}
