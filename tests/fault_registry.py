"""Every fault scenario in one table: the safety core's (``fault_scenarios.py``) and each
hostile-field area's (``faults_<area>.py`` beside it, found by name, so an area adds rows
without touching another's file).

An area module defines ``SCENARIOS: dict[str, Scenario]`` and may define
``SIMULATED_IN_SUITE: dict[str, str]``: scenario name -> the test (``file::name``) that asserts
the same behaviour in simulated time. ``tools/fault_matrix.py`` flies every scenario through the
real MAVSDK; ``tests/test_faults.py`` flies the others and checks that each simulated
stand-in exists, so the suite covers every row without flying all of them in real time.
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
for _name in _areas():
    _module = importlib.import_module(_name)
    _clash = set(_module.SCENARIOS) & set(SCENARIOS)
    if _clash:
        raise RuntimeError(f"{_name}: fault scenario names already taken: {sorted(_clash)}")
    SCENARIOS.update(_module.SCENARIOS)
    SIMULATED_IN_SUITE.update(getattr(_module, "SIMULATED_IN_SUITE", {}))

FLOWN_IN_SUITE = [name for name in SCENARIOS if name not in SIMULATED_IN_SUITE]
