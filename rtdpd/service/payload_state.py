"""Whether the payload hangs below the vehicle between missions, and the model that follows it.

A mission's release (at B, or the operator's ``rtdpd gripper release``) leaves the vehicle bare:
the next mission is planned, battery-checked and energy-counted without the payload until a
confirmed ``gripper grab`` on the ground re-attaches it (the operator hung the next one on). A
grab in the air grips nothing. Without a payload in the configuration (``payload.attached``
false, or auto with 0 kg) there is nothing to track.

The state only changes flags; :func:`apply_payload_state`, awaited before a mission is judged (the daemon's
``check_battery``), swaps the daemon's configuration and planner when the model no longer
matches, with no mission running.
"""

from __future__ import annotations

import asyncio
from typing import Any

from rtdpd.config import PayloadConfig, replace_in
from rtdpd.errors import MissionRefused
from rtdpd.planner import Planner

#: Rebuilding the planner's tables for the other payload state: within this, or the mission is refused.
_BUILD_TIMEOUT_S = 15.0


class PayloadOnBoard:
    """The payload's state as the gripper's confirmed commands tell it (owned by the event loop)."""

    def __init__(self, payload: PayloadConfig) -> None:
        self.configured = payload.carried  # the configuration has a payload to carry at all
        self.setting = payload.attached  # restored on a grab (true, or auto with a mass)
        self.on = self.configured
        self.why = "as configured"

    def released(self, where: str) -> None:
        if self.configured:
            self.on, self.why = False, f"released {where}, no grab since"

    def grabbed(self, in_air: bool | None) -> bool:
        """A confirmed grab; it carries the payload again only on the ground. Returns whether it did."""
        if not self.configured or in_air is not False:
            return False
        self.on, self.why = True, "grabbed on the ground"
        return True


def payload_heard(daemon: Any, action: str, confirmed: bool, in_air: bool | None, *, in_mission: bool) -> None:
    """The gripper command ``action`` answered (``confirmed``): update the payload's state.
    A release within a mission is the mission's too (rtdpd.service.payload_gone)."""
    state: PayloadOnBoard = daemon.payload
    if not confirmed:
        return
    if action == "release":
        state.released("in a mission" if in_mission else "on the operator's command")
    elif action == "grab" and state.grabbed(in_air):
        daemon.log("payload.attached", note="the next mission carries the payload in the model")
    elif action == "grab" and state.configured and in_air is True:
        daemon.log("payload.grab_in_air", level="warning",
                   note="a grab in the air grips nothing: the model stays as it was")  # fmt: skip


async def apply_payload_state(daemon: Any) -> None:
    """Before a mission: the daemon's model carries the payload exactly when it is on board.
    Nothing changes during a mission or before the planner exists."""
    state: PayloadOnBoard = daemon.payload
    if not state.configured or daemon.sm.active or daemon._planner is None or daemon._env is None:
        return
    if daemon.cfg.payload.carried == state.on:
        return
    cfg = replace_in(daemon.cfg, "payload", attached=state.setting if state.on else False)
    planner = Planner.from_config(cfg)
    try:
        async with asyncio.timeout(_BUILD_TIMEOUT_S):
            await asyncio.to_thread(planner.tables, daemon._env)
    except TimeoutError as exc:
        raise MissionRefused(
            f"building the planner's tables {'with' if state.on else 'without'} the payload took more than "
            f"{_BUILD_TIMEOUT_S:g} s; try again"
        ) from exc
    daemon.cfg, daemon._planner = cfg, planner
    what = "with the payload" if state.on else "without the payload"
    daemon.log("payload.model", level="info" if state.on else "warning", carried=state.on, why=state.why,
               mass_kg=round(planner.model.mass_kg, 4),
               note=f"missions are planned {what} ({state.why})")  # fmt: skip
