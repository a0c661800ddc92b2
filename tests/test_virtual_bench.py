"""The bench in simulated time: a test written as ``async def`` runs on the virtual-time loop with
``@simulated_time``, and the CLI over the control socket works there too (the loop follows the
wall clock while the CLI's thread waits on it)."""

from __future__ import annotations

import asyncio
from pathlib import Path

from support import until
from support.bench import Bench, simulated_time

from rtdpd.service.state import State
from rtdpd.sim.virtual_time import VirtualTimeLoop


@simulated_time
async def test_a_mission_started_and_aborted_through_the_cli_in_simulated_time(tmp_path: Path) -> None:
    loop = asyncio.get_running_loop()
    assert isinstance(loop, VirtualTimeLoop)
    async with Bench(tmp_path, echo=False) as b:
        assert b.virtual
        assert await b.cli("mission", "start", "--lambda", "0.5", "--goal", "60,0", "--takeoff") == 0
        await until(lambda: b.daemon.state is State.TRANSPORT, 30.0, "the transport")
        await until(lambda: b.north() > 20.0, 30.0, "20 m flown")
        assert await b.cli("mission", "abort") == 0
        await until(lambda: not b.daemon.sm.active, 10.0, "the abort")
        assert b.daemon.state is State.ABORTED and "abort" in b.daemon.reason
        assert b.vehicle.mode.name == "HOLD"
        assert await b.cli("status") == 0
