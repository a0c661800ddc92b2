"""Commands do what their reply says, flown (issue 16, items 7 and 10) in simulated time: the test
vehicle, the daemon, the serial gripper on a pty. Two short flights; the rules themselves are unit
tests in test_commands.py, the MAVLink gripper's path the e2e row commands_mavlink_gripper. Waits
are bounded waits for events; figures are positions and the vehicle's simulated time."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fault_scenarios import Bench
from support import until
from support.bench import simulated_time

from rtdpd.service.state import State
from rtdpd.sim.epm import SimulatedEpm
from rtdpd.sim.vehicle import Mode

PAYLOAD_KG = 0.586  # Table 1's cube


@simulated_time
async def test_forced_release_then_a_goal_at_b_and_home_to_a(tmp_path: Path) -> None:
    # The serial gripper on a pty (the simulated EPM drops the payload from the vehicle when it lets
    # go). The MAVLink backend's own path (serve's start-up with it, a release over MAVLink, PX4's
    # denial) is the e2e row commands_mavlink_gripper (test_faults.py) and test_gripper.py's.
    port = tmp_path / "ttyACM0"
    gripper = {"backend": "serial", "port": str(port), "reply_timeout_s": 0.5, "reopen_interval_s": 0.0}
    b = Bench(tmp_path, overrides={"gripper": gripper, "payload": {"mass_kg": PAYLOAD_KG}})
    airframe_kg = b.cfg.airframe.mass_kg
    hooks = {"on_release": b.vehicle.drop_payload, "on_grab": b.vehicle.attach_payload}
    with SimulatedEpm(port, b.cfg.gripper, held=True, **hooks) as epm:
        await _forced_release_flight(b, epm, airframe_kg)


async def _forced_release_flight(b: Bench, epm: SimulatedEpm, airframe_kg: float) -> None:
    async with b:
        assert b.daemon.gripper_error is None
        await b.start((24.0, 0.0), 0.7, **{"return": True})
        run = b.daemon.run
        assert run is not None and run.mission is not None and run.mission.start_ned is not None
        a = run.mission.start_ned
        await until(lambda: b.north() - a[0] > 6.0 or not b.daemon.sm.active, 30.0, "6 m of the leg")
        plain = await b.request({"cmd": "gripper", "action": "release"})
        assert not plain["ok"] and "add --force" in plain["error"] and b.vehicle.payload_attached
        assert b.log.named("gripper.refused")
        forced = await b.request({"cmd": "gripper", "action": "release", "force": True})
        assert forced["ok"] and forced["gripper"] == "released", forced
        assert not b.vehicle.payload_attached and epm.held is False
        assert b.log.named("gripper.forced_release")
        await until(lambda: bool(b.log.named("leg.payload_free")) or not b.daemon.sm.active, 10.0, "the replan")
        outbound = run.legs[0]
        assert not outbound.payload and outbound.mission.planner.model.mass_kg == pytest.approx(airframe_kg)
        # Hovering at B: λ given there is the return leg's; then the goal moves on 8 m (the outbound
        # leg goes on with its own λ: a λ asked once it flies again would be that leg's).
        await until(lambda: b.daemon.state is State.AT_GOAL or not b.daemon.sm.active, 30.0, "hover at B")
        assert (await b.request({"cmd": "mission.lambda", "lambda": 0.4}))["ok"]
        assert (await b.request({"cmd": "mission.goal", "goal": [32.0, 0.0]}))["ok"]
        closest = math.inf

        def went_on() -> bool:
            nonlocal closest
            closest = min(closest, math.dist(b.vehicle.position_ned[:2], (a[0] + 32.0, a[1])))
            return len(run.legs) == 2 or not b.daemon.sm.active

        await until(went_on, 40.0, "the return leg, after the new goal")
        assert closest <= 0.5, closest
        home = await b.request({"cmd": "mission.goal", "goal": [10.0, 0.0]})
        assert not home["ok"] and "flies back to A" in home["error"]
        await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
        assert b.daemon.state is State.IDLE, b.daemon.reason
        assert math.dist(b.vehicle.position_ned[:2], a[:2]) <= 1.0
    summary = b.daemon.last_summary
    assert summary is not None and summary["outcome"] == "arrived"
    assert summary["released"] is True and summary["released_where"].startswith("mid-transport (transport")
    out, ret = summary["legs"]
    assert out["goal_ne_m"] == [32.0, 0.0] and out["payload"] is False and out["note"].startswith("released mid")
    assert ret["payload"] is False and ret["lambda"] == 0.4 and ret["mass_kg"] == pytest.approx(airframe_kg)
    assert out["lambdas"][0] == 0.7 and ret["lambdas"] == [0.4]  # λ as flown, per leg


@simulated_time
async def test_abort_0_9_s_into_the_take_off_holds(tmp_path: Path) -> None:
    async with Bench(tmp_path) as b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [20.0, 0.0], "takeoff": True,
                                 "alt": 10.0})  # fmt: skip
        assert reply["ok"], reply
        await until(lambda: b.vehicle.mode is Mode.TAKEOFF, 20.0, "PX4 in TAKEOFF")
        began = next(c.sim_s for c in b.vehicle.mode_log if c.mode is Mode.TAKEOFF)
        await until(lambda: b.vehicle.sim_s >= began + 0.9, 5.0, "0.9 s of take-off")  # the row's moment
        t_abort, at_abort = b.vehicle.sim_s, -b.vehicle.position_ned[2]
        said = await b.request({"cmd": "mission.abort"})
        assert said["ok"] and b.daemon.state is State.ABORTED
        top = at_abort

        def watched() -> bool:
            nonlocal top
            top = max(top, -b.vehicle.position_ned[2])
            return b.vehicle.sim_s - t_abort > 5.0

        await until(watched, 30.0, "5 s of simulated flight after the abort")
        assert Mode.HOLD in [c.mode for c in b.vehicle.mode_log if c.sim_s >= t_abort]
        assert top < at_abort + 2.5, (at_abort, top)  # the climb to 10 m stopped (before: 8.6 m more)
        assert b.log.named("vehicle.hold")
