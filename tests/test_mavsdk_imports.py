"""The link's old import paths keep working after the split into rtdpd/io/mavsdk/, and importing
them loads no MAVSDK (only connecting or streaming does)."""

from __future__ import annotations

import subprocess
import sys

from rtdpd.config import LinkConfig
from rtdpd.io import discovery, link, link_open, link_policy, vehicle_cache
from rtdpd.io import mavsdk as package
from rtdpd.io.mavsdk import discovery as new_discovery
from rtdpd.io.mavsdk import open_checks, stream
from rtdpd.io.vehicle_link import VehicleLink


def test_old_names_are_the_new_objects() -> None:
    assert link.MavsdkLink is package.MavsdkLink
    assert link.OffboardStream is stream.OffboardStream
    assert link.VehicleSnapshot is vehicle_cache.VehicleSnapshot and link.VehicleCache is vehicle_cache.VehicleCache
    assert link.check_link_free is open_checks.check_link_free
    assert link.OBL_ACTIONS is link_policy.OBL_ACTIONS
    assert link_open.check_link_open is open_checks.check_link_open
    assert link_open.no_autopilot is open_checks.no_autopilot
    assert discovery.Heard is new_discovery.Heard and discovery.LISTEN_S == new_discovery.LISTEN_S
    for module in (link, link_open, discovery, package):
        assert all(hasattr(module, name) for name in module.__all__)


async def test_the_link_is_a_link_policy_and_a_vehicle_link() -> None:
    assert issubclass(link.MavsdkLink, link_policy.LinkPolicy)
    assert not getattr(link.MavsdkLink, "__abstractmethods__", frozenset())
    vehicle: VehicleLink = link.MavsdkLink(LinkConfig())  # mypy --strict checks it has every verb
    missing = [n for n in dir(VehicleLink) if not n.startswith("_") and not hasattr(vehicle, n)]
    assert missing == []
    await vehicle.close()


def test_importing_the_link_loads_no_mavsdk() -> None:
    code = "import sys, rtdpd.io.link, rtdpd.io.mavsdk; print(any(m.split('.')[0] == 'mavsdk' for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
