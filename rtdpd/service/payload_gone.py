"""A payload released by the operator during a mission: the mission knows it is gone.

``rtdpd gripper release`` at B, or ``--force`` in flight: the summary says where it was released,
the return leg is planned without it (``MissionRun.released``), and a release in flight replans
the rest of the leg with the payload-free model: the tables are built in a worker thread while
the leg flies on, and the mission worker adopts the new mission at its next sample
(:func:`adopt`), continuing from where the vehicle is (same goal, λ, telemetry guard and PX4
velocity lead), so the set-points do not jump.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

from rtdpd.config import replace_in
from rtdpd.mission import TransportMission
from rtdpd.planner import Planner
from rtdpd.service.state import State

#: The payload-free tables of the rest of a leg (as the return leg's): built within this, or not adopted.
_BUILD_TIMEOUT_S = 10.0


def released(daemon: Any, run: Any, *, in_flight: bool) -> None:
    """The operator's release was confirmed by the gripper: record it on the mission, and
    (in flight, the leg's model carrying the payload) start replanning the leg without it."""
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
    if in_flight and state is not State.HANDBACK and daemon.cfg.payload.carried:
        daemon._tasks.spawn(_replan_without(daemon, run), "payload-free-replan", key="payload-free-replan")


async def _replan_without(daemon: Any, run: Any) -> None:
    while run.mission is None or run.leg is None:  # released while taking off: the leg is not built yet
        if run.outcome is not None or not daemon.sm.active:
            return
        await asyncio.sleep(0.1)
    old, leg = run.mission, run.leg
    if not leg.payload:
        return
    cfg = replace_in(daemon.cfg, "payload", attached=False)
    planner = Planner.from_config(cfg)
    env = old.env
    remaining = max(old.remaining_m, env.interval_m) if math.isfinite(old.remaining_m) else env.interval_m
    try:
        async with asyncio.timeout(_BUILD_TIMEOUT_S):
            await asyncio.to_thread(planner.replan, 0.0, remaining, old.lam, env)
    except Exception as exc:  # the leg flies on with the payload's model: heavier, so slower, never faster
        daemon.log("payload.replan_failed", level="warning", error=str(exc) or "timed out",
                   note="the rest of the leg flies the payload's model")  # fmt: skip
        return
    if run.mission is not old or run.outcome is not None:
        return
    new = TransportMission(planner, env, daemon._settings, old.lam, old.goal_rel, plan_fn=daemon._plan_fn)
    new.start_ned = old.start_ned  # goals stay metres from A
    new.guard = old.guard  # the same checks on the same telemetry
    new.replans, new.predicted_energy_j = old.replans, old.predicted_energy_j
    if new.lead is not None and old.lead is not None:
        new.lead.integral_ne = list(old.lead.integral_ne)  # PX4's integrator flies on
        new.lead.bias_ne = list(old.lead.bias_ne)
        new.lead.drag_scale = old.lead.drag_scale
    run.pending_mission = (old, new)


def adopt(daemon: Any, run: Any) -> Any:
    """The mission worker's call: fly the payload-free mission from the next sample (if it was
    built for the mission flying now); return the mission to fly."""
    old, new = run.pending_mission
    run.pending_mission = None
    if run.mission is not old:
        return run.mission
    new.set_goal(old.goal_rel)  # a goal or λ changed while it was built
    new.set_lambda(old.lam)
    run.mission = new
    leg = run.leg
    mass = new.planner.model.mass_kg
    if leg is not None:
        leg.mission, leg.payload, leg.mass_kg = new, False, mass
    if run.model_energy is not None:
        run.model_energy.use(new.planner.model, new.env.air_density_kgm3, new.env.headwind_mps)
    rem = old.remaining_m
    daemon.log("leg.payload_free", leg=leg.name if leg is not None else None, mass_kg=round(mass, 4),
               remaining_m=round(rem, 1) if math.isfinite(rem) else None)  # fmt: skip
    daemon._log_row(f"replanned without the payload: model {mass:.3f} kg")
    return new
