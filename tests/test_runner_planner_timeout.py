"""A planner that does not answer is reported as the planner timing out (how long, which call),
not as "no answer from the vehicle within 10 s" (regression: the first plan went through the
link's ``bounded``, whose timeout names the vehicle)."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from pathlib import Path

import pytest
from runner_fakes import daemon

from rtdpd.config import Config, replace_in
from rtdpd.planner import Planner
from rtdpd.service.summary import MissionRequest


def test_a_mission_whose_first_plan_hangs_says_the_planner_timed_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with contextlib.suppress(ImportError):  # main's daemon had no such bound: it waits its 10 s there
        import rtdpd.service.plan_requests as plan_requests

        monkeypatch.setattr(plan_requests, "LEG_BUILD_TIMEOUT_S", 0.3)
    release = threading.Event()

    async def go() -> None:
        d, link, events = daemon(replace_in(Config(), "service", log_dir=str(tmp_path)))
        link.place(0.0, 0.0)
        d._planner = Planner.from_config(d.cfg)
        monkeypatch.setattr(Planner, "replan", lambda *a, **k: release.wait(30.0))  # frozen: on the class
        d.start_mission(MissionRequest(0.5, (40.0, 0.0)))
        try:
            async with asyncio.timeout(15.0):
                while not events.named("mission.summary"):
                    await asyncio.sleep(0.02)
        finally:
            release.set()
        failed = events.named("mission.failed")
        assert len(failed) == 1, events
        error = failed[0]["error"]
        assert "no answer from the vehicle" not in error
        assert "planner timed out" in error and "first plan" in error and "0.3 s" in error, error
        assert d.last_summary is not None and "planner timed out" in d.last_summary["outcome"]
        assert link.holds  # the mission ended safe (Hold where it is ours)
        await d.close()

    asyncio.run(go())


def test_plan_bounded_is_a_timeout_error_naming_the_call() -> None:
    from rtdpd.service.planner_calls import MissionFailed, PlannerTimeout, plan_bounded

    async def go() -> None:
        expected = r"the planner timed out: sweep \(test\) took more than 0.05 s"
        with pytest.raises(PlannerTimeout, match=expected) as info:
            await plan_bounded(None, threading.Event().wait, 0.5, timeout_s=0.05, what="sweep (test)")
        assert isinstance(info.value, TimeoutError) and isinstance(info.value, MissionFailed)
        assert isinstance(info.value.__cause__, TimeoutError)

    asyncio.run(go())
