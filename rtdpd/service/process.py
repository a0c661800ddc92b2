"""Process-wide settings of a daemon process: set once by whoever owns the process, not by the daemon.

``rtdpd serve`` and ``rtdpd demo`` own their processes; a test harness owns its own (a virtual-time
loop installs an inline executor instead, so its flights are deterministic).
"""

from __future__ import annotations

import asyncio
import sys

from rtdpd.io.calls import DaemonThreadPool


def configure_process(loop: asyncio.AbstractEventLoop) -> None:
    """Hand the GIL over every millisecond and give the loop an executor of daemon threads.

    MAVSDK's callbacks and the mission worker are Python threads: a 1 ms switch interval (not
    5 ms) keeps the set-point loop from waiting long. ``asyncio.to_thread`` and MAVSDK's asyncio
    wrappers use the default executor; its workers must be daemon threads, or a call that never
    returns would hang shutdown.
    """
    sys.setswitchinterval(0.001)
    loop.set_default_executor(DaemonThreadPool(4, "rtdpd-default"))
