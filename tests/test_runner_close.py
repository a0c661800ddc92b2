"""SIGTERM during a mission: ``close()`` ends it within its budget, and the summary is written
(the run's, the status's, the flight log's summary file) and in the journal — even when PX4
never answers the Hold (regression: the end task was not awaited and its waits exceeded the budget)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from runner_fakes import FakeStream, daemon

from rtdpd import clock
from rtdpd.config import Config, replace_in
from rtdpd.service.state import State
from rtdpd.service.summary import MissionRequest, MissionRun


def _flying(tmp: Path, *, hold_hangs: bool) -> tuple:
    cfg = replace_in(Config(), "service", log_dir=str(tmp))
    d, link, events = daemon(cfg)
    link.place(5.0, 0.0)
    link.flight_mode = "OFFBOARD"
    link.hold_hangs = hold_hangs
    run = MissionRun(MissionRequest(0.5, (50.0, 0.0)))
    d.run = run
    d._open_log(run)
    run.stream = FakeStream()
    d.sm.to(State.STARTING, "first set-point sent")
    run.offboard_acked_s = run.transport_s = clock.now()
    d.sm.to(State.TRANSPORT, "offboard started")

    async def plan_runner() -> None:  # the flight, until it is cancelled
        await asyncio.Event().wait()

    d._fly_task = asyncio.create_task(plan_runner())
    return d, link, events, run


async def _close_and_check(tmp: Path, hold_hangs: bool) -> None:
    d, link, events, run = _flying(tmp, hold_hangs=hold_hangs)
    t0 = asyncio.get_running_loop().time()
    await d.close()
    took = asyncio.get_running_loop().time() - t0
    assert took <= 2.0, f"close took {took:.2f} s (budget 1.8 s)"
    assert link.holds == ["daemon stopping"]  # Hold was asked where the mission flew
    assert d.state is State.ABORTED and run.outcome == "aborted: daemon stopping"
    assert d.last_summary is not None and d.last_summary["outcome"] == "aborted: daemon stopping"
    assert [kw["outcome"] for kw in events.named("mission.summary")] == ["aborted: daemon stopping"]
    assert d._fly_task is not None and d._fly_task.done()
    assert run.stream.silenced and link.closed
    files = sorted(tmp.glob("*.json"))
    assert len(files) == 1, sorted(p.name for p in tmp.iterdir())
    assert json.loads(files[0].read_text())["outcome"] == "aborted: daemon stopping"


def test_close_writes_the_summary_when_hold_is_never_answered(tmp_path: Path) -> None:
    asyncio.run(_close_and_check(tmp_path, hold_hangs=True))


def test_close_writes_the_summary_when_hold_is_answered(tmp_path: Path) -> None:
    asyncio.run(_close_and_check(tmp_path, hold_hangs=False))


def test_close_without_a_mission_closes_the_link(tmp_path: Path) -> None:
    async def go() -> None:
        d, link, events = daemon()
        await d.close()
        assert link.closed and d.last_summary is None and not events.named("mission.summary")

    asyncio.run(go())
