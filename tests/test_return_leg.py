"""A delivery with its return leg (issue 11, item 4), end to end: the test vehicle, the real
MAVSDK, the serial gripper on a pty (the simulated EPM drops the payload from the vehicle when
it lets go), the CLI over the control socket."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from fault_scenarios import Bench
from support import until
from support.bench import simulated_time

from rtdpd.io.flightlog import read_flight_log
from rtdpd.service.daemon import State
from rtdpd.service.ground import mission_text
from rtdpd.service.payload_state import apply_payload_state
from rtdpd.sim.epm import SimulatedEpm
from rtdpd.sim.vehicle import Mode

PAYLOAD_KG = 0.586  # Table 1's cube


async def cli(b: Bench, *args: str) -> int:
    return await b.cli(*args)


def _index(events: list[str], prefix: str) -> int:
    return next(i for i, e in enumerate(events) if e.startswith(prefix))


@simulated_time
async def test_delivery_releases_at_b_through_the_serial_gripper_and_lands_at_a(tmp_path: Path) -> None:
    port = tmp_path / "ttyACM0"
    gripper = {"backend": "serial", "port": str(port), "reply_timeout_s": 0.5, "reopen_interval_s": 0.0}
    b = Bench(tmp_path, overrides={"gripper": gripper, "payload": {"mass_kg": PAYLOAD_KG}})
    airframe_kg = b.cfg.airframe.mass_kg
    hooks = {"on_release": b.vehicle.drop_payload, "on_grab": b.vehicle.attach_payload}
    with SimulatedEpm(port, b.cfg.gripper, held=True, **hooks) as epm:
        async with b:
            args = ("--lambda", "0.7", "--goal", "40,0", "--takeoff", "--release-at-goal", "--return")
            assert await cli(b, "mission", "start", *args, "--lambda-return", "0.5", "--land") == 0
            await until(lambda: b.daemon.state is State.TRANSPORT or not b.daemon.sm.active, 40.0, "the transport")
            status = b.daemon.status()
            assert status["leg"] == "outbound"
            # The plan's ETA from the first moment (not 40 m over a speed near 0), and the log's path.
            assert status["eta_s"] is not None and 3.0 < status["eta_s"] < 30.0, status
            assert status["log_path"] == str(b.daemon.last_log_path) and status["log_path"].endswith(".csv")
            run = b.daemon.run
            assert run is not None
            await until(lambda: len(run.legs) == 2 or not b.daemon.sm.active, 60.0, "the return leg")
            status = b.daemon.status()
            assert status["leg"] == "return" and status["lambda"] == 0.5, status
            assert status["legs"] == [{"leg": "outbound", "lambda": 0.7, "lambdas": [0.7]},
                                      {"leg": "return", "lambda": 0.5, "lambdas": [0.5]}]  # fmt: skip
            assert not b.vehicle.payload_attached and epm.held is False
            outbound, back = run.legs[0].mission, run.legs[1].mission
            # The return leg's planner flies the vehicle without the payload: mass and drag removed.
            assert outbound.planner.model.mass_kg == pytest.approx(airframe_kg + PAYLOAD_KG)
            assert back.planner.model.mass_kg == pytest.approx(airframe_kg)
            assert back.planner.model.payload_cd_area_m2 == 0.0 < outbound.planner.model.payload_cd_area_m2
            a_ne = outbound.start_ned[:2]

            def at_a() -> bool:
                return b.daemon.state is State.AT_GOAL and run.leg is not None and run.leg.name == "return"

            await until(lambda: at_a() or not b.daemon.sm.active, 90.0, "the hover at A", 0.002)
            assert b.daemon.status()["phase"] == "hover at A"
            await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
            assert b.daemon.state is State.IDLE, b.daemon.reason
            ending = b.daemon.status()  # idle, but PX4 still lands the mission's landing
            assert ending["phase"] == "landing (PX4)" or ending["in_air"] is False, ending
            await until(lambda: not b.daemon.logging_landing, 90.0, "the landing's log")
            assert not b.vehicle.armed or b.vehicle.landed
            await until(lambda: b.log.named("vehicle.landed"), 10.0, "the journal's landed line")
            n, e, _ = b.vehicle.position_ned
            landed_from_a = math.hypot(n - a_ne[0], e - a_ne[1])
            assert landed_from_a < 0.5
            assert epm.lines == ["STATUS", "RELEASE"]  # the check at start, the release at B
            assert b.vehicle.mode is Mode.LAND or not b.vehicle.armed
            # Released at B: the next mission is planned bare, until a grab on the ground re-attaches it.
            await apply_payload_state(b.daemon)
            assert not b.daemon.payload.on and b.daemon._planner.model.mass_kg == pytest.approx(airframe_kg)
            await until(lambda: b.daemon.link.snapshot().in_air is False, 10.0, "PX4 to report on the ground")
            assert await cli(b, "gripper", "grab") == 0
            assert epm.held and b.vehicle.payload_attached  # the operator hung the next one on
            await apply_payload_state(b.daemon)
            assert b.daemon._planner.model.mass_kg == pytest.approx(airframe_kg + PAYLOAD_KG)
    summary = b.daemon.last_summary
    assert summary is not None and summary["outcome"] == "arrived" and summary["released"] is True
    assert summary["goal_ne_m"] == [40.0, 0.0] and summary["settings"]["return"] is True
    legs = summary["legs"]
    assert [leg["leg"] for leg in legs] == ["outbound", "return"]
    out, ret = legs
    assert (out["lambda"], ret["lambda"]) == (0.7, 0.5)
    assert (out["payload"], out["released"], ret["payload"]) == (True, True, False)
    assert ret["mass_kg"] == pytest.approx(airframe_kg) and out["mass_kg"] == pytest.approx(airframe_kg + PAYLOAD_KG)
    assert ret["goal_ne_m"] == [0.0, 0.0] and ret["remaining_m"] < 0.5
    for leg in legs:
        assert leg["time_s"] > 0 and leg["arrived_after_s"] is not None
        assert leg["energy_measured_j"] > 0 and leg["energy_predicted_j"] > 0
        assert leg["energy_measured_j"] == pytest.approx(leg["energy_predicted_j"], rel=0.15)
    assert not b.log.named("energy.mismatch")  # a model that fits is left alone
    # The legs split the whole mission's figures.
    assert out["energy_measured_j"] + ret["energy_measured_j"] == pytest.approx(summary["energy_measured_j"], abs=1.0)
    assert out["energy_predicted_j"] + ret["energy_predicted_j"] == pytest.approx(
        summary["energy_predicted_j"], abs=1.0
    )
    summary_file = json.loads(Path(b.daemon.last_log_path).with_suffix(".json").read_text())
    assert [leg["leg"] for leg in summary_file["legs"]] == ["outbound", "return"] and "landed_s" in summary_file
    log = read_flight_log(b.daemon.last_log_path)
    events = [str(e) for e in log["event"] if e is not None]
    order = [
        _index(events, "leg.start: outbound"),
        _index(events, "released:"),
        _index(events, "leg.end: outbound"),
        _index(events, "leg.start: return"),
        _index(events, "leg.end: return"),
        _index(events, "handing back: land"),
        _index(events, "landed"),
    ]
    assert order == sorted(order), events
    leg_ends = [e for e in events if e.startswith("leg.end")]
    assert len(leg_ends) == 2 and all(re.fullmatch(r"leg\.end: \w+, λ 0\.[57], [\d.]+ s, measured [\d.]+ kJ, "
                                                   r"predicted [\d.]+ kJ", e) for e in leg_ends), leg_ends  # fmt: skip
    legs_logged = [g for g in log["leg"] if g is not None]
    assert legs_logged[0] == "outbound" and legs_logged[-1] == "return"
    assert log["phase"][-1] == "landing" and log["leg"][-1] == "return"
    print(
        f"\nreturn leg: outbound {out['time_s']} s {out['energy_measured_j']} / {out['energy_predicted_j']} J, "
        f"return {ret['time_s']} s {ret['energy_measured_j']} / {ret['energy_predicted_j']} J, "
        f"landed {landed_from_a:.3f} m from A"
    )
    assert b.log.tracebacks == 0
    # The journal: the vehicle named, the landing with the log's path, one key for λ, no regain at start.
    (ident,) = b.log.named("vehicle.identified")
    assert ident["firmware"] == "v1.15.4" and ident["autopilot"] == "PX4", ident
    assert b.log.named("vehicle.landed")[-1]["log_path"] == summary["log_path"] == str(b.daemon.last_log_path)
    assert [g["lambda"] for g in b.log.named("leg.start")] == [0.7, 0.5]
    assert not b.log.named("link.regained")
    said = (mission_text(event, fields) for _, event, _, fields in b.log.events)  # the ground station's texts
    texts = [t for t in said if t is not None]
    assert any(t.startswith("rtdpd: return leg to A: lambda 0.5") for t in texts), texts
    assert any(t.startswith("rtdpd: arrived at A (within ") for t in texts), texts
    assert not any("goal changed" in t for t in texts), texts


@simulated_time
async def test_failed_release_comes_home_with_the_payload_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    b = Bench(tmp_path, overrides={"gripper": {"backend": "virtual"}, "payload": {"mass_kg": PAYLOAD_KG}})
    async with b:
        # The return leg's λ belongs to --return; out of range or alone it is refused, and nothing flies.
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [25, 0], "lambda_return": 0.5})
        assert not reply["ok"] and "'lambda_return' needs 'return'" in reply["error"]
        assert await cli(b, "mission", "start", "--lambda", "0.5", "--goal", "25,0", "--lambda-return", "1.5") == 2
        assert "--lambda-return" in capsys.readouterr().err and not b.vehicle.armed
        b.daemon.gripper.fail_next("magnet stuck")
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [25, 0], "takeoff": True,
                                 "release_at_goal": True, "return": True})  # fmt: skip
        assert reply["ok"], reply
        run = b.daemon.run
        assert run is not None
        await until(lambda: len(run.legs) == 2 or not b.daemon.sm.active, 90.0, "the return leg")
        assert b.daemon.status()["leg"] == "return"
        a_ne = run.legs[0].mission.start_ned[:2]
        await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
        assert b.daemon.state is State.IDLE, b.daemon.reason
        await until(lambda: b.vehicle.mode is Mode.HOLD, 5.0, "PX4 Hold at A")
        n, e, _ = b.vehicle.position_ned
        assert math.hypot(n - a_ne[0], e - a_ne[1]) < 0.5 and b.vehicle.armed  # handed back in Hold at A
    failed = b.log.named("gripper.release_failed")
    assert len(failed) == 1 and failed[0]["note"] == "not released: returning with the payload"
    summary = b.daemon.last_summary
    assert summary is not None and summary["released"] is False
    assert summary["outcome"] == "arrived, not released: returned with the payload"
    out, ret = summary["legs"]
    assert out["released"] is False and out["note"] == "not released: returning with the payload"
    # The return leg's model keeps the payload: the planner the outbound leg flew.
    assert ret["payload"] is True and ret["mass_kg"] == pytest.approx(b.cfg.airframe.mass_kg + PAYLOAD_KG)
    assert ret["lambda"] == 0.5 and run.legs[1].mission.planner is run.legs[0].mission.planner
    assert out["replans"] > 0 and ret["replans"] > 0 and summary["replans"] == out["replans"] + ret["replans"]


def test_status_says_which_leg_and_from_where() -> None:
    from rtdpd.service.status_text import format_status

    flying = {"state": "transport", "reason": "return leg to A: λ 0.5, without the payload", "lambda": 0.5,
              "leg": "return", "remaining_m": 12.3, "goal_ne_m": [0, 0], "speed_mps": 5.0, "eta_s": 2.5,
              "energy_j": 9000.0, "energy_source": "measured"}  # fmt: skip
    assert "return leg   λ 0.5   to A 12.3 m (goal 0 N 0 E)" in format_status(flying)
    assert "to B 12.3 m" in format_status({**flying, "leg": "outbound"})
    legs = [{"leg": "outbound"}, {"leg": "return"}]
    last = {"outcome": "arrived", "time_s": 24.5, "energy_j": 15800.0, "energy_source": "measured", "lambda": 0.7,
            "remaining_m": 0.1, "legs": legs}  # fmt: skip
    assert format_status({"state": "idle", "reason": "mission complete", "last_flight": last}).endswith("0.10 m from A")


@simulated_time
async def test_return_without_release_keeps_the_payload_and_lambda_and_abort_act_on_the_return_leg(
    tmp_path: Path,
) -> None:
    async with Bench(tmp_path, overrides={"payload": {"mass_kg": PAYLOAD_KG}}) as b:
        assert await cli(b, "mission", "start", "--lambda", "0.5", "--goal", "30,0", "--takeoff", "--return") == 0
        run = b.daemon.run
        assert run is not None
        await until(lambda: len(run.legs) == 2 or not b.daemon.sm.active, 90.0, "the return leg")
        outbound, back = run.legs[0].mission, run.legs[1].mission
        assert back.planner is outbound.planner and run.legs[1].payload  # nothing released: the same model
        await until(lambda: b.daemon.state is State.TRANSPORT and b.north() < 20.0, 30.0, "the way back")
        assert await cli(b, "mission", "lambda", "0.3") == 0  # the leg flying now
        await until(lambda: back.lam == 0.3, 5.0, "the return leg's new λ")
        assert outbound.lam == 0.5
        assert await cli(b, "mission", "abort") == 0
        assert b.daemon.state is State.ABORTED
        await until(lambda: b.vehicle.mode is Mode.HOLD, 5.0, "PX4 Hold")
    summary = b.daemon.last_summary
    assert summary is not None and summary["outcome"].startswith("aborted")
    out, ret = summary["legs"]
    assert (out["lambda"], ret["lambda"]) == (0.5, 0.3) and out["released"] is None and ret["payload"] is True
    assert ret["arrived_after_s"] is None and ret["remaining_m"] > 5.0 and ret["time_s"] > 0
    log = read_flight_log(b.daemon.last_log_path)
    events = [str(e) for e in log["event"] if e is not None]
    assert _index(events, "leg.start: return") < _index(events, "lambda changed to 0.3") < _index(events, "aborted")
    assert _index(events, "aborted") < _index(events, "leg.end: return")
