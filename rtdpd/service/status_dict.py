"""What the daemon knows, JSON-ready, for ``rtdpd status`` and the ground station: ``None``
wherever it does not know (rtdpd/service/status_text.py prints it)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from rtdpd.service.status_view import FRAMES, mission_view, phase, px4_activity
from rtdpd.service.summary import ENERGY_KEYS, energy_figures

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


def _link_part(d: Daemon) -> dict[str, Any]:
    snap = d.link.snapshot()
    heard = snap.sample is not None or math.isfinite(snap.mode_t_s)  # armed/in-air are only defaults before
    watch = d._power_watch
    out: dict[str, Any] = {
        "state": d.sm.state.value,
        "reason": d.sm.reason,
        "link_url": d.cfg.link.url,
        "autopilot_found": d.link.system is not None,
        "connected": snap.alive,
        "telemetry_age_s": round(snap.telemetry_age_s, 2) if math.isfinite(snap.telemetry_age_s) else None,
        "flight_mode": snap.flight_mode if snap.mode_trusted else f"{snap.flight_mode} (stale)",
        "armed": snap.armed if heard else None,
        "in_air": snap.in_air if heard else None,
        "battery_pct": snap.battery_pct,
        "battery_v": round(snap.battery_v, 2) if snap.battery_v is not None else None,
        "log_error": d.log_error,
        "gripper_error": d.gripper_error,
        "power_error": watch.problem if watch is not None else None,
    }
    if watch is not None:
        out["power_check"] = watch.status()
    return out


def _mission_part(d: Daemon, out: dict[str, Any]) -> None:
    run, m = d.run, d.mission
    active = d.sm.active
    if run is not None and run.log is not None:  # the open log's rows lost, live
        out["log_rows_lost"] = run.log.rows_lost
    good = m.guard.last_good if m is not None else d.link.snapshot().sample
    if good is not None:
        out["position_ned_m"] = [round(v, 3) for v in good.position_ned_m]
        out["speed_mps"] = round(math.hypot(*good.velocity_ned_mps[:2]), 3)
    if d.setpoint is not None:
        out["setpoint_ned_mps"] = [round(v, 3) for v in d.setpoint.velocity_ned_mps]
    if run is not None and m is None and active:  # taking off: the mission is not built yet
        out["lambda"] = run.request.lam
        out["goal_ne_m"] = [round(v, 2) for v in run.request.goal_ne_m]
    if m is not None and active:
        out["lambda"] = m.lam
        out["remaining_m"] = round(m.remaining_m, 2) if math.isfinite(m.remaining_m) else None
        out["replans"] = m.replans
        out["goal_ne_m"] = [round(v, 2) for v in m.goal_rel]
        lambdas = [(leg.name, leg.lambdas or [leg.mission.lam]) for leg in run.legs] if run is not None else []
        out.update(mission_view(m, leg_lambdas=lambdas, position_ned=good.position_ned_m if good else None,
                                speed_mps=out.get("speed_mps")))  # fmt: skip
    if m is not None and m.wind is not None:
        out["wind"] = m.wind.report()  # what is flown, PX4's and the tilt's estimates, why PX4's is not used
    if run is not None and run.leg is not None and active:
        out["leg"] = run.leg.name
    if run is not None and run.battery is not None and active:
        out["battery_check"] = run.battery.to_json()  # the prediction the start was judged on
    if run is not None:
        # An ended mission's figures are its summary's: the clock must not keep running on them.
        energy = energy_figures(run) if run.summary is None else {k: run.summary.get(k) for k in ENERGY_KEYS}
        if energy["energy_j"] is None:
            energy["energy_source"] = None  # nothing flown yet: neither figure exists
        out.update(energy)


def daemon_status(d: Daemon) -> dict[str, Any]:
    out = _link_part(d)
    _mission_part(d, out)
    if d.last_summary is not None:
        out["last_flight"] = d.last_summary
    if d.px4_limits is not None:
        out["px4_limits"] = d.px4_limits.to_json()
    px4 = px4_activity(out["flight_mode"], out["armed"], out["in_air"], landing_ours=d.logging_landing)
    out["phase"] = phase(out["state"], out.get("leg"), px4)  # what a pilot reads first (status_view)
    out["log_path"] = str(d.last_log_path) if d.last_log_path is not None else None
    out["frames"] = FRAMES
    out["vehicle"] = d.vehicle_info.to_json() if d.vehicle_info is not None else None
    if d.payload.configured:  # released and not grabbed since: the next mission flies without it
        out["payload"] = {"on_board": d.payload.on, "why": d.payload.why}
    return out
