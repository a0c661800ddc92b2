"""What every link does the same, whatever carries its messages: the rules, once.

:class:`LinkPolicy` holds the daemon's policy for commanding a vehicle; a link (MAVSDK's
:class:`rtdpd.io.link.MavsdkLink`, the simulator's virtual link) subclasses it and provides
the few primitives that move messages:

* :meth:`LinkPolicy.send_action` — send one :class:`VehicleAction` and wait (bounded) for its
  acknowledgement; raise :class:`~rtdpd.errors.LinkTimeout` without one, and
  :class:`~rtdpd.errors.CommandFailed` naming the result when the vehicle answered a failure;
* :meth:`LinkPolicy.send_action_nowait` — the same from any thread, without waiting;
* :meth:`LinkPolicy.read_param` — one bounded read of a PX4 parameter;
* :meth:`LinkPolicy.open_stream` — a set-point stream (``SetpointStream``) for one mission;

and feeds :attr:`LinkPolicy.cache` (:class:`~rtdpd.io.vehicle_cache.VehicleCache`) from its
receive side. The policy on top:

* **Commands are retried within a bound** (``link.command_retry_s``) and stop as soon as the
  vehicle shows the effect, since at 50 % packet loss one command in four loses its ACK; a
  refusal (:data:`FINAL_RESULTS`) is final.
* **Hold, Land or Return only while PX4 is freshly known to be in a mode we put it in**
  (:meth:`LinkPolicy.hold_if_offboard`, :meth:`LinkPolicy.act_if_offboard`), never on a belief
  older than the last outage: the autopilot has the last word, a failsafe is never undone.
* **Nothing flies unless a lost companion ends the flight** (:meth:`LinkPolicy.check_offboard_safety`).

Waits use :func:`rtdpd.clock.now` and :meth:`LinkPolicy.pause`, so a link in simulated time
overrides ``pause`` (or runs a loop whose time is the simulated clock).
"""

from __future__ import annotations

import asyncio
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from rtdpd import clock
from rtdpd.config import LinkConfig
from rtdpd.errors import CommandFailed, LinkError, LinkTimeout, UnsafeVehicleConfig
from rtdpd.io.px4_values import px4_float
from rtdpd.io.realtime import SenderSettings
from rtdpd.io.vehicle_cache import VehicleCache, VehicleSnapshot
from rtdpd.io.vehicle_link import SetpointStream
from rtdpd.logtypes import Log
from rtdpd.mission import Sample

#: PX4's COM_OBL_RC_ACT values (what it does when the companion's set-points stop).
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

#: Results that mean PX4 (or the link's own checks) refused: retrying will not help.
FINAL_RESULTS = frozenset({"COMMAND_DENIED", "COMMAND_DENIED_NOT_LANDED", "COMMAND_DENIED_LANDED_STATE_UNKNOWN",
                           "NO_SETPOINT_SET", "UNSUPPORTED", "INVALID_ARGUMENT", "PARAMETER_ERROR"})  # fmt: skip

ActionName = Literal["arm", "set_takeoff_altitude", "takeoff", "hold", "land", "return_to_launch", "offboard_start"]
ParamKind = Literal["float", "int"]
#: What the vehicle is asked to do when a mission ends early (battery.action, an envelope's Land).
EndAction = Literal["hold", "land", "return"]


@dataclass(frozen=True)
class VehicleAction:
    """One command for :meth:`LinkPolicy.send_action`: ``value`` is the take-off altitude (m) of
    ``set_takeoff_altitude``; ``stream`` the set-point stream ``offboard_start`` switches onto."""

    name: ActionName
    value: float | None = None
    stream: SetpointStream | None = None


def _quiet(event: str, **kw: object) -> None:
    return None


class LinkPolicy(ABC):
    """The verbs of :class:`rtdpd.io.vehicle_link.VehicleLink` that are policy; see the module docstring."""

    def __init__(self, cfg: LinkConfig, log: Log | None, cache: VehicleCache) -> None:
        self.cfg = cfg
        self.log: Log = log or _quiet
        self.cache = cache
        self._sample_event: asyncio.Event | None = None  # set by the link for each new sample, once connected

    # ------------------------------------------------------------------ primitives (each link's own)

    @abstractmethod
    async def send_action(self, action: VehicleAction, *, what: str, timeout_s: float) -> None:
        """Send ``action`` once and wait at most ``timeout_s`` for the vehicle's acknowledgement.

        Raises :class:`LinkTimeout` without one, :class:`CommandFailed` (its ``result``: a name of
        :data:`FINAL_RESULTS` for a refusal, anything else for a failure worth retrying) when the
        vehicle answered a failure, :class:`LinkError` when the link cannot send at all."""

    @abstractmethod
    def send_action_nowait(self, action: VehicleAction, on_result: Callable[[str], None] | None) -> bool:
        """Send ``action`` from any thread without waiting; ``on_result`` gets the result's name
        (``SUCCESS``, ...) later, from any thread. False if the link cannot send."""

    @abstractmethod
    async def read_param(self, name: str, kind: ParamKind, *, timeout_s: float) -> float | int:
        """One read of PX4 parameter ``name``, bounded by ``timeout_s``; raises LinkError (LinkTimeout)."""

    @abstractmethod
    def open_stream(self, sender: SenderSettings | None = None) -> SetpointStream:
        """A set-point stream for one mission (``sender``: the link's own sender settings)."""

    async def pause(self, seconds: float) -> None:
        """The policy's waits between polls and retries (a link in simulated time may override)."""
        await asyncio.sleep(seconds)

    # ------------------------------------------------------------------ reading

    def snapshot(self, now_s: float | None = None) -> VehicleSnapshot:
        return self.cache.snapshot(now_s)

    @property
    def sample(self) -> Sample | None:
        return self.cache.snapshot().sample

    async def next_sample(self, timeout_s: float) -> Sample | None:
        """A sample newer than the one seen when called (None on timeout)."""
        if self._sample_event is None:
            raise LinkError("not connected to the autopilot")
        before = self.cache.samples
        self._sample_event.clear()
        if self.cache.samples != before:
            return self.sample
        try:
            # asyncio.timeout, not wait_for: Python 3.11's wait_for loses a cancellation that
            # arrives as the event fires, which would leave a mission worker uncancellable.
            async with asyncio.timeout(timeout_s):
                await self._sample_event.wait()
        except TimeoutError:
            return None
        return self.sample

    # ------------------------------------------------------------------ the retry loop

    async def command(
        self,
        what: str,
        action: VehicleAction,
        *,
        done: Callable[[VehicleSnapshot], bool] | None = None,
        still_wanted: Callable[[VehicleSnapshot], bool] | None = None,
        budget_s: float | None = None,
        retry_refusals: bool = False,
    ) -> None:
        """``action``, acknowledged, retried within ``link.command_retry_s`` (or ``budget_s``).

        Stops at once when ``done`` shows the effect (the ACK may be lost while the command
        was carried out) or when ``still_wanted`` says it no longer applies; a refusal by PX4
        is final and raised as :class:`LinkError`, unless ``retry_refusals`` (a refusal whose
        cause passes, such as OFFBOARD before PX4 has seen a set-point).
        """
        budget = self.cfg.command_retry_s if budget_s is None else budget_s
        deadline = clock.now() + budget
        attempts, last = 0, "no attempt"
        while True:
            snap = self.snapshot()
            if (done is not None and done(snap)) or (still_wanted is not None and not still_wanted(snap)):
                return
            attempts += 1
            remaining = deadline - clock.now()
            try:
                await self.send_action(action, what=what, timeout_s=max(0.2, min(self.cfg.call_timeout_s, remaining)))
                return
            except LinkTimeout as exc:
                last = str(exc)
            except CommandFailed as exc:
                if exc.result in FINAL_RESULTS and not (retry_refusals and exc.result == "COMMAND_DENIED"):
                    raise LinkError(f"{what}: PX4 refused ({exc.result})") from exc
                last = exc.result
            if done is not None and done(self.snapshot()):
                return
            if clock.now() >= deadline:
                raise LinkError(f"{what}: no success after {attempts} attempts in {budget:g} s (last: {last})")
            self.log("link.retry", level="warning", what=what, attempt=attempts, error=last)
            await self.pause(min(0.2, max(0.0, deadline - clock.now())))

    # ------------------------------------------------------------------ intentions

    async def arm(self) -> None:
        """Arm; done when PX4 reports armed."""
        await self.command("arm", VehicleAction("arm"), done=lambda s: s.armed)

    async def takeoff(self, altitude_m: float) -> float:
        """Set PX4's take-off altitude and take off; returns the time the command went out."""
        await self.command("set take-off altitude", VehicleAction("set_takeoff_altitude", altitude_m))
        t0 = clock.now()
        await self.command(
            "take-off",
            VehicleAction("takeoff"),
            done=lambda s: s.reports("TAKEOFF", t0) or (s.in_air and s.relative_altitude_m > altitude_m - 0.5),
        )
        return t0

    async def hold(self, what: str = "Hold", still_wanted: Callable[[VehicleSnapshot], bool] | None = None) -> None:
        """Command Hold (unconditionally: the caller decided); done when PX4 reports HOLD."""
        t0 = clock.now()
        await self.command(what, VehicleAction("hold"), done=lambda s: s.reports("HOLD", t0), still_wanted=still_wanted)

    async def land(self) -> None:
        """Command Land; done when PX4 reports LAND."""
        t0 = clock.now()
        await self.command("land", VehicleAction("land"), done=lambda s: s.reports("LAND", t0))

    async def return_to_launch(self) -> None:
        """Command Return; done when PX4 reports Return or the Land it ends in."""
        t0 = clock.now()
        await self.command(
            "return",
            VehicleAction("return_to_launch"),
            done=lambda s: s.reports("RETURN_TO_LAUNCH", t0) or s.reports("LAND", t0),
        )

    async def start_offboard(self, stream: SetpointStream) -> float:
        """Switch PX4 to OFFBOARD on ``stream``; returns the time PX4 acknowledged.

        PX4 accepts OFFBOARD only with a recent set-point: the stream sends half a second first
        (a lossy link loses some), and a refusal is retried within the bound, since it is transient."""
        deadline = clock.now() + 3.0
        while stream.sent < 10 and clock.now() < deadline:
            await self.pause(0.05)
        t0 = clock.now()
        await self.command("offboard start", VehicleAction("offboard_start", stream=stream),
                           done=lambda s: s.reports("OFFBOARD", t0), retry_refusals=True)  # fmt: skip
        return clock.now()

    # ------------------------------------------------------------------ may we command?

    async def hold_if_offboard(
        self,
        reason: str,
        *,
        wait_mode_s: float | None = None,
        ours: tuple[str, ...] = ("OFFBOARD",),
        switched_s: float | None = None,
        switched_to: str = "OFFBOARD",
    ) -> str:
        """Command Hold only while PX4 is (freshly known to be) in a mode we put it in —
        OFFBOARD, or TAKEOFF while our take-off climbs; say what was done.

        A vehicle in Land, Return or any mode PX4 or a pilot chose is left alone, and no
        command goes out on a belief older than the last outage: the autopilot has the last word.
        ``wait_mode_s``: how long to wait for a fresh mode (default ``link.lost_after_s`` + 1.5 s).
        ``switched_s``: when PX4 acknowledged our switch to ``switched_to`` (OFFBOARD; TAKEOFF
        after our take-off); a mode heard before then is the one PX4 has left, so ``switched_to``
        is believed instead.
        """
        deadline = clock.now() + (self.cfg.lost_after_s + 1.5 if wait_mode_s is None else wait_mode_s)
        snap = self.snapshot()
        while not snap.mode_trusted and clock.now() < deadline:
            await self.pause(0.05)
            snap = self.snapshot()
        mode = snap.in_ours(switched_s, ours, switched_to)
        if mode is None:
            why = "no fresh flight mode from PX4 (link down): its offboard-loss action ends the flight"
            self.log("vehicle.hold_skipped", level="warning", reason=reason, why=why)
            return "not sent: link down"
        if mode not in ours:
            self.log("vehicle.left_alone", level="warning", reason=reason, flight_mode=mode)
            return f"not sent: PX4 in {mode}"
        self.log("vehicle.hold", level="warning", reason=reason)
        t0 = clock.now()
        await self.command(
            "Hold",
            VehicleAction("hold"),
            done=lambda s: s.reports("HOLD", t0),
            still_wanted=lambda s: not s.mode_trusted or s.mode_t_s <= t0 or s.flight_mode in ours,
        )
        return "sent"

    def hold_nowait(self, on_result: Callable[[str], None] | None = None, *, switched_s: float | None = None) -> bool:
        """Hold from any thread without waiting (the watchdog's call, which must not block),
        only if PX4 is freshly known to be in OFFBOARD (``switched_s`` as for
        :meth:`hold_if_offboard`). True if the command went out."""
        if self.snapshot().in_ours(switched_s) != "OFFBOARD":
            return False
        return self.send_action_nowait(VehicleAction("hold"), on_result)

    async def act_if_offboard(
        self, action: EndAction, reason: str, *, switched_s: float | None, event: str = "vehicle.end_action"
    ) -> bool:
        """End a mission's flight with ``action`` — only while PX4 is freshly known to be in
        OFFBOARD (``switched_s`` as for :meth:`hold_if_offboard`): its own failsafe or a pilot
        may have taken over, and theirs stands. Never raises a LinkError: a command that fails
        is logged (``<event>_failed``). True: the vehicle is landing (Land or Return acknowledged).

        ``hold`` is :meth:`hold_if_offboard` (it waits for a fresh mode); ``land`` and ``return``
        act on the mode known now (``vehicle.left_alone`` otherwise). ``event`` names the journal
        line of the command (``vehicle.battery_action``, ``vehicle.envelope_land``).
        """
        try:
            if action == "hold":
                await self.hold_if_offboard(reason, switched_s=switched_s)
                return False
            snap = self.snapshot()
            mode = snap.in_ours(switched_s)
            if mode != "OFFBOARD":
                self.log("vehicle.left_alone", level="warning", reason=reason, flight_mode=mode or snap.flight_mode)
                return False
            self.log(event, level="warning", action=action, reason=reason)
            await (self.land() if action == "land" else self.return_to_launch())
            return True
        except LinkError as exc:
            self.log(f"{event}_failed", level="error", action=action, reason=reason, error=str(exc))
            return False

    async def hold_after_abort(
        self,
        reason: str,
        *,
        offboard_acked_s: float | None,
        takeoff_sent_s: float | None = None,
        takeoff_acked_s: float | None = None,
    ) -> str:
        """Hold after an abort (or an envelope's Hold), over the mode our mission put PX4 in: TAKEOFF
        or HOLD while our take-off climbs (before its acknowledgement TAKEOFF is believed: a Hold
        over PX4's own Hold is harmless), OFFBOARD or TAKEOFF once we switched to OFFBOARD (at
        ``offboard_acked_s``). Never raises a LinkError (logged as ``vehicle.hold_failed``); says what was done."""
        try:
            if takeoff_sent_s is not None and offboard_acked_s is None:
                acked = takeoff_acked_s if takeoff_acked_s is not None else clock.now()
                return await self.hold_if_offboard(reason, ours=("TAKEOFF", "HOLD"), switched_s=acked,
                                                   switched_to="TAKEOFF")  # fmt: skip
            return await self.hold_if_offboard(reason, ours=("OFFBOARD", "TAKEOFF"), switched_s=offboard_acked_s)
        except LinkError as exc:
            self.log("vehicle.hold_failed", level="error", reason=reason, error=str(exc))
            return f"failed: {exc}"

    async def land_if_offboard(self, reason: str, switched_s: float | None) -> bool:
        """PX4 Land only while it is freshly in OFFBOARD (an envelope fault); True: it lands."""
        return await self.act_if_offboard("land", reason, switched_s=switched_s, event="vehicle.envelope_land")

    # ------------------------------------------------------------------ parameters

    async def check_offboard_safety(self) -> dict[str, float | int]:
        """Read COM_OF_LOSS_T and COM_OBL_RC_ACT; raise :class:`UnsafeVehicleConfig` if a lost
        companion would leave the vehicle flying: a loss timeout not finite, not positive or above
        ``link.max_offboard_loss_s``, or a loss action not in ``link.safe_offboard_loss_actions``."""
        loss_t = float(await self._param("COM_OF_LOSS_T", "float", "a lost companion is not detected"))
        action = int(await self._param("COM_OBL_RC_ACT", "int", "the offboard-loss action is unknown"))
        if not math.isfinite(loss_t) or loss_t <= 0 or loss_t > self.cfg.max_offboard_loss_s:
            raise UnsafeVehicleConfig(
                f"PX4 COM_OF_LOSS_T is {loss_t:g} s; set it to at most {self.cfg.max_offboard_loss_s:g} s "
                "(link.max_offboard_loss_s) so a lost companion is noticed quickly"
            )
        if action not in self.cfg.safe_offboard_loss_actions:
            safe = ", ".join(f"{a} ({OBL_ACTIONS.get(a, '?')})" for a in self.cfg.safe_offboard_loss_actions)
            fix = min(self.cfg.safe_offboard_loss_actions, key=lambda a: a != 4, default=4)  # Land if allowed
            raise UnsafeVehicleConfig(
                f"PX4 COM_OBL_RC_ACT is {action} ({OBL_ACTIONS.get(action, 'unknown')}): on offboard loss the vehicle "
                f"would not end the flight; set COM_OBL_RC_ACT to one of {safe} (link.safe_offboard_loss_actions), "
                f"e.g. `param set COM_OBL_RC_ACT {fix}` in PX4's shell, "
                f"`rtdpd sim-vehicle --param COM_OBL_RC_ACT={fix}` on the test vehicle"
            )
        return {"COM_OF_LOSS_T": px4_float(loss_t), "COM_OBL_RC_ACT": action}

    async def read_floats(self, names: tuple[str, ...]) -> dict[str, float]:
        """Parameters that tune the flight but do not gate it: each read once within the call
        timeout; those that do not answer (or are not finite) are left out for the caller's defaults."""
        out: dict[str, float] = {}
        for name in names:
            try:
                value = await self.read_param(name, "float", timeout_s=self.cfg.call_timeout_s)
            except LinkError:
                continue
            if isinstance(value, (int, float)) and math.isfinite(value):
                out[name] = px4_float(value)  # PX4's float32 as set (1.8, not 1.7999999523162842)
        return out

    async def _param(self, name: str, kind: ParamKind, why: str) -> float | int:
        """A parameter read at start-up. MAVSDK retries the parameter protocol itself for several
        seconds on a lossy link, so each call gets that long and the reads get the connection's
        budget (``link.connect_timeout_s``): nothing flies before they have answered."""
        deadline = clock.now() + max(self.cfg.command_retry_s, self.cfg.connect_timeout_s)
        while True:
            try:
                return await self.read_param(name, kind, timeout_s=max(10.0, self.cfg.call_timeout_s))
            except LinkError as exc:
                if clock.now() >= deadline:
                    raise UnsafeVehicleConfig(f"cannot read PX4 parameter {name} ({exc}); without it {why}") from exc
            await self.pause(0.2)
