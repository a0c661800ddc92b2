"""The MAVSDK side of the vehicle link, one job per module.

* :mod:`.link` — :class:`MavsdkLink`: connection, health, the link policy's primitives
  (:mod:`rtdpd.io.link_policy` holds the policy itself, shared with the virtual link);
* :mod:`.discovery` — which autopilot on the link is flown, and naming the others;
* :mod:`.telemetry` — MAVSDK's telemetry into the shared :class:`~rtdpd.io.vehicle_cache.VehicleCache`;
* :mod:`.stream` — :class:`OffboardStream`, one mission's set-point stream and its sender thread;
* :mod:`.status_texts` — :class:`StatusTexts`, STATUSTEXT to the ground station;
* :mod:`.battery` — BATTERY_STATUS for the ``mavlink`` power backend;
* :mod:`.open_checks` — the link's device or port checked before MAVSDK gets it.

MAVSDK itself is imported only when a link connects or a stream starts.
"""

from rtdpd.io.mavsdk.battery import BatterySource
from rtdpd.io.mavsdk.discovery import LISTEN_S, WATCH_S, Discovery, Heard
from rtdpd.io.mavsdk.link import MavsdkLink
from rtdpd.io.mavsdk.open_checks import check_link_free, check_link_open, no_autopilot, open_failed, port_in_use
from rtdpd.io.mavsdk.status_texts import StatusTexts
from rtdpd.io.mavsdk.stream import OffboardStream

__all__ = [
    "LISTEN_S",
    "WATCH_S",
    "BatterySource",
    "Discovery",
    "Heard",
    "MavsdkLink",
    "OffboardStream",
    "StatusTexts",
    "check_link_free",
    "check_link_open",
    "no_autopilot",
    "open_failed",
    "port_in_use",
]
