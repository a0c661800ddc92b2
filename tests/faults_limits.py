"""Issue 16's rows on PX4's limits (item 5): a lowered MPC_XY_VEL_MAX, and set-points that chattered.

``limits_xy_vel_max`` flies the daemon through the real MAVSDK against a test vehicle whose
MPC_XY_VEL_MAX is 6 while the daemon's own config says PX4's default 12: the daemon must read
the limit from the autopilot. ``limits_chatter`` is a 6-DOF flight in simulated time
(``rtdpd simulate``'s), which the suite runs as tests/test_limits.py.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
from fault_scenarios import Bench, FaultResult, Scenario, bench_config
from support import until

from rtdpd.config import load_config, replace_in
from rtdpd.service.state import State
from rtdpd.service.status_text import format_status
from rtdpd.sim import simulate_transport
from rtdpd.sim.vehicle.track import transport_figures

CAP_MPS = 6.0
DISTANCE_M = 60.0


async def xy_vel_max(tmp: Path) -> FaultResult:
    """λ 0 to 60 m with PX4's MPC_XY_VEL_MAX at 6 (the daemon's config: 12)."""
    b = Bench(tmp, overrides={"px4": {"MPC_XY_VEL_MAX": CAP_MPS}})  # the vehicle's parameters
    b.use_config(bench_config(tmp, b.port))  # the daemon's: PX4's default 12 m/s
    async with b:
        status_line = next((ln for ln in format_status(b.daemon.status()).splitlines() if ln.startswith("limits")), "")
        await b.start((DISTANCE_M, 0.0), lam=0.0)
        await until(lambda: not b.daemon.sm.active and b.daemon.state is not State.CONNECTING, 90.0, "the mission")
        summary = b.daemon.last_summary or {}
        sps = [s for s in b.vehicle.setpoints_since(0.0) if all(math.isfinite(v) for v in s.velocity_ned_mps[:2])]
        top = max((math.hypot(*s.velocity_ned_mps[:2]) for s in sps), default=math.nan)
        figures = transport_figures(b.vehicle.track, (DISTANCE_M, 0.0))
        past = figures["overshoot_m"]
        return FaultResult(
            "PX4 with MPC_XY_VEL_MAX = 6 (the daemon's config: 12), λ 0",
            "the limit read from PX4 at connect and named in status; no set-point above 6.0 m/s; past B by ≤ 0.5 m",
            f"{summary.get('outcome')}; status '{status_line}'; highest set-point {top:.2f} m/s "
            f"({len(sps)} sent); past B {past:.2f} m",
            "highest set-point (m/s)",
            round(top, 3),
            passed=summary.get("arrived") is True
            and top <= CAP_MPS + 1e-6
            and past <= 0.5
            and "speed capped at 6.0 m/s by MPC_XY_VEL_MAX" in status_line,
            details={"overshoot_m": round(past, 3), "setpoints": len(sps)},
        )


def _chatter() -> FaultResult:
    cfg = load_config(None)
    cfg = replace_in(cfg, "sim", log_rate_hz=cfg.sim.mission_rate_hz)  # a row per mission tick
    r = simulate_transport(cfg, 0.2, 250.0, payload_mass_kg=0.586)
    sp = np.hypot(r.column("sp_north_mps"), r.column("sp_east_mps"))
    speed = np.hypot(r.column("v_north_mps"), r.column("v_east_mps"))
    cruise = np.flatnonzero(speed >= 0.9 * speed.max())
    cruise = cruise[(cruise > 0) & (r.column("north_m")[cruise] < 220.0)]
    step = float(np.abs(sp[cruise] - sp[cruise - 1]).max())
    return FaultResult(
        "λ 0.2 with Table 1's 0.586 kg payload (rtdpd simulate)",
        "the commanded speed changes by ≤ 0.1 m/s per tick in cruise",
        f"cruise {sp[cruise].min():.2f}–{sp[cruise].max():.2f} m/s commanded; largest step {step:.3f} m/s per "
        f"tick; {r.time_s:.2f} s, {r.final_error_m:.2f} m from B",
        "largest set-point step in cruise (m/s per tick)",
        round(step, 3),
        passed=step <= 0.1 and r.final_error_m <= cfg.mission.arrival_tolerance_m,
    )


async def chatter(tmp: Path) -> FaultResult:
    return await asyncio.to_thread(_chatter)


SCENARIOS: dict[str, Scenario] = {
    "limits_xy_vel_max": xy_vel_max,
    "limits_chatter": chatter,
}
SIMULATED_IN_SUITE: dict[str, str] = {
    "limits_chatter": "test_limits.py::test_set_points_change_smoothly_in_cruise_lambda_0_2_with_the_payload",
}
