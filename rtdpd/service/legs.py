"""Leg accounting: a leg begins (its mission, payload and model mass) and ends (its figures frozen),
each said once in the journal and in the flight log, with the energy check of a finished leg."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rtdpd.mission import TransportMission
from rtdpd.mission.energy_mismatch import mismatch as energy_mismatch
from rtdpd.service.flight_rows import log_row
from rtdpd.service.summary import Leg, MissionRun, leg_figures

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


def kj(energy_j: float | None) -> str:
    return f"{energy_j / 1000.0:.2f} kJ" if energy_j is not None else "unknown"


def begin_leg(d: Daemon, run: MissionRun, name: str, mission: TransportMission, *, payload: bool) -> None:
    mass = mission.planner.model.mass_kg
    run.legs.append(Leg.begin(run, name, mission, payload=payload, mass_kg=mass))
    d.log("leg.start", leg=name, **{"lambda": mission.lam}, payload=payload, mass_kg=round(mass, 4))
    log_row(d, f"leg.start: {name}, λ {mission.lam:g}, {'with' if payload else 'without'} the payload, "
               f"model {mass:.3f} kg")  # fmt: skip


def end_leg(d: Daemon, run: MissionRun) -> None:
    """Freeze the current leg's figures (once) and say so in the journal and the flight log."""
    leg = run.leg
    if leg is None or leg.ended_s is not None:
        return
    leg.end(run)
    fig = leg_figures(run, leg)
    d.log("leg.end", **{k: v for k, v in fig.items() if v is not None})
    log_row(d, f"leg.end: {leg.name}, λ {fig['lambda']:g}, {fig['time_s']:.1f} s, measured "
               f"{kj(fig['energy_measured_j'])}, predicted {kj(fig['energy_predicted_j'])}")  # fmt: skip
    watch = d._power_watch
    sensor_ok = watch is None or watch.problem is None  # not flagged implausible now
    off = energy_mismatch(fig, d.cfg.power.energy_mismatch_pct) if sensor_ok else None
    if off is not None:  # trustworthy figures only; the leg.end above stays info
        figures = {k: fig[k] for k in ("energy_measured_j", "energy_predicted_j", "payload", "mass_kg")}
        d.log("energy.mismatch", level="warning", leg=leg.name, message=off, **figures)
        log_row(d, f"energy.mismatch: {off}")
