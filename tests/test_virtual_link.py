"""The daemon flying the test vehicle in simulated time through the virtual link
(rtdpd.sim.virtual_link): PX4's modes by MAVSDK's names, a whole delivery in a second or two of
wall time, the same summary every time, and the link's verbs under the shared policy."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest
from support import until
from support.bench import Bench

from rtdpd import clock
from rtdpd.errors import LinkError, SimulationError
from rtdpd.io.link_policy import VehicleAction
from rtdpd.io.vehicle_link import SetpointStream
from rtdpd.service.state import State
from rtdpd.sim.vehicle import Mode
from rtdpd.sim.virtual_link import VirtualLink
from rtdpd.sim.virtual_telemetry import flight_mode_name
from rtdpd.sim.virtual_time import run_virtual

pytestmark = pytest.mark.virtual

MAVSDK_NAMES = {
    Mode.MANUAL: "MANUAL", Mode.ALTCTL: "ALTCTL", Mode.POSCTL: "POSCTL", Mode.TAKEOFF: "TAKEOFF",
    Mode.HOLD: "HOLD", Mode.MISSION: "MISSION", Mode.RTL: "RETURN_TO_LAUNCH", Mode.LAND: "LAND",
    Mode.OFFBOARD: "OFFBOARD", Mode.STABILIZED: "STABILIZED", Mode.TERMINATION: "UNKNOWN",
}  # fmt: skip


@pytest.mark.parametrize("mode", list(Mode))
def test_heartbeat_modes_read_as_mavsdk_names_them(mode: Mode) -> None:
    assert flight_mode_name(mode.base_flags, mode.custom_mode) == MAVSDK_NAMES[mode]
    assert flight_mode_name(0, mode.custom_mode) == "UNKNOWN"  # no custom-mode flag: not PX4's modes


def _delivery(tmp: Path, **request: Any) -> tuple[dict[str, Any], list[str], float, Bench]:
    """A mission flown to its end in simulated time: (summary, PX4's modes, simulated seconds, bench);
    PX4's own switch on disarming (back to the last user mode) is left out of the modes."""

    async def fly() -> tuple[dict[str, Any], list[str], float, Bench]:
        loop = asyncio.get_running_loop()
        async with Bench(tmp, overrides={"gripper": {"backend": "virtual"}}, echo=False) as b:
            t0 = loop.time()
            await b.start((80.0, 0.0), lam=0.7, **request)
            await until(lambda: not b.daemon.sm.active and not b.daemon.logging_landing, 300.0, "the mission to end")
            summary = dict(b.daemon.last_summary or {})
            if request.get("land"):
                await until(lambda: not b.vehicle.armed, 30.0, "PX4 to disarm after the landing")
            modes = [c.mode.name for c in b.vehicle.mode_log if not c.reason.startswith("disarmed")]
            return summary, modes, loop.time() - t0, b

    return run_virtual(fly(), start_s=1000.0)


def _comparable(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k != "log_path"}


def test_a_delivery_flies_in_simulated_time_and_the_same_run_gives_the_same_summary(tmp_path: Path) -> None:
    summary, modes, sim_s, bench = _delivery(tmp_path / "a")
    assert summary["outcome"] == "arrived" and summary["arrived"] is True and summary["remaining_m"] < 0.5
    assert modes[:3] == ["TAKEOFF", "HOLD", "OFFBOARD"] and modes[-1] == "HOLD"
    assert 15.0 < sim_s < 60.0 and summary["energy_source"] == "measured"
    assert 0.9 < summary["energy_measured_j"] / summary["energy_predicted_j"] < 1.1
    assert summary["setpoints"]["sends"] > 15 * 20 * 0.9  # 20 Hz through the transport
    assert bench.daemon.state is State.IDLE
    again, modes_again, sim_again, _ = _delivery(tmp_path / "b")
    assert _comparable(again) == _comparable(summary) and modes_again == modes and sim_again == sim_s


def test_a_delivery_with_release_and_return_flies_both_legs(tmp_path: Path) -> None:
    summary, modes, _, bench = _delivery(tmp_path, release_at_goal=True, land=True, **{"return": True})
    legs = summary["legs"]
    assert [leg["leg"] for leg in legs] == ["outbound", "return"], legs
    assert summary["released"] is True and legs[0]["payload"] is True and legs[1]["payload"] is False
    assert all(leg["time_s"] > 5.0 and leg["energy_measured_j"] > 0.0 for leg in legs)
    n, e, _ = bench.vehicle.position_ned
    assert math.hypot(n, e) < 1.5 and modes[-1] != "OFFBOARD" and "LAND" in modes and not bench.vehicle.armed


def test_the_verbs_under_the_shared_policy(tmp_path: Path) -> None:
    """Commands by COMMAND_LONG with their ACKs, parameters both ways, a refusal is final, and the
    stream is switched to OFFBOARD only after it has sent; Hold is left out while PX4 lands."""

    async def main() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with Bench(tmp_path, echo=False) as b:
            link = b.daemon.link
            assert isinstance(link, VirtualLink)
            out["loss_t"] = await link.read_param("COM_OF_LOSS_T", "float", timeout_s=1.0)
            out["obl"] = await link.read_param("COM_OBL_RC_ACT", "int", timeout_s=1.0)
            with pytest.raises(LinkError):
                await link.read_param("NO_SUCH_PARAM", "float", timeout_s=1.0)
            await link.arm()
            await link.takeoff(3.0)
            await until(lambda: b.vehicle.mode is Mode.HOLD, 20.0, "the take-off to end in Hold")
            out["alt"] = -b.vehicle.position_ned[2]
            stream = link.open_stream()
            assert isinstance(stream, SetpointStream)
            stream.post((1.0, 0.0, 0.0), 0.0)
            out["acked_s"] = await link.start_offboard(stream)
            out["sent_before"] = stream.sent
            await until(lambda: b.north() > 2.0, 10.0, "2 m flown on the stream")
            assert b.vehicle.mode is Mode.OFFBOARD
            await link.land()
            stream.silence()
            silenced_s = clock.now()
            # land() returns on PX4's ACK; the cached mode is LAND from the next heartbeat (≤ 1 s)
            await until(lambda: link.snapshot().in_mode("LAND"), 3.0, "a heartbeat reporting LAND")
            out["hold"] = await link.hold_if_offboard("a test", wait_mode_s=2.0)
            out["modes"] = [c.mode.name for c in b.vehicle.mode_log]
            await until(lambda: not b.vehicle.armed, 30.0, "PX4 to land and disarm")
            with pytest.raises(LinkError, match="refused"):
                await link.command("take-off", VehicleAction("takeoff"))  # PX4: not armed
            out["late"] = len(b.vehicle.setpoints_since(silenced_s + 0.05))
        return out

    out = run_virtual(main(), start_s=50.0)
    assert out["loss_t"] == pytest.approx(1.0) and out["obl"] == 4 and abs(out["alt"] - 3.0) < 0.3
    assert out["sent_before"] >= 10  # the policy streams first, as PX4 requires
    assert out["hold"] == "not sent: PX4 in LAND"
    assert out["modes"] == ["TAKEOFF", "HOLD", "OFFBOARD", "LAND"]
    assert out["late"] == 0  # a silenced stream never reaches PX4 again


def test_a_vehicle_that_fails_in_its_step_fails_the_flight_loudly(tmp_path: Path) -> None:
    """A bug in the simulation must not pass for a lost link: stopping the bench raises it."""

    async def main() -> None:
        async with Bench(tmp_path, echo=False) as b:

            def broken(sim_s: float) -> None:
                raise ZeroDivisionError("a bug in the physics")

            b.vehicle.step_to = broken  # type: ignore[method-assign]
            await until(lambda: not b.daemon.link.snapshot().alive, 5.0, "the daemon to lose telemetry")

    with pytest.raises(SimulationError, match="a bug in the physics"):
        run_virtual(main())
