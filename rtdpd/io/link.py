"""The daemon's link to PX4 through MAVSDK (``mavsdk`` ≥ 4, ``mavsdk.asyncio``).

Connects as a companion computer, waits for health naming the checks that fail, refuses an
autopilot whose offboard-loss settings would keep an unattended vehicle flying, keeps the
newest position sample, and offers the few commands the daemon needs. A synchronous Hold is
kept ready for the watchdog thread, which must act when the event loop itself is stuck.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from dataclasses import dataclass
from typing import Any

from rtdpd.config import LinkConfig
from rtdpd.errors import LinkError, UnsafeVehicleConfig
from rtdpd.mission import Sample

OBL_ACTIONS = {
    0: "Position",
    1: "Altitude",
    2: "Manual",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}


@dataclass
class VehicleState:
    """What the daemon tracks of the vehicle besides position."""

    connected: bool = False
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    relative_altitude_m: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan


class MavsdkLink:
    def __init__(self, cfg: LinkConfig) -> None:
        self.cfg = cfg
        self.state = VehicleState()
        self.sample: Sample | None = None
        self.samples = 0
        self._sample_event = asyncio.Event()
        self._mavsdk: Any = None
        self._cm: Any = None
        self.system: Any = None
        self._tasks: list[asyncio.Task[None]] = []
        self._sync_action: Any = None

    # ------------------------------------------------------------------ connection

    async def connect(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.gripper import GripperAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        from mavsdk.plugins.action import Action

        self._cm = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        self._mavsdk = await self._cm.__aenter__()
        try:
            await self._mavsdk.add_any_connection(self.cfg.url)
        except Exception as exc:
            raise LinkError(f"cannot open the autopilot link {self.cfg.url}: {exc}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=self.cfg.connect_timeout_s)
        if system is None:
            raise LinkError(
                f"no autopilot answered on {self.cfg.url} within {self.cfg.connect_timeout_s:g} s "
                "(link.url, link.connect_timeout_s): check the cable or that PX4 is running"
            )
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.gripper_plugin = GripperAsync(system)
        self._sync_action = Action(system._system)
        self.state.connected = True
        for coro in (self._follow_position(), self._follow_mode(), self._follow_flags(), self._follow_connection()):
            self._tasks.append(asyncio.create_task(coro))

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()
        if self._cm is not None:
            with contextlib.suppress(Exception):
                await self._cm.__aexit__(None, None, None)
            self._cm = None

    # ------------------------------------------------------------------ readiness

    async def wait_healthy(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        failing: list[str] = []
        while time.monotonic() < deadline:
            h = await self.telemetry.health()
            checks = {
                "local position": h.is_local_position_ok,
                "global position": h.is_global_position_ok,
                "home position": h.is_home_position_ok,
                "armable": h.is_armable,
            }
            failing = [name for name, ok in checks.items() if not ok]
            if not failing:
                return
            await asyncio.sleep(0.2)
        raise LinkError(
            f"the vehicle is not ready after {timeout_s:g} s: {', '.join(failing)} not OK (link.health_timeout_s)"
        )

    async def check_offboard_safety(self) -> dict[str, float | int]:
        """Read COM_OF_LOSS_T and COM_OBL_RC_ACT; raise :class:`UnsafeVehicleConfig` if a lost
        companion would leave the vehicle flying."""
        try:
            loss_t = await self.param.get_param_float("COM_OF_LOSS_T")
        except Exception:
            raise UnsafeVehicleConfig(
                "cannot read PX4 parameter COM_OF_LOSS_T; without it a lost companion computer is not detected"
            ) from None
        try:
            action = await self.param.get_param_int("COM_OBL_RC_ACT")
        except Exception:
            raise UnsafeVehicleConfig("cannot read PX4 parameter COM_OBL_RC_ACT (offboard-loss action)") from None
        if not math.isfinite(loss_t) or loss_t <= 0 or loss_t > self.cfg.max_offboard_loss_s:
            raise UnsafeVehicleConfig(
                f"PX4 COM_OF_LOSS_T is {loss_t:g} s; set it to at most {self.cfg.max_offboard_loss_s:g} s "
                "(link.max_offboard_loss_s) so a lost companion is noticed quickly"
            )
        if action not in self.cfg.safe_offboard_loss_actions:
            safe = ", ".join(f"{a} ({OBL_ACTIONS.get(a, '?')})" for a in self.cfg.safe_offboard_loss_actions)
            raise UnsafeVehicleConfig(
                f"PX4 COM_OBL_RC_ACT is {action} ({OBL_ACTIONS.get(action, 'unknown')}): on offboard loss the vehicle "
                f"would not end the flight; set COM_OBL_RC_ACT to one of {safe} (link.safe_offboard_loss_actions)"
            )
        return {"COM_OF_LOSS_T": loss_t, "COM_OBL_RC_ACT": action}

    async def set_rates(self, rate_hz: float) -> None:
        for setter in (self.telemetry.set_rate_position_velocity_ned, self.telemetry.set_rate_position):
            with contextlib.suppress(Exception):  # a vehicle that refuses keeps its default rate
                await setter(rate_hz)

    # ------------------------------------------------------------------ telemetry

    async def _follow_position(self) -> None:
        async for pv in self.telemetry.subscribe_position_velocity_ned():
            p, v = pv.position, pv.velocity
            self.sample = Sample(
                time.monotonic(), (p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s)
            )
            self.samples += 1
            self._sample_event.set()

    async def next_sample(self, timeout_s: float) -> Sample | None:
        """Wait for a sample newer than the last one returned (None on timeout)."""
        self._sample_event.clear()
        try:
            await asyncio.wait_for(self._sample_event.wait(), timeout_s)
        except TimeoutError:
            return None
        return self.sample

    async def _follow_mode(self) -> None:
        async for mode in self.telemetry.subscribe_flight_mode():
            self.state.flight_mode = mode.name

    async def _follow_flags(self) -> None:
        async def armed() -> None:
            async for a in self.telemetry.subscribe_armed():
                self.state.armed = bool(a)

        async def in_air() -> None:
            async for a in self.telemetry.subscribe_in_air():
                self.state.in_air = bool(a)

        async def altitude() -> None:
            async for pos in self.telemetry.subscribe_position():
                self.state.relative_altitude_m = pos.relative_altitude_m
                self.state.lat_deg, self.state.lon_deg = pos.latitude_deg, pos.longitude_deg

        await asyncio.gather(armed(), in_air(), altitude())

    async def _follow_connection(self) -> None:
        async for connected in self.system.is_connected_state():
            self.state.connected = bool(connected)

    # ------------------------------------------------------------------ commands

    async def send_velocity(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        from mavsdk.asyncio.plugins.offboard import VelocityNedYaw

        await self.offboard.set_velocity_ned(VelocityNedYaw(*velocity_ned, yaw_deg))

    def hold_now(self) -> None:
        """Command Hold synchronously, from any thread (the watchdog's last resort)."""
        if self._sync_action is not None:
            self._sync_action.hold()
