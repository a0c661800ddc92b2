"""The set-point sender's share of a busy computer: its thread's priority and its clock.

Every Python thread of the daemon needs the GIL, so a thread preempted while it holds the GIL
stalls all the others, the set-point sender included, however high the sender's own priority:
with 4 CPU-bound processes on 2 cores a real-time sender alone still saw gaps of 0.4 s. So the
systemd unit runs the whole daemon ``SCHED_RR`` (``CPUSchedulingPolicy=rr``, priority 10) and
the sender thread raises itself above the rest: :func:`raise_this_thread` asks the kernel for
``service.setpoint_sched_policy`` at ``service.setpoint_sched_priority`` for the calling thread
alone (within the unit's ``LimitRTPRIO``) and, where that is refused (no ``CAP_SYS_NICE``,
``RLIMIT_RTPRIO`` too low, a seccomp filter or ``RestrictRealtime=``), keeps the policy it
inherited or takes ``service.setpoint_nice``, saying why.

:class:`SenderClock` is when the thread sends: a new set-point from the mission logic at once;
without one, the newest set-point again one period after the last send, so a loop held up by
GIL-heavy work (a table build, a replan, logging) does not leave a gap in the stream. It never
invents a set-point: it repeats only what the loop posted, and only for ``repeat_for_s`` after
the loop's last post (the watchdog's bound: beyond it the watchdog ends the mission anyway).
MAVSDK itself re-sends the last set-point at 20 Hz for as long as the plugin lives, so the
repeat changes nothing PX4 could not already see; it only keeps the daemon's own sends on time.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

from rtdpd.config import Config

#: Policies by their config name (``service.setpoint_sched_policy``).
POLICIES = {"rr": "SCHED_RR", "fifo": "SCHED_FIFO", "none": ""}


@dataclass(frozen=True)
class SenderSettings:
    """What the sender thread asks for: its rate, its policy and priority, its fallback nice."""

    rate_hz: float = 20.0
    policy: str = "rr"  # rr, fifo or none (leave the thread as created)
    priority: int = 20  # 1..99, for rr and fifo
    nice: int = -10  # the fallback: this nice value for the thread when no real-time policy is allowed
    repeat_for_s: float = 0.5  # repeat the newest set-point at most this long after the loop's last post

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def sender_settings(cfg: Config) -> SenderSettings:
    """The sender's settings from ``service.*``; it repeats for at most the watchdog's bound."""
    svc = cfg.service
    return SenderSettings(
        rate_hz=svc.setpoint_rate_hz,
        policy=svc.setpoint_sched_policy,
        priority=svc.setpoint_sched_priority,
        nice=svc.setpoint_nice,
        repeat_for_s=svc.watchdog_s,
    )


@dataclass(frozen=True)
class Priority:
    """What the thread got, and why not more (None: it got what it asked for)."""

    got: str
    refused: str | None = None


def raise_this_thread(settings: SenderSettings) -> Priority:
    """Give the calling thread ``settings``' real-time policy, else its nice value; say what it got."""
    name = POLICIES.get(settings.policy, "")
    why: str | None = None
    if name:
        policy = getattr(os, name, None)
        if policy is None or not hasattr(os, "sched_setscheduler"):
            why = f"{name} is not available on this system"
        else:
            try:
                # pid 0 is the calling thread alone (Linux schedules threads, not processes).
                os.sched_setscheduler(0, policy, os.sched_param(settings.priority))
            except OSError as exc:
                why = f"{name} {settings.priority} refused ({exc.strerror or exc}; needs CAP_SYS_NICE or LimitRTPRIO)"
            else:
                return Priority(f"{name} {settings.priority}")
    return _nice_fallback(settings.nice, why)


def _nice_fallback(nice: int, why: str | None) -> Priority:
    inherited = _real_time_now()
    if inherited is not None:  # the unit's process-wide policy: nice means nothing to it
        return Priority(inherited, why)
    tid = threading.get_native_id()
    try:
        current = os.getpriority(os.PRIO_PROCESS, tid)
    except OSError as exc:
        return Priority("unchanged", _joined(why, f"nice unreadable ({exc.strerror or exc})"))
    if current <= nice:  # already as favoured (the unit's Nice=), never made worse
        return Priority(f"nice {current}", why)
    try:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError as exc:
        return Priority(f"nice {current}", _joined(why, f"nice {nice} refused ({exc.strerror or exc})"))
    return Priority(f"nice {nice}", why)


def _real_time_now() -> str | None:
    """This thread's real-time policy and priority, if it has one (inherited from the process)."""
    try:
        policy = os.sched_getscheduler(0)
        prio = os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return None
    names = {getattr(os, n): n for n in ("SCHED_RR", "SCHED_FIFO") if hasattr(os, n)}
    return f"{names[policy]} {prio} (inherited)" if policy in names else None


def _joined(a: str | None, b: str) -> str:
    return b if a is None else f"{a}; {b}"


#: A repeat waits this fraction of a period beyond the loop's due post, so that a loop a few
#: milliseconds late (its ordinary jitter) is not answered by a repeat and its post right after.
GRACE = 0.1


class SenderClock:
    """When the sender thread sends next (all times monotonic seconds, from the caller's clock).

    After a fresh set-point the next send is due ``period_s × (1 + GRACE)`` later; after a repeat,
    one period later (the loop is late: keep the rate)."""

    def __init__(self, period_s: float, repeat_for_s: float) -> None:
        self.period_s = period_s
        self.repeat_for_s = repeat_for_s
        self.last_send_s: float | None = None
        self.last_post_s: float | None = None
        self._repeating = False

    def posted(self, now_s: float) -> None:
        self.last_post_s = now_s

    def sent(self, now_s: float, fresh: bool = True) -> None:
        self.last_send_s = now_s
        self._repeating = not fresh

    def wait_s(self, now_s: float, fresh: bool) -> float | None:
        """Seconds until the next send (≤ 0: now); None: nothing to send until the loop posts."""
        if fresh:
            return 0.0
        if self.last_send_s is None or self.last_post_s is None:
            return None
        due = self.last_send_s + self.period_s * (1.0 if self._repeating else 1.0 + GRACE)
        if due - self.last_post_s > self.repeat_for_s:
            return None  # the loop has been silent too long: repeat nothing more
        return due - now_s
