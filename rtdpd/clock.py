"""The daemon's one clock: monotonic seconds, which a simulated clock can replace.

Everything that stamps or times the vehicle's state (the link's cache, the daemon, its
supervision, the test vehicle) reads :func:`now`, so a virtual link and a virtual-time event
loop can fly the daemon in simulated time, many times faster than real time, with the same
code. Threads that pace real hardware (the set-point sender, serial devices) keep
``time.monotonic``: they never run against a simulated vehicle.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator

_source: Callable[[], float] = time.monotonic


def now() -> float:
    """Seconds on the current clock (``time.monotonic`` unless a simulated clock is installed)."""
    return _source()


def simulated() -> bool:
    """True while a simulated clock is installed."""
    return _source is not time.monotonic


@contextlib.contextmanager
def installed(source: Callable[[], float]) -> Iterator[None]:
    """Use ``source`` as the clock inside the block (a test's or the simulator's virtual time)."""
    global _source
    previous, _source = _source, source
    try:
        yield
    finally:
        _source = previous
