"""Arrival figures of one mission from the test vehicle's own recorded track (simulated time)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rtdpd.errors import InvalidArgument
from rtdpd.mission.arrival import arrival

#: How long after the mission hands back (OFFBOARD ends at the arrival) the track still counts (s):
#: the vehicle is judged where it settles, and any drift after the handback counts as overshoot.
AFTER_HANDBACK_S = 5.0
#: The stop: the last metres before B (and anything past it), where the sideways excursion is measured.
STOP_M = 10.0


def transport_figures(track: Sequence[tuple[Any, ...]] | None, goal_ne_m: tuple[float, float]) -> dict[str, float]:
    """``overshoot_m``, ``settle_s`` and ``transport_s`` (OFFBOARD start → settled at B) of one
    mission in a track (:attr:`TestVehicle.track`): its OFFBOARD part and the
    :data:`AFTER_HANDBACK_S` after it; B is ``goal_ne_m`` from where OFFBOARD began."""
    rows = list(track or ())
    idx = [i for i, row in enumerate(rows) if row[7] == "OFFBOARD"]
    if not idx:
        raise InvalidArgument("the track has no OFFBOARD part (was record_track on, and did the mission fly?)")
    # The mission's OFFBOARD is the first unbroken run (PX4 shows OFFBOARD again once disarmed after a Land).
    idx = [i for k, i in enumerate(idx) if i - idx[0] == k]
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
    gn, ge = n0 + goal_ne_m[0], e0 + goal_ne_m[1]
    length = math.hypot(*goal_ne_m)
    un, ue = (goal_ne_m[0] / length, goal_ne_m[1] / length) if length > 0 else (1.0, 0.0)
    last = rows[idx[-1]]  # the hand-back: the last row in OFFBOARD
    # Sideways excursion at the stop: cross-track offset over the last STOP_M before B and after.
    near = [r for r in offboard if (r[1] - gn) * un + (r[2] - ge) * ue >= -STOP_M]
    side = max((abs(-(r[1] - gn) * ue + (r[2] - ge) * un) for r in near), default=math.nan)
    return {
        "overshoot_m": a.overshoot_m,
        "settle_s": a.settle_s,
        "transport_s": a.settled_s - t0,
        "within_s": a.first_within_s - t0,  # OFFBOARD start -> first within the tolerance of B (2-D)
        "side_m": side,
        "hold_s": last[0] - a.first_within_s,  # first within the tolerance -> hand-back
        "handback_m": math.hypot(last[1] - gn, last[2] - ge),
    }
