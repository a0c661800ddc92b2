"""The set-point sender on a busy computer (rtdpd.io.realtime, rtdpd.io.link.OffboardStream).

All in simulated time: the sender thread runs for real, but its clock and its waits are the
test's, so nothing here depends on how loaded the machine is.
"""

from __future__ import annotations

import itertools
import os
import threading
from typing import Any

import pytest

from rtdpd.config import Config, config_from_dict
from rtdpd.errors import ConfigError
from rtdpd.io import realtime
from rtdpd.io.link import OffboardStream
from rtdpd.io.realtime import GRACE, SenderClock, SenderSettings, raise_this_thread, sender_settings
from rtdpd.service.watchdog import Beats, Watchdog

PERIOD = 0.05
BOUND = 2.0  # s of real time any wait for the sender thread may take


class SimClock:
    """The sender's clock and its waits: a timed wait advances simulated time at once."""

    def __init__(self) -> None:
        self.now = 100.0
        self.idle = threading.Event()  # the sender waits for a post (nothing left to repeat)

    def __call__(self) -> float:
        return self.now

    def wait(self, cond: threading.Condition, timeout: float | None) -> None:
        if timeout is None:
            self.idle.set()
            cond.wait(0.05)  # real, bounded: a post notifies it at once
        else:
            self.now += timeout


class FakeOffboard:
    def __init__(self, clock: SimClock, fail: int = 0) -> None:
        self.clock = clock
        self.sent: list[tuple[float, float]] = []  # (simulated time, north velocity)
        self.fail = fail
        self.destroyed = False

    def set_velocity_ned(self, sp: Any) -> None:
        if self.fail > 0:
            self.fail -= 1
            raise RuntimeError("serial port busy")
        self.sent.append((self.clock.now, sp.north_m_s))

    def destroy(self) -> None:
        self.destroyed = True


def stream(clock: SimClock, plugin: FakeOffboard, log: Any = None, repeat_for_s: float = 0.5) -> OffboardStream:
    settings = SenderSettings(rate_hz=1.0 / PERIOD, policy="none", nice=19, repeat_for_s=repeat_for_s)
    return OffboardStream(None, sender=settings, plugin=plugin, clock=clock, wait=clock.wait, log=log)


def wait_idle(clock: SimClock) -> None:
    clock.idle.clear()
    assert clock.idle.wait(BOUND), "the sender thread never went idle"


def test_sender_keeps_sending_while_the_loop_is_blocked() -> None:
    clock = SimClock()
    plugin = FakeOffboard(clock)
    s = stream(clock, plugin)
    wait_idle(clock)
    assert plugin.sent == []  # nothing is sent before the mission logic produced a set-point
    s.post((3.0, 0.0, 0.0), 0.0)  # the loop's last post, then it is blocked (no more posts)
    wait_idle(clock)
    times = [t - 100.0 for t, _ in plugin.sent]
    # Fresh at once; the first repeat a grace later, then one every period, for at most
    # repeat_for_s (0.5 s) after the loop's last post.
    assert times[0] == 0.0 and times[1] == pytest.approx(PERIOD * (1 + GRACE))
    assert all(b - a == pytest.approx(PERIOD) for a, b in itertools.pairwise(times[1:]))
    assert times[-1] <= 0.5 < times[-1] + PERIOD
    assert {v for _, v in plugin.sent} == {3.0}  # only what the loop posted, never anything else
    assert s.repeats == len(times) - 1 and s.post_times == [100.0]
    # The loop comes back: its new set-point goes out at once, and the repeats resume.
    clock.now += 5.0
    posted = clock.now
    s.post((1.0, 0.0, 0.0), 0.0)
    wait_idle(clock)
    later = [(round(t - posted, 6), v) for t, v in plugin.sent[len(times) :]]
    assert later[0] == (0.0, 1.0) and {v for _, v in later} == {1.0} and len(later) == len(times)
    s.silence()
    assert s.destroyed.wait(BOUND) and plugin.destroyed


def test_sender_is_silent_for_good_once_silenced() -> None:
    clock = SimClock()
    plugin = FakeOffboard(clock)
    s = stream(clock, plugin)
    s.post((2.0, 0.0, 0.0), 0.0)
    s.silence()  # the mission ends: no repeat, no later post reaches PX4
    assert s.destroyed.wait(BOUND) and plugin.destroyed
    n = len(plugin.sent)
    s.post((5.0, 0.0, 0.0), 0.0)
    assert len(plugin.sent) == n and s.silenced and {v for _, v in plugin.sent} <= {2.0}


def test_a_failed_send_is_counted_and_the_stream_goes_on() -> None:
    clock = SimClock()
    plugin = FakeOffboard(clock, fail=1)
    s = stream(clock, plugin, repeat_for_s=0.2)
    s.post((4.0, 0.0, 0.0), 0.0)
    wait_idle(clock)
    assert s.errors == 1 and s.last_error == "serial port busy"
    assert plugin.sent and plugin.sent[0][0] == pytest.approx(100.0 + PERIOD * (1 + GRACE))
    s.silence()


def test_sender_clock() -> None:
    c = SenderClock(PERIOD, 0.5)
    assert c.wait_s(0.0, fresh=False) is None  # nothing posted yet
    assert c.wait_s(0.0, fresh=True) == 0.0
    c.posted(0.0)
    c.sent(0.0, fresh=True)
    assert c.wait_s(0.0, fresh=False) == pytest.approx(PERIOD * (1 + GRACE))
    c.sent(0.055, fresh=False)
    assert c.wait_s(0.055, fresh=False) == pytest.approx(PERIOD)  # repeating: the full rate
    c.sent(0.455, fresh=False)
    assert c.wait_s(0.455, fresh=False) is None  # 0.505 s after the last post: no more repeats
    assert c.wait_s(0.455, fresh=True) == 0.0  # a fresh one always goes at once


def test_the_watchdog_still_sees_a_blocked_loop_behind_the_repeats() -> None:
    # The sender's repeats keep last_send_s fresh; the loop's own beat still ends the mission.
    wd = Watchdog(0.5, lambda: None, lambda: True, lambda _: None, lambda *a, **k: None)  # type: ignore[arg-type,return-value]
    beats = Beats(streaming=True, loop_s=10.0, planner_busy_since_s=None, last_send_s=10.55)
    assert wd.check(beats, 10.6) == "set-point loop stalled 0.60 s"
    assert wd.check(Beats(True, 10.5, None, 10.55), 10.6) is None


def test_priority_real_time_when_allowed(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int, int]] = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, pol, p: calls.append((pid, pol, p.sched_priority)))
    got = raise_this_thread(SenderSettings(policy="fifo", priority=30))
    assert got == realtime.Priority("SCHED_FIFO 30") and calls == [(0, os.SCHED_FIFO, 30)]  # 0: this thread


def test_priority_falls_back_to_nice_with_the_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: Any) -> None:
        raise PermissionError(1, "Operation not permitted")

    niced: list[tuple[int, int]] = []
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_getscheduler", lambda pid: os.SCHED_OTHER)
    monkeypatch.setattr(os, "getpriority", lambda which, who: 0)
    monkeypatch.setattr(os, "setpriority", lambda which, who, n: niced.append((who, n)))
    got = raise_this_thread(SenderSettings(policy="rr", priority=20, nice=-5))
    assert got.got == "nice -5" and niced == [(threading.get_native_id(), -5)]
    assert got.refused is not None and "SCHED_RR 20 refused (Operation not permitted" in got.refused
    # Nice refused as well: the thread stays as it was, and both reasons are given.
    monkeypatch.setattr(os, "setpriority", refuse)
    got = raise_this_thread(SenderSettings(policy="rr", priority=20, nice=-5))
    assert got.got == "nice 0" and got.refused is not None and "nice -5 refused" in got.refused
    # Already at the unit's Nice=-10: never made worse by a milder fallback.
    monkeypatch.setattr(os, "getpriority", lambda which, who: -10)
    assert raise_this_thread(SenderSettings(policy="none", nice=-5)) == realtime.Priority("nice -10")
    # The unit's process-wide SCHED_RR 10, inherited: kept when the raise to 20 is refused.
    monkeypatch.setattr(os, "sched_getscheduler", lambda pid: os.SCHED_RR)
    monkeypatch.setattr(os, "sched_getparam", lambda pid: os.sched_param(10))
    got = raise_this_thread(SenderSettings(policy="rr", priority=20))
    assert got.got == "SCHED_RR 10 (inherited)" and got.refused is not None and "SCHED_RR 20 refused" in got.refused


def test_the_refusal_is_logged_once_as_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    refused = realtime.Priority("nice 0", "SCHED_RR 20 refused (x)")
    monkeypatch.setattr("rtdpd.io.mavsdk.stream.raise_this_thread", lambda s: refused)
    logged: list[tuple[str, dict[str, Any]]] = []
    clock = SimClock()
    s = stream(clock, FakeOffboard(clock), log=lambda event, **kw: logged.append((event, kw)))
    s.post((1.0, 0.0, 0.0), 0.0)
    wait_idle(clock)
    s.silence()
    warning = {"level": "warning", "priority": "nice 0", "refused": "SCHED_RR 20 refused (x)"}
    assert logged == [("setpoints.sender", warning)]


def test_settings_from_config() -> None:
    cfg = config_from_dict({"service": {"setpoint_rate_hz": 25, "setpoint_sched_policy": "fifo",
                                        "setpoint_sched_priority": 10, "watchdog_s": 0.8}})  # fmt: skip
    s = sender_settings(cfg)
    assert (s.period_s, s.policy, s.priority, s.repeat_for_s) == (0.04, "fifo", 10, 0.8)
    assert sender_settings(Config()).policy == "rr"
    for bad in ({"setpoint_sched_policy": "deadline"}, {"setpoint_sched_priority": 0}, {"setpoint_nice": -21}):
        with pytest.raises(ConfigError):
            config_from_dict({"service": bad})
