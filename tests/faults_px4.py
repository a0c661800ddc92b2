"""Fault rows of PX4's own behaviour (issue 16, item 10): flown against the test vehicle, which
reproduces what a real PX4 v1.15 SITL does.

- ``px4_offboard_after_land``: a ``--land`` mission ends, PX4 disarms on the ground and shows
  OFFBOARD again (its UserModeIntention); the daemon switches it to Hold while disarmed on the
  ground, and the next mission starts without a ground station.
- ``px4_wind_estimate_biased``: PX4's WIND_COV reads a 6 m/s head wind in still air (EKF2's drag
  fusion with the wrong coefficients); the daemon's own tilt estimate disagrees, so nothing
  above 1 m/s is adopted and the transport keeps its speed (the check itself: unit tests of
  ``rtdpd.mission.wind``).
- ``px4_stop_at_b``: the stop at B of a 150 m λ 0.7 transport: past B, the 2-D time to within
  0.3 m of B against the simulator's, and the hand-back well inside the hold's cap.
"""

from __future__ import annotations

from pathlib import Path

from fault_scenarios import Bench, FaultResult, Scenario
from support import until

from rtdpd import clock
from rtdpd.service.state import State
from rtdpd.sim import simulate_transport
from rtdpd.sim.vehicle import Mode
from rtdpd.sim.vehicle.track import transport_figures


async def offboard_after_land(tmp: Path) -> FaultResult:
    async with Bench(tmp) as b:
        v = b.vehicle
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [6.0, 0.0], "takeoff": True,
                                 "land": True})  # fmt: skip
        assert reply.get("ok"), reply
        await until(lambda: not b.daemon.sm.active, 60.0, "the first mission to end")
        t_end = clock.now()
        await until(lambda: not v.armed, 60.0, "PX4 to land and disarm")
        await until(lambda: any(c.reason.startswith("disarmed") for c in v.mode_log if c.wall_s >= t_end), 5.0,
                    "the mode PX4 shows once disarmed")  # fmt: skip
        disarmed = next(c for c in v.mode_log if c.reason.startswith("disarmed"))
        after = disarmed.mode
        await until(lambda: v.mode is Mode.HOLD, 10.0, "the daemon to switch PX4 to Hold on the ground")
        hold = next(c for c in v.mode_log if c.wall_s >= disarmed.wall_s and c.mode is Mode.HOLD)
        reset = b.log.named("vehicle.ready_on_ground")
        await until(lambda: b.daemon.link.snapshot().in_mode("HOLD"), 5.0, "PX4's heartbeat to say HOLD")
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [6.0, 0.0], "takeoff": True})
        ok = bool(reply.get("ok"))
        if ok:
            await until(lambda: b.daemon.state in (State.TRANSPORT, State.FINAL) or not b.daemon.sm.active, 40.0,
                        "the second mission's transport")  # fmt: skip
        flew = b.daemon.state in (State.TRANSPORT, State.FINAL, State.AT_GOAL)
        return FaultResult(
            "a second mission after a --land mission (PX4 shows OFFBOARD once disarmed on the ground)",
            "PX4's OFFBOARD after disarming is recognised and switched to Hold on the ground; the next start flies",
            f"after disarming PX4 showed {after.name}; daemon resets {len(reset)}; second start "
            f"{'accepted' if ok else reply.get('error')}; state {b.daemon.state.value}",
            "seconds (simulated) from disarming to Hold",
            round(hold.sim_s - disarmed.sim_s, 2),
            passed=after is Mode.OFFBOARD and len(reset) == 1 and ok and flew and hold.sim_s - disarmed.sim_s < 3.0,
        )


async def biased_wind_estimate(tmp: Path) -> FaultResult:
    """PX4's WIND_COV says 5.5 m/s of head wind in still air; the daemon must not fly into it."""
    overrides = {"mission": {"learn_wind": True}}
    async with Bench(tmp, overrides=overrides, vehicle_kw={"wind_estimate": True}) as b:
        b.vehicle.faults.wind_bias_ne_mps = (-5.5, 0.0)  # air moving south: a head wind on a northward leg
        await b.start((120.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 100.0 or not b.daemon.sm.active, 90.0, "100 m flown")
        wind = b.daemon.status().get("wind") or {}
        await until(lambda: not b.daemon.sm.active and b.daemon.last_summary is not None, 60.0, "the summary")
        learned = b.log.named("wind.learned")
        refused = [e for e in b.log.named("wind.autopilot") if not e["used"]]
        top = max((abs(e["headwind_mps"]) for e in learned), default=0.0)
        summary = b.daemon.last_summary or {}
        return FaultResult(
            "PX4's WIND_COV reads 5.5 m/s of head wind in still air (EKF2_DRAG_CTRL with wrong coefficients)",
            "checked against the daemon's own tilt estimate: no wind above 1 m/s adopted; the refusal in "
            "journal, status and the ground station",
            f"{len(learned)} winds adopted (largest {top:.1f} m/s), {len(refused)} refusals logged "
            f"({refused[0]['reason'] if refused else '-'}); status wind {wind}; outcome {summary.get('outcome')}",
            "largest adopted head wind (m/s)",
            round(top, 2),
            passed=top <= 1.0 and bool(refused) and wind.get("autopilot_rejected") is not None
            and summary.get("outcome") == "arrived",
        )


async def stop_at_b(tmp: Path) -> FaultResult:
    """150 m at λ 0.7 (--land): past B, 2-D time to within 0.3 m of B against simulate's, the
    sideways excursion at the stop, the hold's length against its cap, the hand-back's distance."""
    async with Bench(tmp) as b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.7, "goal": [150.0, 0.0], "takeoff": True,
                                 "land": True})  # fmt: skip
        assert reply.get("ok"), reply
        await until(lambda: not b.daemon.sm.active, 150.0, "the mission to end")
        await until(lambda: not b.vehicle.armed, 60.0, "the landing")
        fig = transport_figures(b.vehicle.track, (150.0, 0.0))
        sim = simulate_transport(b.cfg, 0.7, 150.0).time_s
        cap = b.cfg.mission.handback_settle_max_s
        within = fig["within_s"] / sim
        return FaultResult(
            "the stop at B (150 m, λ 0.7)",
            "past B <= 0.5 m, within 0.3 m of B (2-D) <= 1.10 x simulate, sideways <= 0.3 m, hand-back well "
            "inside the hold's cap",
            f"past B {fig['overshoot_m']:.2f} m, within 0.3 m at {within:.3f} x simulate, sideways "
            f"{fig['side_m']:.2f} m, hold {fig['hold_s']:.1f} s (cap {cap:g} s), hand-back {fig['handback_m']:.2f} m "
            "from B",
            "past B (m)",
            round(fig["overshoot_m"], 2),
            passed=fig["overshoot_m"] <= 0.5 and within <= 1.10 and fig["side_m"] <= 0.3
            and fig["hold_s"] <= 0.8 * cap + 2.0,
            details={k: round(v, 3) for k, v in fig.items()},
        )


SCENARIOS: dict[str, Scenario] = {
    "px4_offboard_after_land": offboard_after_land,
    "px4_wind_estimate_biased": biased_wind_estimate,
    "px4_stop_at_b": stop_at_b,
}

SIMULATED_IN_SUITE: dict[str, str] = {
    "px4_wind_estimate_biased": "test_wind.py::test_px4s_biased_wind_in_still_air_is_refused",
    "px4_stop_at_b": "test_px4_behaviour.py::test_the_stop_integral_removes_the_offset_a_biased_velocity_leaves",
}
