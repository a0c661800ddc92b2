"""The set-point ticker and its supervision: on a deadline clock it posts the newest set-point,
counts the energy, writes the log's rows at their rate, and watches the link, PX4's mode, the
telemetry, the flight envelope and the battery's reserve — each check ends the mission through
the one owner of ending (:class:`rtdpd.service.ending.Ending`). An exception in a tick is logged
and the stream goes on."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.errors import LinkError
from rtdpd.io.link import VehicleSnapshot
from rtdpd.io.power import PowerSample
from rtdpd.mission.energy_budget import energy_used
from rtdpd.service.envelope_watch import end_kind
from rtdpd.service.flight_rows import log_row
from rtdpd.service.state import COUNTED, STREAMING, State
from rtdpd.service.summary import MissionRun, energy_figures

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: After PX4 acknowledged OFFBOARD, heartbeats this old may still show the mode before it
#: (MAVSDK's own offboard plugin waits as long before it believes one).
STALE_HEARTBEAT_S = 3.0


def rounded(x: float, digits: int = 2) -> float | None:
    return round(x, digits) if math.isfinite(x) else None


class Ticker:
    """The set-point loop (:meth:`run`) and the checks of each tick."""

    def __init__(self, d: Daemon) -> None:
        self.d = d
        self.errors = 0
        self._link_up = False
        self._link_lost_s: float | None = None
        self._port_gone: str | None = None  # a serial device that vanished and has not been reopened
        self._warned: set[str] = set()

    async def run(self) -> None:
        d = self.d
        period = 1.0 / d.cfg.service.setpoint_rate_hz
        log_every = max(1, round(d.cfg.service.setpoint_rate_hz / d.cfg.service.log_rate_hz))
        t0 = clock.now()
        k = 0
        while True:
            k += 1
            delay = t0 + k * period - clock.now()
            if delay > 0:
                await asyncio.sleep(delay)
            else:  # late: do not burst to catch up, keep the grid
                k += int(-delay // period)
            now = clock.now()
            d._beat_s = now
            try:
                self.tick(now, k % log_every == 0)
            except Exception as exc:  # one bad tick must not end the stream; say so, rarely
                self.errors += 1
                if self.errors == 1 or self.errors % 100 == 0:
                    d.log("setpoint_loop.error", level="error", error=repr(exc), count=self.errors)

    def tick(self, now: float, log_now: bool) -> None:
        d = self.d
        snap = d.link.snapshot(now)
        self._watch_link(snap)
        heard = snap.sample is not None or math.isfinite(snap.mode_t_s)
        for event, fields in d._ground_watch.observe(
            heard=heard, in_air=snap.in_air, armed=snap.armed, flight_mode=snap.flight_mode,
            state=d.sm.state.value, log_path=str(d.last_log_path) if d.last_log_path else None,
        ):  # fmt: skip
            d.log(event, **fields)
        latest = self._tick_power(now, snap)  # the power sensor's reading, if plausible and fresh
        run = d.run
        if run is None or not d.sm.active:
            if d._ground_mode.due(snap, now):
                d._tasks.spawn(d._ground_mode.reset(d.link, d.log), "ground-mode", key="ground-mode")
            return
        self._watch_mode(run, snap)
        state = d.sm.state
        if state in STREAMING and run.mission is not None and run.outcome is None:
            self._check_telemetry(run, snap, now)
            if run.offboard_acked_s is not None:
                self._check_envelope(run, snap)
        if state in COUNTED:
            if latest is not None:
                run.energy.add(latest)
            good = run.mission.guard.last_good if run.mission is not None else None
            if run.model_energy is not None and good is not None:
                run.model_energy.add(now, good)  # the same ticks and phases as the measurement
        sp, stream = d.setpoint, run.stream
        if state in STREAMING and sp is not None and stream is not None and not stream.silenced:
            stream.post(sp.velocity_ned_mps, sp.yaw_deg)
        if run.battery is not None and state in (State.TRANSPORT, State.FINAL) and run.outcome is None:
            self._check_reserve(run, snap, now)
        pct = snap.battery_pct
        if pct is not None and pct < d.cfg.mission.min_battery_percent and "battery" not in self._warned:
            self._warned.add("battery")
            d.log("battery.low", level="warning", battery_pct=pct,
                  note="PX4's battery failsafe decides; the daemon hands over when it acts")  # fmt: skip
        if log_now:
            log_row(d)

    def _tick_power(self, now: float, snap: VehicleSnapshot) -> PowerSample | None:
        """The power sensor's reading judged (rtdpd.service.power_watch); rejected ones marked in the log."""
        d = self.d
        watch = d._power_watch
        if watch is None:
            return None
        flying = snap.in_air and d.sm.state in STREAMING  # not the take-off's spool-up nor the landing
        latest = watch.tick(now, in_air=flying, px4_current_a=snap.battery_a, px4_t_s=snap.battery_t_s)
        for mark in watch.take_marks():
            log_row(d, mark)
        return latest

    def _check_reserve(self, run: MissionRun, snap: VehicleSnapshot, now: float) -> None:
        """The energy used plus the predicted remainder would break the reserve: end the transport."""
        d = self.d
        watch, mission = run.battery, run.mission
        if watch is None or mission is None:
            return
        used, measured = energy_used(energy_figures(run, now))
        returning = run.leg is not None and run.leg.name == "return"  # remaining_m is then to A
        breach = watch.update(now, used, mission.remaining_m, snap.battery_pct, returning=returning,
                              measured=measured)  # fmt: skip
        if watch.disagreement is not None and "battery.disagree" not in self._warned:
            self._warned.add("battery.disagree")
            d.log("battery.disagree", level="warning", message=watch.disagreement, battery_pct=snap.battery_pct)
        if breach is not None:
            d.log("battery.reserve", level="warning", action=d.cfg.battery.action, battery_pct=snap.battery_pct,
                  remaining_m=rounded(mission.remaining_m, 1), **breach.to_json())  # fmt: skip
            d._ending.request("battery", breach.message)

    def _check_envelope(self, run: MissionRun, snap: VehicleSnapshot) -> None:
        """The vehicle is not flying what the plan commands: end the leg (brake and Hold, or Land)."""
        d = self.d
        fault = d._envelope.check(run.mission, d.setpoint, snap.in_air if snap.alive else None)
        if fault is not None:
            d.log("envelope.fault", level="warning", kind=fault.kind, action=fault.action, message=fault.message,
                  **fault.figures)  # fmt: skip
            d._ending.request(end_kind(fault), f"envelope: {fault}")

    def _check_telemetry(self, run: MissionRun, snap: VehicleSnapshot, now: float) -> None:
        """No trustworthy position for ``mission.stale_after_s``: end the mission.

        No samples at all means the link is down, and a Hold sent now could arrive over the
        Land that PX4's offboard-loss failsafe is about to begin: go silent instead. Samples
        that arrive but are rejected mean the link is up: Hold. Samples that arrive but have
        not been checked yet mean the mission worker is stuck: that is the watchdog's call.
        """
        d = self.d
        assert run.mission is not None
        guard = run.mission.guard
        fault = guard.fault(now)
        if fault is None:
            return
        # Samples that arrive are tens of ms apart; none for half the bound means none at all.
        down = snap.telemetry_age_s > 0.5 * d.cfg.mission.stale_after_s
        rejection = guard.last_rejection
        good = guard.last_good
        rejected = rejection is not None and (good is None or rejection.t_s > good.t_s)
        if not (down or rejected):
            return
        d.log("telemetry.fault", level="warning", fault=fault, link_down=down)
        d._ending.request("abort", f"telemetry: {fault}", link_down=down)

    def _watch_link(self, snap: VehicleSnapshot) -> None:
        d = self.d
        vanished = d.link.vanished_port()
        if vanished is not None:
            self._port_gone = vanished
        elif self._port_gone is not None:
            d._tasks.spawn(self._reopen_port(self._port_gone), "reopen-serial", key="reopen-serial")
        up = snap.alive and vanished is None
        if up == self._link_up:
            return
        self._link_up = up
        now = clock.now()
        if not up:
            self._link_lost_s = now
            named: dict[str, Any] = {}
            if vanished is not None:  # the device node is gone: say which, not just "no telemetry"
                named = {"port": vanished, "message": f"serial port {vanished} vanished (unplugged?)"}
            d.log("link.lost", level="warning", telemetry_age_s=round(snap.telemetry_age_s, 2),
                  state=d.sm.state.value, flight_mode=snap.flight_mode, **named)  # fmt: skip
            if vanished is not None:
                # Nothing we send can arrive: go silent at once; PX4's offboard-loss action ends the flight.
                d._ending.request("abort", f"serial port {vanished} vanished (unplugged?)", link_down=True)
            return
        lost = self._link_lost_s
        if lost is not None:  # the first connection is link.connected's, not a regain
            d.log("link.regained", down_s=round(now - lost, 2), flight_mode=snap.flight_mode, in_air=snap.in_air)
        if not d.sm.active and snap.in_air:
            hold = d.link.hold_if_offboard("reconnected with the vehicle in the air", wait_mode_s=3.0)
            d._tasks.spawn(hold, "hold-on-reconnect", key="hold-on-reconnect")

    async def _reopen_port(self, port: str) -> None:
        """The serial device is back (USB re-plugged): open it again, so telemetry (and with it
        the link) can return; whatever PX4 does meanwhile stays its own decision."""
        d = self.d
        await asyncio.sleep(0.5)  # udev creates the node before the device is ready for use
        if d.link.vanished_port() is not None:
            return  # gone again: the next tick tries once it is back
        try:
            await d.link.reopen_serial()
        except LinkError as exc:
            d.log("link.reopen_failed", level="warning", port=port, error=str(exc))
            await asyncio.sleep(2.0)  # then the next tick tries again
            return
        self._port_gone = None
        d.log("link.port_back", level="warning", port=port, message=f"serial port {port} is back; reopened")

    def _watch_mode(self, run: MissionRun, snap: VehicleSnapshot) -> None:
        """PX4 or a pilot left the mode the mission needs: hand over at once."""
        d = self.d
        if not snap.mode_trusted or run.outcome is not None:
            return
        mode, state = snap.flight_mode, d.sm.state
        acked = run.offboard_acked_s
        if acked is not None:
            if snap.mode_t_s <= acked:
                return  # nothing heard since PX4 switched: the mode cached is the one before
            run.offboard_seen = run.offboard_seen or mode == "OFFBOARD"
            if not run.offboard_seen and snap.mode_t_s - acked < STALE_HEARTBEAT_S:
                return  # a heartbeat sent before PX4 switched may still arrive (a slow link)
            expected: set[str] = {"OFFBOARD"}
        elif state is State.TAKEOFF and run.takeoff_seen:
            expected = {"TAKEOFF", "HOLD"}
        else:
            expected = {"OFFBOARD", "TAKEOFF", "HOLD", run.start_mode}
        if state is State.HANDBACK or mode in expected:
            return
        d.log("vehicle.taken_over", level="warning", flight_mode=mode, state=state.value)
        d._ending.request("handover", f"PX4 in {mode}")
