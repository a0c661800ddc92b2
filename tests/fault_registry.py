"""Every fault scenario in one table: the safety core's (``fault_scenarios.py``) and each
hostile-field area's (``faults_<area>.py`` beside it, found by name, so an area adds rows
without touching another's file).

An area module defines ``SCENARIOS: dict[str, Scenario]`` and may define
``SIMULATED_IN_SUITE: dict[str, str]``: scenario name -> the test (``file::name``) that asserts
the same behaviour in simulated time, and ``REALTIME_ONLY``: rows that cannot fly on the virtual
link (another process, the control socket, the watchdog thread). ``tests/test_faults.py`` flies
the others in simulated time (the same scenario code on rtdpd.sim.virtual_time's loop), the
real-time-only ones through the real MAVSDK, and checks that each stand-in exists;
``tools/fault_matrix.py`` flies every scenario, virtual where the row allows (``--realtime``:
all through the real MAVSDK).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import fault_scenarios
from fault_scenarios import Scenario

_HERE = Path(__file__).resolve().parent


def _areas() -> list[str]:
    return sorted(p.stem for p in _HERE.glob("faults_*.py"))


SCENARIOS: dict[str, Scenario] = dict(fault_scenarios.SCENARIOS)
SIMULATED_IN_SUITE: dict[str, str] = {}
REALTIME_ONLY: set[str] = set(fault_scenarios.REALTIME_ONLY)
for _name in _areas():
    _module = importlib.import_module(_name)
    _clash = set(_module.SCENARIOS) & set(SCENARIOS)
    if _clash:
        raise RuntimeError(f"{_name}: fault scenario names already taken: {sorted(_clash)}")
    SCENARIOS.update(_module.SCENARIOS)
    SIMULATED_IN_SUITE.update(getattr(_module, "SIMULATED_IN_SUITE", {}))
    REALTIME_ONLY.update(getattr(_module, "REALTIME_ONLY", ()))

FLOWN_IN_SUITE = [name for name in SCENARIOS if name not in SIMULATED_IN_SUITE]
#: the suite's rows in simulated time, and the few through the real MAVSDK in real time
FLOWN_VIRTUAL = [name for name in FLOWN_IN_SUITE if name not in REALTIME_ONLY]
FLOWN_REALTIME = [name for name in FLOWN_IN_SUITE if name in REALTIME_ONLY]
