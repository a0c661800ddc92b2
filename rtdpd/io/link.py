"""The vehicle link's old import path: MAVSDK's link lives in :mod:`rtdpd.io.mavsdk`, the policy in
:mod:`rtdpd.io.link_policy`, the cache in :mod:`rtdpd.io.vehicle_cache`; these names stay importable here."""

from rtdpd.io.link_policy import FINAL_RESULTS, OBL_ACTIONS, LinkPolicy, VehicleAction
from rtdpd.io.mavsdk.battery import BatterySource
from rtdpd.io.mavsdk.link import MavsdkLink
from rtdpd.io.mavsdk.open_checks import check_link_free
from rtdpd.io.mavsdk.status_texts import StatusTexts
from rtdpd.io.mavsdk.stream import OffboardStream
from rtdpd.io.mavsdk.telemetry import drop_user_data
from rtdpd.io.vehicle_cache import ATTITUDE_FRESH_S, WIND_FRESH_S, VehicleCache, VehicleSnapshot

__all__ = [
    "ATTITUDE_FRESH_S",
    "FINAL_RESULTS",
    "OBL_ACTIONS",
    "WIND_FRESH_S",
    "BatterySource",
    "LinkPolicy",
    "MavsdkLink",
    "OffboardStream",
    "StatusTexts",
    "VehicleAction",
    "VehicleCache",
    "VehicleSnapshot",
    "check_link_free",
    "drop_user_data",
]
