"""Whether a mission may start now, and whether the battery can fly it: every refusal says why
(:class:`MissionRefused`), and nothing changes when one is raised."""

from __future__ import annotations

import asyncio
import functools
import math
from typing import TYPE_CHECKING

from rtdpd.errors import LinkError, MissionRefused, RtdpdError
from rtdpd.mission.energy_budget import BatteryBudget, ReserveWatch, judge, predict_mission
from rtdpd.service.ground_mode import offboard_on_ground
from rtdpd.service.payload_state import apply_payload_state
from rtdpd.service.state import READY, State
from rtdpd.service.summary import MissionRequest

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: Flight modes in which a mission may take over the vehicle (PX4's own or a pilot's
#: controlled hover); never Land, Return, Mission or another controller's Offboard.
START_MODES = frozenset({"HOLD", "POSCTL", "ALTCTL", "READY", "MANUAL", "STABILIZED"})

#: The battery check's planning at mission start (tens of ms; a new table build takes longer).
PREDICT_TIMEOUT_S = 10.0


def _check_request(d: Daemon, req: MissionRequest) -> None:
    cfg = d.cfg
    if not (math.isfinite(req.lam) and 0.0 <= req.lam <= 1.0):
        raise MissionRefused(f"lambda must be within [0, 1], got {req.lam!r}")
    if not all(math.isfinite(g) for g in req.goal_ne_m):
        raise MissionRefused(f"goal must be finite metres north, east; got {req.goal_ne_m!r}")
    lr = req.lambda_return
    if lr is not None and not (req.return_home and math.isfinite(lr) and 0.0 <= lr <= 1.0):
        raise MissionRefused(f"lambda_return must be within [0, 1] and needs return; got {lr!r}")
    dist = math.hypot(*req.goal_ne_m)
    if dist < cfg.mission.arrival_tolerance_m:
        raise MissionRefused("goal is where the vehicle already is")
    if dist > cfg.mission.max_goal_distance_m:
        raise MissionRefused(
            f"goal is {dist:.0f} m away; at most {cfg.mission.max_goal_distance_m:g} m (mission.max_goal_distance_m)"
        )
    if req.release_at_goal:
        if cfg.gripper.backend == "none":
            raise MissionRefused("--release-at-goal needs a gripper: set gripper.backend (serial or mavlink)")
        if d.gripper_error is not None:
            raise MissionRefused(f"--release-at-goal: the gripper is not available ({d.gripper_error})")


def refuse_start(d: Daemon, req: MissionRequest) -> None:
    """Raise :class:`MissionRefused` when ``req`` may not start now (the daemon, the request, the vehicle)."""
    cfg, sm = d.cfg, d.sm
    if sm.state is State.CONNECTING:
        raise MissionRefused(f"the daemon is not ready yet ({sm.reason})")
    try:
        d.link.check_systems()  # link.system_id auto: a second autopilot heard since start
    except LinkError as exc:
        raise MissionRefused(str(exc)) from exc
    if sm.state not in READY:
        raise MissionRefused(f"a mission is already running ({sm.state.value}); abort it first")
    _check_request(d, req)
    snap = d.link.snapshot()
    if snap.telemetry_age_s > 0.5 * cfg.mission.stale_after_s:
        raise MissionRefused(
            f"no position telemetry from the vehicle for {snap.telemetry_age_s:.1f} s: the link is down"
        )
    if not snap.mode_trusted:
        raise MissionRefused("no fresh flight mode from PX4 yet (the link just came back); try again")
    if d.mission_running:
        raise MissionRefused("the previous mission is still ending; try again in a moment")
    if req.takeoff and snap.in_air:
        raise MissionRefused("the vehicle is already in the air: start without --takeoff")
    if not req.takeoff and not snap.in_air:
        raise MissionRefused("the vehicle is on the ground: take off first or pass --takeoff")
    if offboard_on_ground(snap):
        raise MissionRefused(
            "PX4 still shows OFFBOARD from its last landing; the daemon is switching it to Hold: try again"
        )
    if snap.flight_mode not in START_MODES:
        raise MissionRefused(
            f"PX4 is in {snap.flight_mode}: a mission would override what PX4 or the pilot is doing; "
            "switch to Hold first"
        )
    if snap.battery_pct is not None and snap.battery_pct < cfg.mission.min_battery_percent:
        raise MissionRefused(
            f"battery at {snap.battery_pct:.0f} %, below mission.min_battery_percent "
            f"({cfg.mission.min_battery_percent:g} %)"
        )


async def check_battery(d: Daemon, req: MissionRequest) -> ReserveWatch | None:
    """Refuse (MissionRefused, both numbers) a mission the battery cannot fly above its reserve;
    the prediction is planned off the loop, bounded. The reserve watch of a request that fits."""
    await apply_payload_state(d)  # a payload released and not grabbed since: planned without it
    bc = d.cfg.battery
    snap = d.link.snapshot()
    if not bc.enabled or d.sm.state not in READY or snap.telemetry_age_s > 0.5 * d.cfg.mission.stale_after_s:
        return None  # disabled, or start_mission refuses anyway (busy, connecting, no telemetry) and says why
    pct = snap.battery_pct
    watch = d._power_watch
    if pct is None and watch is not None and (latest := watch.accepted()) is not None:
        pct = latest.remaining_pct  # the power sensor's own state of charge
    budget = BatteryBudget(bc.capacity_wh, bc.reserve_pct, pct)
    if not budget.known:
        raise MissionRefused(
            "the battery's remaining charge is unknown (PX4 reports none, nor does the power sensor): the "
            "daemon cannot tell whether the mission fits; check PX4's battery monitor (BAT1_SOURCE, "
            "BAT1_N_CELLS, BAT1_CAPACITY) or set battery.enabled: false to fly without the battery check"
        )
    alt = (req.altitude_m or d.cfg.service.takeoff_altitude_m) if req.takeoff else snap.relative_altitude_m
    if not math.isfinite(alt):
        raise MissionRefused(
            "no altitude from the vehicle yet (PX4's position has not arrived): the battery check cannot "
            "predict the descent; try again in a moment"
        )
    goal = req.goal_ne_m
    plan = functools.partial(
        predict_mission, d.cfg, req.lam, math.hypot(*goal), altitude_m=alt, takeoff=req.takeoff,
        return_home=req.return_home, lambda_return=req.lambda_return,
        track_deg=math.degrees(math.atan2(goal[1], goal[0])) % 360.0, speeds=d._vertical,
        planner=d._planner, env=d._env,
    )  # fmt: skip
    try:
        pred = await asyncio.wait_for(asyncio.to_thread(plan), PREDICT_TIMEOUT_S)
    except TimeoutError as exc:
        raise MissionRefused(
            f"the planner timed out: the energy prediction took over {PREDICT_TIMEOUT_S:g} s; try again"
        ) from exc
    except RtdpdError as exc:
        raise MissionRefused(f"cannot predict the mission's energy: {exc}") from exc
    if not math.isfinite(pred.total_j):
        raise MissionRefused("the energy prediction is not a number (the vehicle's state is not known yet); "
                             "try again in a moment")  # fmt: skip
    verdict = judge(pred, bc.check_margin, budget)
    d.log("battery.check", level="info" if verdict.ok else "warning", **verdict.to_json(), **pred.to_json())
    if not verdict.ok:
        raise MissionRefused(verdict.message)
    return ReserveWatch(pred, budget, bc.check_margin, took_off=req.takeoff)
