"""The mission's flight log: opening it, its rows, and what its closing leaves in the summary.

One place writes rows, so every row carries the same columns whoever asks for it (the
set-point loop's rate, a transition, a leg's start or end, the landing's logger).
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.io.flightlog import FlightLog, utc_iso
from rtdpd.service.state import COUNTED
from rtdpd.service.summary import MissionRun

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

#: Columns named in the order the flight log's CSV has always had them.
_POS = ("north_m", "east_m", "down_m")
_VEL = ("v_north_mps", "v_east_mps", "v_down_mps")
_SP = ("sp_north_mps", "sp_east_mps", "sp_down_mps")


def log_row(d: Daemon, event: str | None = None, *, position: bool = True, run: MissionRun | None = None,
            **extra: Any) -> None:  # fmt: skip
    """One flight-log row; ``run`` defaults to the current mission (the landing logger passes its own)."""
    run = run or d.run
    log = run.log if run is not None else None
    if log is None or run is None:
        return
    m = run.mission
    now = clock.now()
    # While the mission flies only positions its guard accepted are logged; before it (take-off)
    # and after it (landing) the guard has no say.
    good = m.guard.last_good if m is not None and run.summary is None else d.link.sample
    row: dict[str, Any] = {
        "t_s": max(0.0, now - run.accepted_s),
        "phase": "landing" if run.summary is not None else d.sm.state.value,
        "utc": utc_iso(),
        "autopilot_time_s": d.autopilot_clock.boot_s(now),
    }
    if good is not None and position:
        row.update(zip(_POS, good.position_ned_m, strict=True))
        row.update(zip(_VEL, good.velocity_ned_mps, strict=True))
    sp = d.setpoint
    if sp is not None:
        row.update(zip(_SP, sp.velocity_ned_mps, strict=True))
    latest = d._power_watch.accepted() if d._power_watch is not None else None  # rejected: marked
    if latest is not None:
        row.update(voltage_v=latest.voltage_v, current_a=latest.current_a, power_w=latest.power_w)
    row["energy_j"] = run.energy.energy_j if run.energy.covered_s > 0 else None
    row["battery_pct"] = d.link.snapshot().battery_pct
    me = run.model_energy
    if me is not None and me.covered_s > 0:
        if run.summary is None and d.sm.state in COUNTED:
            row["predicted_power_w"] = me.power_w  # only where it is integrated, as the measurement
        row["predicted_energy_j"] = me.energy_j
    if m is not None:
        row["lambda"] = m.lam
    if run.leg is not None:
        row["leg"] = run.leg.name
    if event is not None:
        row["event"] = event
    row.update(extra)
    log.write(row)


def log_closed(d: Daemon, log: FlightLog, run: MissionRun, ok: bool) -> None:
    """The log's own figures in the last summary (status) and, when rows were lost or the
    summary file could not be written, in the journal: never only in a file that is not there."""
    figures = log.figures()
    if d.last_summary is not None and run.summary is not None and d.last_summary is run.summary:
        d.last_summary = run.summary = {**run.summary, **figures}
    if not ok:
        d.log_error = log.summary_error or d.log_error
        d.log("flightlog.summary_failed", level="error", path=str(log.summary_path), reason=log.summary_error,
              **figures)  # fmt: skip
    elif figures["log_rows_lost"]:
        d.log("flightlog.rows_lost", level="warning", **figures)


def log_failed_threadsafe(d: Daemon, message: str) -> None:
    """The log writer's thread reports a failed write: the loop records it."""
    loop = d._loop
    if loop is not None:
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(log_failed, d, message)


def log_failed(d: Daemon, message: str) -> None:
    d.log_error = message
    d.log("flightlog.write_failed", level="error", error=message)
