"""Flight steps for the opt-in PX4 SITL tests (tests/test_px4_sitl.py), bounded everywhere.

Every await on the vehicle goes through :func:`call` or :func:`poll`, so a silent autopilot
fails the test with a message instead of hanging it, and :func:`brought_down` lands the
vehicle whatever happened inside it (a failed assertion included), waiting a bounded time
until PX4 has disarmed on the ground.

The shared steps of tests/vehicle_flows.py are for the test vehicle, whose calls answer at
once; a real PX4 needs these bounds.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from support import wait_for

from rtdpd.mission.arrival import arrival

T = TypeVar("T")

#: One MAVSDK call. MAVSDK retries a command itself (3 tries of 0.5 s for COMMAND_LONG) and a
#: parameter read/write for about 3 s; 5 s leaves room without letting a dead link hang a test.
CALL_S = 5.0
#: Landing from 10 m: PX4's LAND descends at MPC_LAND_SPEED (0.7 m/s) below MPC_LAND_ALT2 and
#: disarms COM_DISARM_LAND (2 s) after touching down; ~26 s were seen on this SITL (notes), so
#: 90 s is a wide bound.
LAND_S = 90.0


async def call(aw: Awaitable[T], what: str, timeout_s: float = CALL_S) -> T:
    """Await ``aw`` for at most ``timeout_s``; a timeout fails the test naming ``what``."""
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except TimeoutError:
        raise AssertionError(f"{what}: no answer within {timeout_s:g} s") from None


async def poll(check: Callable[[], Awaitable[bool]], timeout_s: float, what: str, period_s: float = 0.1) -> float:
    """``wait_for`` with each call bounded by ``CALL_S`` too: PX4 SITL may stop answering."""
    return await wait_for(check, timeout_s, what, period_s, call_s=CALL_S)


@dataclass
class Drone:
    system: Any
    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    param: ParamAsync

    async def pv(self) -> Any:
        return await call(self.telemetry.position_velocity_ned(), "position/velocity (NED)")

    async def mode(self) -> FlightMode:
        return await call(self.telemetry.flight_mode(), "flight mode")

    async def armed(self) -> bool:
        return bool(await call(self.telemetry.armed(), "armed state"))

    async def in_air(self) -> bool:
        return bool(await call(self.telemetry.in_air(), "in-air state"))

    async def velocity(self, vn: float, ve: float, vd: float, yaw_deg: float = 0.0) -> None:
        await call(self.offboard.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw_deg)), "velocity set-point")


@contextlib.asynccontextmanager
async def connect(url: str, timeout_s: float = 30.0) -> AsyncIterator[Drone]:
    """A MAVSDK companion-computer client on ``url`` and the first autopilot there. Leaving
    the block destroys the client, which frees the UDP port for the next one (the daemon)."""
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as mavsdk:
        await call(mavsdk.add_any_connection(url), f"opening {url}")
        system = await call(mavsdk.first_autopilot(timeout_s=timeout_s), f"an autopilot on {url}", timeout_s + 5.0)
        assert system is not None, f"no autopilot on {url} within {timeout_s:g} s"
        drone = Drone(system, TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), ParamAsync(system))
        # Until PX4's first HEARTBEAT and EXTENDED_SYS_STATE reach the plugin, MAVSDK answers
        # defaults (disarmed, not in the air): a vehicle that is landing would look landed.
        await poll(lambda: _state_known(drone), 10.0, "PX4's landed state and flight mode")
        yield drone


async def _state_known(drone: Drone) -> bool:
    landed = await call(drone.telemetry.landed_state(), "landed state")
    return landed is not LandedState.UNKNOWN and await drone.mode() is not FlightMode.UNKNOWN


async def wait_healthy(drone: Drone, timeout_s: float) -> float:
    async def ok() -> bool:
        h = await drone.telemetry.health()
        return bool(h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

    return await poll(ok, timeout_s, "health: local/global/home position and armable", period_s=0.5)


async def ensure_param_int(drone: Drone, name: str, value: int) -> None:
    """Set an INT32 parameter unless it already has ``value``, and read it back."""
    if await call(drone.param.get_param_int(name), f"reading {name}") != value:
        await call(drone.param.set_param_int(name, value), f"setting {name} to {value}")
    got = await call(drone.param.get_param_int(name), f"reading {name} back")
    assert got == value, f"PX4 kept {name} = {got} after setting {value}"


async def on_ground_disarmed(drone: Drone) -> bool:
    return not await drone.armed() and not await drone.in_air()


async def land_if_airborne(drone: Drone, timeout_s: float = LAND_S) -> bool:
    """Command Land (retried until PX4 reports LAND) if the vehicle is armed or in the air and wait,
    bounded, until it has disarmed on the ground. Returns whether a landing was needed."""
    if await on_ground_disarmed(drone):
        return False
    deadline = time.monotonic() + timeout_s
    while await drone.mode() is not FlightMode.LAND and await drone.in_air():
        if time.monotonic() > deadline:
            raise AssertionError(f"PX4 did not enter LAND within {timeout_s:g} s")
        with contextlib.suppress(Exception):  # a refusal or a lost ack: try again
            await call(drone.action.land(), "land")
        await asyncio.sleep(0.5)
    if not await drone.in_air() and await drone.armed():
        # Armed on the ground (e.g. a failed take-off): PX4 auto-disarms after COM_DISARM_PRFLT;
        # do not wait for that.
        with contextlib.suppress(Exception):
            await call(drone.action.disarm(), "disarm")
    await poll(lambda: on_ground_disarmed(drone), max(1.0, deadline - time.monotonic()), "landed and disarmed", 0.5)
    return True


@contextlib.asynccontextmanager
async def brought_down(drone: Drone) -> AsyncIterator[None]:
    """Whatever happens inside, the vehicle ends on the ground, disarmed (bounded)."""
    try:
        yield
    finally:
        await land_if_airborne(drone)


async def arm_and_takeoff(drone: Drone, altitude_m: float, timeout_s: float = 60.0) -> None:
    await call(drone.action.set_takeoff_altitude(altitude_m), "set take-off altitude")
    await call(drone.action.arm(), "arm")
    await poll(drone.armed, 5.0, "armed")
    await call(drone.action.takeoff(), "take-off")

    async def up() -> bool:
        # Height above home, not -down: PX4's local origin is not on the ground (SIH: down is
        # about +2 m before take-off).
        pos = await call(drone.telemetry.position(), "position")
        return pos.relative_altitude_m > altitude_m - 0.5 and await drone.mode() is FlightMode.HOLD

    await poll(up, timeout_s, f"take-off to {altitude_m:g} m and Hold")


async def start_offboard(drone: Drone) -> None:
    await drone.velocity(0.0, 0.0, 0.0)
    await call(drone.offboard.start(), "offboard start")
    await poll(lambda: mode_is(drone, FlightMode.OFFBOARD), 5.0, "OFFBOARD in the heartbeat")


async def mode_is(drone: Drone, mode: FlightMode) -> bool:
    return await drone.mode() is mode


@dataclass(frozen=True)
class Row:
    t_s: float
    sp_vn: float
    north_m: float
    east_m: float
    down_m: float
    vn: float
    ve: float
    vd: float


async def fly_velocity(
    drone: Drone,
    segments: list[tuple[float, float]],
    *,
    hold_altitude_kp: float = 0.5,
    rate_hz: float = 20.0,
) -> list[Row]:
    """Velocity-only set-points north (``(vn, seconds)`` segments), east 0, altitude held with
    position feedback on down (pure velocity set-points drift in height: notes). Returns what
    PX4 did at ``rate_hz``, times from the first set-point."""
    start = (await drone.pv()).position
    rows: list[Row] = []
    t0 = time.monotonic()
    t_seg = t0
    for vn, seconds in segments:
        t_seg += seconds
        while (now := time.monotonic()) < t_seg:
            pv = await drone.pv()
            p, v = pv.position, pv.velocity
            vd = max(-1.0, min(1.0, hold_altitude_kp * (start.down_m - p.down_m)))
            await drone.velocity(vn, 0.0, vd)
            rows.append(Row(now - t0, vn, p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s))
            await asyncio.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - now)))
    return rows


async def fly_to_and_hold(
    drone: Drone,
    north_m: float,
    *,
    kp: float = 0.5,
    v_max: float = 3.0,
    settled_m: float = 0.15,
    settled_mps: float = 0.15,
    hold_s: float = 3.0,
    timeout_s: float = 90.0,
) -> tuple[float, list[tuple[float, float, float, float]]]:
    """Velocity set-points with position feedback (``kp`` per second, at most ``v_max``) to
    ``north_m`` north of here; once within ``settled_m`` and slower than ``settled_mps``, go on
    holding for ``hold_s``. Returns the seconds until settled and, for the hold, rows of
    (t_s, north error, east error, horizontal speed) relative to the target."""
    start = (await drone.pv()).position
    target = (start.north_m + north_m, start.east_m, start.down_m)
    t0 = time.monotonic()
    settled_at: float | None = None
    held: list[tuple[float, float, float, float]] = []
    while time.monotonic() - t0 < timeout_s:
        now = time.monotonic()
        pv = await drone.pv()
        p, vel = pv.position, pv.velocity
        err = (target[0] - p.north_m, target[1] - p.east_m, target[2] - p.down_m)
        v = [max(-v_max, min(v_max, kp * c)) for c in err]
        await drone.velocity(v[0], v[1], v[2])
        speed = math.hypot(vel.north_m_s, vel.east_m_s)
        if settled_at is None and math.hypot(err[0], err[1]) < settled_m and speed < settled_mps:
            settled_at = now
        if settled_at is not None:
            held.append((now - settled_at, -err[0], -err[1], speed))
            if now - settled_at >= hold_s:
                return settled_at - t0, held
        await asyncio.sleep(max(0.0, 0.05 - (time.monotonic() - now)))
    raise AssertionError(f"did not settle {north_m:g} m north within {timeout_s:g} s")


async def watch(drone: Drone, seconds: float, rate_hz: float = 20.0) -> list[Row]:
    """Positions and velocities for ``seconds`` without sending anything."""
    rows: list[Row] = []
    t0 = time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        pv = await drone.pv()
        p, v = pv.position, pv.velocity
        rows.append(Row(now - t0, math.nan, p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s))
        await asyncio.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - now)))
    return rows


# --------------------------------------------------------------------------- the daemon's flight log


@dataclass(frozen=True)
class Approach:
    """How a mission's flight log approached B: item 4 of issue 9's figures
    (rtdpd.mission.arrival, the definitions the simulator and the test vehicle are held to),
    plus what PX4 did beside them."""

    goal_ned: tuple[float, float]
    overshoot_m: float  # largest distance past B along A→B (0 if never past)
    first_within_s: float  # first time within the tolerance of B, horizontally (NaN if never)
    settled_s: float  # first time within the tolerance and below the speed, staying within it (NaN if never)
    first_along_s: float  # first time within the tolerance of B along the track, however far beside it
    transport_start_s: float  # offboard started (NaN if the log never says so)
    max_speed_mps: float
    max_cross_track_m: float
    #: Along the track only (the axis the approach flies): first time within the tolerance of B and
    #: slower than the speed along it, staying so; NaN if never.
    settled_along_only_s: float = math.nan
    #: Largest distance from B beside the track after first within the tolerance along it.
    cross_after_arrival_m: float = math.nan

    @property
    def along_settle_s(self) -> float:
        """Item 4 on the track's axis: from first within the tolerance along it to settled along it."""
        return self.settled_along_only_s - self.first_along_s

    @property
    def settle_s(self) -> float:
        return self.settled_s - self.first_within_s

    @property
    def settle_along_s(self) -> float:
        """From first within the tolerance along the track: longer than ``settle_s`` when the
        vehicle crosses the line through B beside it and needs time to come back."""
        return self.settled_s - self.first_along_s

    @property
    def transport_s(self) -> float:
        return self.settled_s - self.transport_start_s


def approach_from_log(
    log: dict[str, list[Any]], goal_ne_m: tuple[float, float], tolerance_m: float = 0.3, speed_mps: float = 0.2
) -> Approach:
    """The approach to B in a flight log (rtdpd.io.flightlog.read_flight_log), from the start of
    the transport to the log's end (the hand-back included).

    B is the mission's start plus ``goal_ne_m``; the start is the position the daemon logged
    with its first set-point (phase ``starting offboard``: the sample the mission took as its
    start). Rows without a position (rejected telemetry) are skipped."""
    n = len(log["t_s"])
    phases = log["phase"]
    rows = [
        i
        for i in range(n)
        if None not in (log["north_m"][i], log["east_m"][i], log["v_north_mps"][i], log["v_east_mps"][i])
    ]
    starts = [i for i in rows if phases[i] == "starting offboard"] or [i for i in rows if phases[i] == "transport"]
    assert starts, "the flight log has no row with a position at the start of the transport"
    rows = [i for i in rows if i >= starts[0]]
    start = (log["north_m"][starts[0]], log["east_m"][starts[0]])
    goal = (start[0] + goal_ne_m[0], start[1] + goal_ne_m[1])
    a = arrival(
        [log["t_s"][i] for i in rows],
        [(log["north_m"][i], log["east_m"][i]) for i in rows],
        [(log["v_north_mps"][i], log["v_east_mps"][i]) for i in rows],
        start,
        goal,
        tolerance_m=tolerance_m,
        speed_mps=speed_mps,
    )
    length = math.hypot(*goal_ne_m)
    u = (goal_ne_m[0] / length, goal_ne_m[1] / length)
    first_along = settled_along = math.nan
    max_speed = max_cross = cross_after = 0.0
    for i in rows:
        dn, de = log["north_m"][i] - goal[0], log["east_m"][i] - goal[1]
        along, cross = dn * u[0] + de * u[1], -dn * u[1] + de * u[0]
        v_along = log["v_north_mps"][i] * u[0] + log["v_east_mps"][i] * u[1]
        if math.isnan(first_along) and along >= -tolerance_m:
            first_along = log["t_s"][i]
        if not math.isnan(first_along):
            cross_after = max(cross_after, abs(cross))
            if abs(along) > tolerance_m:
                settled_along = math.nan
            elif math.isnan(settled_along) and abs(v_along) <= speed_mps:
                settled_along = log["t_s"][i]
        max_cross = max(max_cross, abs(cross))
        max_speed = max(max_speed, math.hypot(log["v_north_mps"][i], log["v_east_mps"][i]))
    transport_start = next((log["t_s"][i] for i in range(n) if phases[i] == "transport"), math.nan)
    return Approach(
        goal,
        a.overshoot_m,
        a.first_within_s,
        a.settled_s,
        first_along,
        transport_start,
        max_speed,
        max_cross,
        settled_along,
        cross_after,
    )
