"""The safety core's parts without a vehicle: the state machine, the watchdog's judgement,
bounded calls, and the link's rule that a Hold never goes out on a stale flight mode."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import types
from typing import Any

import pytest
from support import EventLog

from rtdpd import clock as rtdpd_clock
from rtdpd.config import Config
from rtdpd.errors import LinkTimeout
from rtdpd.io.calls import DaemonThreadPool, bounded
from rtdpd.io.link import MavsdkLink, VehicleSnapshot
from rtdpd.service.state import State, StateMachine
from rtdpd.service.watchdog import Beats, Watchdog


def test_state_machine_logs_every_change_and_refuses_what_the_table_does_not_allow() -> None:
    log = EventLog(echo=False)
    seen = []
    sm = StateMachine(log, seen.append)
    sm.bind_to_this_thread()
    assert sm.to(State.IDLE, "ready")
    assert not sm.to(State.TRANSPORT, "skipping take-off and offboard")  # not allowed from idle
    assert sm.state is State.IDLE and log.entries[-1][:2] == ("state.refused", "error")
    assert sm.to(State.TAKEOFF, "mission accepted") and sm.to(State.ABORTED, "pilot abort")
    assert log.entries[-1] == (
        "mission.state",
        "warning",
        {"old": "takeoff", "new": "aborted", "reason": "pilot abort"},
    )
    assert [t.new for t in seen] == [State.IDLE, State.TAKEOFF, State.ABORTED]
    assert sm.to(State.STARTING, "a new mission")  # an ended mission does not block the next


def test_state_changes_only_on_the_owning_thread() -> None:
    log = EventLog(echo=False)
    sm = StateMachine(log)
    sm.bind_to_this_thread()
    result = []
    t = threading.Thread(target=lambda: result.append(sm.to(State.IDLE, "from a worker")))
    t.start()
    t.join()
    assert result == [False] and sm.state is State.CONNECTING
    assert log.entries[-1][0] == "state.wrong_thread"


def test_watchdog_judges_loop_planner_and_sender() -> None:
    wd = Watchdog(0.5, lambda: Beats(False, 0.0, None, None), lambda: True, lambda r: None, EventLog(echo=False))
    now = 100.0
    assert wd.check(Beats(False, 0.0, None, None), now) is None  # not streaming: nothing to guard
    assert wd.check(Beats(True, now - 0.1, None, now - 0.05), now) is None
    assert "set-point loop stalled" in (wd.check(Beats(True, now - 0.7, None, now), now) or "")
    assert "planner stalled" in (wd.check(Beats(True, now, now - 0.6, now), now) or "")
    assert "sender stalled" in (wd.check(Beats(True, now, None, now - 0.8), now) or "")


def test_watchdog_thread_holds_and_fires_once_per_mission() -> None:
    beats = {"b": Beats(True, 0.0, None, None)}  # a loop that never beats
    held, fired = [], threading.Event()
    reasons: list[str] = []

    def fire(reason: str) -> None:
        reasons.append(reason)
        fired.set()

    wd = Watchdog(0.05, lambda: beats["b"], lambda: held.append(1) or True, fire, EventLog(echo=False))
    wd.start()
    try:
        assert fired.wait(5.0)
        fired.clear()
        assert not fired.wait(0.3)  # still stalled, but one firing per mission
        assert len(reasons) == 1 and held == [1]
    finally:
        wd.stop()


async def test_bounded_calls_time_out_and_never_hold_shutdown() -> None:
    pool = DaemonThreadPool(1, "test-pool")
    stuck = threading.Event()
    with pytest.raises(LinkTimeout, match=r"holding on: no answer from the vehicle within 0\.1 s"):
        await bounded(pool, stuck.wait, 30.0, timeout_s=0.1, what="holding on")
    pool.shutdown(wait=True)  # returns although its only worker is still stuck
    stuck.set()
    assert await asyncio.get_running_loop().run_in_executor(DaemonThreadPool(1, "p2"), math.sqrt, 4.0) == 2.0


def _snapshot(**kw: Any) -> VehicleSnapshot:
    base = {"now_s": 10.0, "lost_after_s": 1.5}
    base.update(kw)
    return VehicleSnapshot(**base)


def test_a_mode_heard_before_an_outage_is_not_trusted() -> None:
    sample = types.SimpleNamespace(t_s=9.9)
    fresh = _snapshot(sample=sample, flight_mode="OFFBOARD", mode_t_s=9.5, regained_t_s=8.0)
    assert fresh.alive and fresh.mode_trusted and fresh.in_mode("OFFBOARD")
    stale = _snapshot(sample=sample, flight_mode="OFFBOARD", mode_t_s=9.5, regained_t_s=9.7)
    assert stale.alive and not stale.mode_trusted and not stale.in_mode("OFFBOARD")
    down = _snapshot(sample=types.SimpleNamespace(t_s=5.0), flight_mode="OFFBOARD", mode_t_s=9.9)
    assert not down.alive and not down.mode_trusted


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def monotonic(self) -> float:
        return self.t


def _pv(north: float) -> Any:
    return types.SimpleNamespace(
        position=types.SimpleNamespace(north_m=north, east_m=0.0, down_m=-5.0),
        velocity=types.SimpleNamespace(north_m_s=0.0, east_m_s=0.0, down_m_s=0.0),
    )


async def test_hold_goes_out_only_over_a_fresh_offboard() -> None:
    clock = _Clock()
    with rtdpd_clock.installed(clock.monotonic):
        await _hold_over_fresh_offboard(clock)


async def _hold_over_fresh_offboard(clock: _Clock) -> None:
    link = MavsdkLink(Config().link)
    holds: list[int] = []
    link.action = types.SimpleNamespace(hold=lambda: holds.append(1))
    cache = link.cache
    cache.position_velocity(_pv(0.0))
    cache.flight_mode(types.SimpleNamespace(name="LAND"))
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "not sent: PX4 in LAND"
    cache.flight_mode(types.SimpleNamespace(name="OFFBOARD"))
    # An outage: telemetry stops for 3 s, then resumes; the OFFBOARD heard before is stale.
    clock.t += 3.0
    cache.position_velocity(_pv(1.0))
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "not sent: link down"
    assert holds == []
    clock.t += 0.5
    cache.flight_mode(types.SimpleNamespace(name="OFFBOARD"))  # a heartbeat after the outage
    cache.position_velocity(_pv(1.1))
    # The Hold is sent (the fake does not change the mode; the command's budget ends it).
    link.cfg = dataclasses.replace(link.cfg, command_retry_s=0.5)
    assert await link.hold_if_offboard("test", wait_mode_s=0.0) == "sent"
    assert holds
    link._pool.shutdown(wait=False)


def test_a_command_is_done_only_on_a_heartbeat_heard_after_it() -> None:
    sample = types.SimpleNamespace(t_s=9.9)
    snap = _snapshot(sample=sample, flight_mode="HOLD", mode_t_s=8.0)
    assert snap.in_mode("HOLD") and not snap.reports("HOLD", since_s=8.5)  # cached from before
    assert _snapshot(sample=sample, flight_mode="HOLD", mode_t_s=9.0).reports("HOLD", since_s=8.5)
