"""The power sensor as the daemon uses it: every reading judged (rtdpd.mission.power_check)
before it is counted, a lost or implausible sensor a warning in the journal and in status,
each rejected reading a marked row of the flight log (``power rejected: …``, its figures in
the text, never in the power columns), lines that did not parse named as they come.

``tick(now, in_air, px4_current_a)`` once per set-point tick; ``accepted()`` is then the
reading that may be counted and logged (None: none, stale, or rejected).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rtdpd.config import Config
from rtdpd.io.power import PowerSample, PowerSensor
from rtdpd.mission.power_check import Judgement, PowerBounds, PowerCheck
from rtdpd.physics.trim import ReducedModel

#: A warning again for the same kind of trouble only every this many rejected readings.
REPEAT_EVERY = 100


class PowerWatch:
    def __init__(
        self, sensor: PowerSensor, cfg: Config, model: ReducedModel, rho_kgm3: float,
        log: Callable[..., None], *, now_s: float,
    ) -> None:  # fmt: skip
        self.sensor = sensor
        self.backend = cfg.power.backend
        bounds = PowerBounds.from_model(model, rho_kgm3, cfg.power)
        self.check = PowerCheck(bounds, cfg.power, compare_px4=self.backend != "mavlink", started_s=now_s)
        self.enabled = self.backend != "none"
        self.problem: str | None = None  # the sensor's trouble now (status shows it)
        self._kind: str | None = None
        self._log = log
        self._accepted: PowerSample | None = None
        self._bad_lines = 0
        self._marks: list[str] = []
        self._marked_t: float | None = None
        self._good_since: float | None = None

    def tick(
        self, now: float, *, in_air: bool, px4_current_a: float | None, px4_t_s: float | None = None
    ) -> PowerSample | None:
        """Judge the newest reading (``in_air``: flying, so hover power at least; PX4's current and
        when it came); the plausible fresh one, or None."""
        self._accepted = None
        if not self.enabled:
            return None
        self._note_bad_lines()
        latest = self.sensor.latest
        lost = self.check.stale(now, latest.t_s if latest is not None else None)
        if lost is not None:
            self._trouble(lost, now)
        if lost is not None or latest is None:  # lost, or none yet (starting up)
            return None
        verdict = self.check.judge(latest.t_s, latest.voltage_v, latest.current_a, in_air=in_air,
                                   px4_current_a=px4_current_a, px4_t_s=px4_t_s)  # fmt: skip
        if not verdict.accepted:
            self._trouble(verdict, now)
            if latest.t_s != self._marked_t:  # one mark per rejected reading
                self._marked_t = latest.t_s
                self._marks.append(f"power rejected: {verdict.reason}")
            return None
        self._recovered(now)
        self._accepted = latest
        return latest

    def accepted(self) -> PowerSample | None:
        return self._accepted

    def take_marks(self) -> list[str]:
        """The flight-log marks of readings rejected since the last call."""
        marks, self._marks = self._marks, []
        return marks

    def status(self) -> dict[str, Any]:
        return {"backend": self.backend, "ok": self.problem is None, "problem": self.problem,
                "rejected_readings": self.check.rejected, "bad_lines": self._bad_lines}  # fmt: skip

    def _trouble(self, verdict: Judgement, now: float) -> None:
        self._good_since = None
        repeat = verdict.kind == "range" and self.check.rejected % REPEAT_EVERY == 0
        if verdict.kind != self._kind or repeat:
            self._log("power.implausible" if verdict.kind != "stale" else "power.lost", level="warning",
                      reason=verdict.reason, rejected=self.check.rejected, backend=self.backend)  # fmt: skip
        self._kind, self.problem = verdict.kind, verdict.reason

    def _recovered(self, now: float) -> None:
        """Plausible readings for ``stale_after_s`` clear the trouble (a flapping sensor stays flagged)."""
        if self.problem is None:
            return
        self._good_since = now if self._good_since is None else self._good_since
        if now - self._good_since >= self.check.cfg.stale_after_s:
            self._log("power.plausible", was=self.problem, rejected=self.check.rejected, backend=self.backend)
            self.problem = self._kind = None
            self._good_since = None

    def _note_bad_lines(self) -> None:
        """Lines that did not parse (a serial sensor's garbage): named, the first and every 100th."""
        count = int(getattr(self.sensor, "bad_lines", 0))
        if count <= self._bad_lines:
            return
        first = self._bad_lines == 0
        self._bad_lines = count
        if first or count // REPEAT_EVERY > (count - 1) // REPEAT_EVERY:
            error = self.sensor.health().error
            self._log("power.garbage", level="warning", bad_lines=count, error=error, backend=self.backend)
            if self.problem is None:
                self.problem = f"power sensor sends lines that do not parse ({count} so far): {error}"
                self._kind = "garbage"
