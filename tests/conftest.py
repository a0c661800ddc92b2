"""Shared fixtures (the default configuration and its planner) and the test tiers.

Every test gets exactly one tier marker here, by what it is marked with or which file it is in,
so nobody has to remember one:

* ``sitl``: against a real PX4 SITL (``px4_sitl``; skipped without ``RTDPD_PX4_URL``);
* ``e2e``: whole flights through the real MAVSDK and the MAVLink test vehicle in real time
  (marked ``realtime`` or ``e2e``: the slow tier, kept few);
* ``virtual``: the daemon flying the test vehicle in simulated time (rtdpd.sim.virtual_*);
* ``sim``: closed-loop flights of the 6-DOF simulator without the daemon (rtdpd.sim.run,
  rtdpd.sim.delivery, the calibration's simulated logs), in simulated time;
* ``fuzz``: the whole fuzz sweeps (a sample of each stays in ``unit``);
* ``unit``: everything else (fast, no flight): ``pytest -m unit``.
"""

from __future__ import annotations

import pytest

from rtdpd.config import Config
from rtdpd.paper import paper_config
from rtdpd.planner import Environment, Planner, environment_from_config

#: files whose every test is of one tier (beside the markers a test carries itself)
TIER_BY_FILE = {
    "test_px4_sitl.py": "sitl",
    # closed-loop simulator flights, file by file (test_envelope.py marks its own with pytest.mark.sim)
    "test_sim.py": "sim",
    "test_limits.py": "sim",
    "test_px4_control.py": "sim",
    "test_plan_delivery.py": "sim",
    "test_cli_delivery.py": "sim",
    "test_calibrate_checks.py": "sim",
}

#: the marker a test carries -> its tier, first match wins
TIER_BY_MARKER = (
    ("sitl", "sitl"), ("px4_sitl", "sitl"), ("e2e", "e2e"), ("realtime", "e2e"), ("virtual", "virtual"),
    ("sim", "sim"), ("fuzz", "fuzz"),
)  # fmt: skip


def tier_of(item: pytest.Item) -> str:
    """The one tier of a collected test."""
    by_file = TIER_BY_FILE.get(item.path.name)
    if by_file is not None:
        return by_file
    carried = {m.name for m in item.iter_markers()}
    return next((tier for marker, tier in TIER_BY_MARKER if marker in carried), "unit")


#: the order tests run in: the long real-time flights first, so that two xdist workers finish
#: together instead of one flying the last of them alone (each tier keeps its own order)
RUN_ORDER = {"e2e": 0, "sitl": 1, "virtual": 2, "sim": 3, "fuzz": 4, "unit": 5}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    tiers = {}
    for item in items:
        tier = tiers[item.nodeid] = tier_of(item)
        if tier not in {m.name for m in item.iter_markers()}:
            item.add_marker(getattr(pytest.mark, tier))
    items.sort(key=lambda item: RUN_ORDER[tiers[item.nodeid]])  # stable: files keep their order


@pytest.fixture(scope="session")
def cfg() -> Config:
    return paper_config()  # the paper's set-up (Section 3.7: the weightless cube with its drag)


@pytest.fixture(scope="session")
def planner(cfg: Config) -> Planner:
    return Planner.from_config(cfg)


@pytest.fixture(scope="session")
def env(cfg: Config) -> Environment:
    return environment_from_config(cfg)
