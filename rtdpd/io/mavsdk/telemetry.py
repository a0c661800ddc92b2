"""MAVSDK's telemetry into the shared :class:`~rtdpd.io.vehicle_cache.VehicleCache`.

Position samples come stamped with PX4's clock from LOCAL_POSITION_NED (:mod:`rtdpd.io.stamps`,
MAVSDK's MavlinkDirect plugin); where that subscription fails, MAVSDK's PositionVelocityNed
(arrival time only). Mode, armed, in-air, position, battery, attitude and wind come from the
Telemetry plugin. MAVSDK calls the callbacks from its own threads.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

from rtdpd.io import stamps
from rtdpd.io.vehicle_cache import VehicleCache
from rtdpd.logtypes import Log

#: The link's bounded call (``MavsdkLink.call``).
Call = Callable[..., Awaitable[Any]]
#: An unsubscribe function of MAVSDK's and the handle to pass it.
Subscription = tuple[Callable[[Any], object], Any]


def drop_user_data(cb: Callable[[Any], None]) -> Callable[[Any, Any], None]:
    """MAVSDK's callbacks take (data, user_data); ours take the data alone."""

    def wrapped(data: Any, _user_data: Any = None) -> None:
        cb(data)

    return wrapped


async def subscribe_cache(
    call: Call, system: Any, tel: Any, cache: VehicleCache, log: Log
) -> tuple[list[Subscription], Callable[[], None] | None]:
    """Subscribe ``cache`` to everything it keeps; returns the subscriptions and the stamped
    samples' unsubscribe (None when MAVSDK's PositionVelocityNed stands in)."""
    subs: list[Subscription] = []
    stamped: Callable[[], None] | None = None
    try:  # samples on PX4's clock; MAVSDK's PositionVelocityNed (arrival time only) where that fails
        stamped = await call(
            stamps.subscribe, system, cache.local_position, cache.reports, what="subscribing to LOCAL_POSITION_NED"
        )
    except Exception as exc:
        log("link.no_autopilot_stamps", level="warning", error=str(exc))
        on_pv = drop_user_data(cache.position_velocity)
        handle = await call(tel.subscribe_position_velocity_ned, on_pv, what="subscribing to telemetry")
        subs.append((tel.unsubscribe_position_velocity_ned, handle))
    for sub, unsub, cb in (
        (tel.subscribe_flight_mode, tel.unsubscribe_flight_mode, cache.flight_mode),
        (tel.subscribe_armed, tel.unsubscribe_armed, cache.armed),
        (tel.subscribe_in_air, tel.unsubscribe_in_air, cache.in_air),
        (tel.subscribe_position, tel.unsubscribe_position, cache.position),
        (tel.subscribe_battery, tel.unsubscribe_battery, cache.battery),
        (tel.subscribe_attitude_euler, tel.unsubscribe_attitude_euler, cache.attitude_euler),
        (tel.subscribe_wind, tel.unsubscribe_wind, cache.wind),
    ):
        handle = await call(sub, drop_user_data(cb), what="subscribing to telemetry")
        subs.append((unsub, handle))
    return subs, stamped


def health_failing(h: Any) -> list[str]:
    """What MAVSDK's Health says is not OK yet (empty: ready to fly)."""
    checks = {
        "local position": h.is_local_position_ok,
        "global position": h.is_global_position_ok,
        "home position": h.is_home_position_ok,
        "armable": h.is_armable,
    }
    return [name for name, ok in checks.items() if not ok]
