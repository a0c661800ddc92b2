"""``rtdpd status`` and the journal on the test vehicle and the real MAVSDK (issue 17, item 4):
PX4 landing on its own (a failsafe's or a pilot's Land) while the daemon is idle is named, not
"idle: ready"; the journal says when it is down; the vehicle is identified; PX4's parameters
are logged as set. No mission flies: the vehicle starts hovering in Hold, as after a take-off."""

from __future__ import annotations

from pathlib import Path

from fault_scenarios import Bench
from support import until
from support.bench import simulated_time

from rtdpd.service.status_text import format_status
from rtdpd.sim.vehicle import Mode


@simulated_time
async def test_px4s_own_landing_is_named_while_idle_and_the_journal_says_landed(tmp_path: Path) -> None:
    b = Bench(tmp_path, vehicle_setup=lambda v: v.hover((0.0, 0.0, -2.0), Mode.HOLD))
    async with b:
        status = b.daemon.status()
        assert (status["state"], status["phase"], status["in_air"]) == ("idle", "idle", True), status  # PX4 holds
        assert b.vehicle.mode_change_from_gcs(Mode.LAND) == 0  # MAV_RESULT_ACCEPTED: a pilot's (or failsafe's) Land
        await until(lambda: b.daemon.status()["phase"] != "idle" or not b.vehicle.armed, 10.0, "PX4's Land heard")
        landing = b.daemon.status()
        assert landing["phase"] == "PX4 landing (failsafe or pilot)", landing
        assert format_status(landing).splitlines()[0] == "PX4 landing (failsafe or pilot) — daemon idle: ready"
        await until(lambda: bool(b.log.named("vehicle.landed")), 30.0, "the journal's landed line")
        (landed,) = b.log.named("vehicle.landed")
        assert landed["state"] == "idle" and landed["log_path"] is None  # no mission flew: no flight log to name
        await until(lambda: b.daemon.status()["phase"] == "idle", 10.0, "idle once PX4 is down")
        await until(lambda: bool(b.log.named("vehicle.identified")), 10.0, "the vehicle's line")
        (ident,) = b.log.named("vehicle.identified")
        assert (ident["firmware"], ident["autopilot"]) == ("v1.15.4", "PX4"), ident
        assert b.daemon.status()["vehicle"]["firmware"] == "v1.15.4"
        (gains,) = b.log.named("link.px4_gains")
        assert gains["MPC_XY_VEL_P_ACC"] == b.cfg.px4.MPC_XY_VEL_P_ACC == 1.8  # not 1.7999999523162842
        assert not b.log.named("link.regained")
    assert b.log.tracebacks == 0
