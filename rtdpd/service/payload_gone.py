"""A payload released by the operator during a mission: the mission knows it is gone.

``rtdpd gripper release`` at B, or ``--force`` in flight: the summary says where it was released,
and the plan runner tells the flight plan's stepper: the return leg is planned without it, and a
release in flight rebuilds the rest of the leg with the payload-free model (its tables in a
thread while the leg flies on), continuing from where the vehicle is (same goal, λ, telemetry
guard and PX4 velocity lead), so the set-points do not jump.
"""

from __future__ import annotations

import math
from typing import Any

from rtdpd.service.state import State


def released(daemon: Any, run: Any, *, in_flight: bool) -> None:
    """The operator's release was confirmed by the gripper: record it on the mission and tell the
    flight plan (in flight, the leg's model carrying the payload, it rebuilds the leg without it)."""
    state = daemon.sm.state
    m = run.mission
    rem = m.remaining_m if m is not None else math.nan
    leg = run.leg
    to = "A" if leg is not None and leg.name == "return" else "B"
    if in_flight:
        where = f"mid-transport ({state.value}" + (f", {rem:.1f} m before {to})" if math.isfinite(rem) else ")")
    else:
        where = f"at {to} (operator)"
    run.released, run.released_where = True, where
    if run.legs:
        run.legs[0].released = True
    if leg is not None:
        leg.note = f"released {where}"
    daemon.log("payload.released", level="warning" if in_flight else "info", where=where,
               remaining_m=round(rem, 1) if math.isfinite(rem) else None)  # fmt: skip
    daemon._log_row(f"payload released {where}")
    # The plan runner tells the stepper: in flight it rebuilds the rest of the leg without the payload
    # (its tables in a thread; the leg flies on meanwhile), and later legs fly without it.
    runner = daemon._runner
    if state is not State.HANDBACK and runner is not None:
        reply, _ = runner.command("released", True)
        if not reply.ok:
            daemon.log("payload.release_unplanned", level="warning", reason=reply.message)
