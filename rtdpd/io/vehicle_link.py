"""What the daemon asks of a vehicle, as intentions: the one seam between the service and an autopilot.

The MAVSDK link (``rtdpd.io.link.MavsdkLink``) implements it over MAVLink; the virtual link of
the simulator (``rtdpd.sim``) implements it over a PX4-like vehicle stepped in simulated time,
so the daemon's behaviour tests fly without a wire or a wall clock. The service layer calls only
these verbs — never MAVSDK's plugins — so the may-we-command policy (Hold only while PX4 is in a
mode we put it in; nothing on a belief older than the last outage) lives in the link, once:
:class:`rtdpd.io.link_policy.LinkPolicy`, which both links subclass.

Every verb that waits on the vehicle is bounded (``link.command_retry_s`` / ``link.call_timeout_s``)
and raises :class:`rtdpd.errors.LinkError` (a :class:`rtdpd.errors.LinkTimeout` when it timed out).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, Protocol, runtime_checkable

from rtdpd.io.vehicle_cache import VehicleSnapshot
from rtdpd.mission import Sample


@runtime_checkable
class SetpointStream(Protocol):
    """The offboard set-point stream of one mission: the daemon posts, the stream sends steadily."""

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        """The newest velocity set-point (m/s, NED) and yaw (deg); never blocks."""

    def silence(self) -> None:
        """Stop sending (the mission handed the vehicle back); idempotent."""

    async def wait_first_send(self, timeout_s: float) -> None:
        """Until the first set-point went out (PX4 refuses OFFBOARD before it has one)."""

    @property
    def sent(self) -> int:
        """Set-points sent so far (the link's policy starts OFFBOARD after a few)."""


class VehicleLink(Protocol):
    """The verbs; see the module docstring. ``snapshot`` is cheap and never waits."""

    system_id: int | None
    #: MAVSDK's System for the adapters that speak MAVLink through it (gripper, ground station);
    #: None on a virtual link, whose vehicle serves those itself.
    system: object | None

    # -------------------------------------------------------------- reading
    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        """The newest state the vehicle reported."""

    @property
    def sample(self) -> Sample | None:
        """The newest position/velocity sample, or None before the first."""

    async def next_sample(self, timeout_s: float) -> Sample | None:
        """The next fresh sample, or None after ``timeout_s``."""

    # -------------------------------------------------------------- connection and parameters
    async def connect(self) -> None: ...

    async def wait_healthy(self, timeout_s: float, on_wait: Callable[[str], None] | None = None) -> None: ...

    async def check_offboard_safety(self) -> dict[str, float | int]: ...

    async def read_floats(self, names: tuple[str, ...]) -> dict[str, float]: ...

    async def set_rates(self, rate_hz: float) -> None: ...

    async def close(self) -> None: ...

    # -------------------------------------------------------------- intentions
    async def arm(self) -> None:
        """Arm; done when PX4 reports armed."""

    async def takeoff(self, altitude_m: float) -> float:
        """Set PX4's take-off altitude and take off; returns the monotonic time the command went out."""

    async def hold(self, what: str = "Hold", still_wanted: Callable[[VehicleSnapshot], bool] | None = None) -> None:
        """Command Hold (unconditionally: the caller decided); done when PX4 reports HOLD."""

    async def land(self) -> None:
        """Command Land; done when PX4 reports LAND."""

    async def return_to_launch(self) -> None:
        """Command Return; done when PX4 reports Return or its Land."""

    async def hold_if_offboard(
        self,
        reason: str,
        *,
        wait_mode_s: float | None = None,
        ours: tuple[str, ...] = ("OFFBOARD",),
        switched_s: float | None = None,
        switched_to: str = "OFFBOARD",
    ) -> str:
        """Hold only while PX4 is freshly known to be in a mode of ours; says what was done."""

    def hold_nowait(self, on_result: Callable[[str], None] | None = None, *, switched_s: float | None = None) -> bool:
        """Hold from any thread without waiting, only if PX4 is freshly in OFFBOARD; True if sent."""

    async def act_if_offboard(
        self, action: Literal["hold", "land", "return"], reason: str, *, switched_s: float | None,
        event: str = "vehicle.end_action",
    ) -> bool:  # fmt: skip
        """Hold, Land or Return only while PX4 is freshly in OFFBOARD (battery.action); never raises
        LinkError (a failure is logged); True: the vehicle is landing."""

    async def land_if_offboard(self, reason: str, switched_s: float | None) -> bool:
        """Land only while PX4 is freshly in OFFBOARD (an envelope fault); True: it lands."""

    def open_stream(self, sender: object | None = None) -> SetpointStream:
        """A set-point stream for one mission; :meth:`start_offboard` switches PX4 onto it."""

    async def start_offboard(self, stream: SetpointStream) -> float:
        """Switch PX4 to OFFBOARD on ``stream`` (once it has sent a few set-points; a transient
        refusal is retried within the bound); returns the monotonic time PX4 acknowledged."""

    async def watch_autopilot_clock(self, on_boot_s: Callable[[float], None]) -> None:
        """Call ``on_boot_s`` with the autopilot's boot time (s) of each stamped attitude message,
        until :meth:`close` (the flight log's autopilot_time_s); raises LinkError if it cannot."""

    def status_text(self, text: str, level: str = "info") -> None:
        """A STATUSTEXT for the ground station; never blocks."""
