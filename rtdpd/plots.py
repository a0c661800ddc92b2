"""Figures: velocity profiles and a sweep's search space (the paper's Figure 4).

matplotlib is an optional extra (``pip install 'rtdpd[plot]'``); it is imported only here,
with the non-interactive Agg backend, so a headless companion computer can draw files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rtdpd.errors import PlotError

if TYPE_CHECKING:
    from rtdpd.planner import JourneyResult, TransitionTables
    from rtdpd.sim import SimResult


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotError("plotting needs matplotlib: pip install 'rtdpd[plot]'") from None
    return plt


def _save(fig: Any, path: str | Path) -> None:
    try:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    except OSError as exc:
        raise PlotError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        _pyplot().close(fig)


def plot_profile(journeys: Sequence[JourneyResult], path: str | Path, title: str = "") -> None:
    """Speed over distance and over time for one or more λ."""
    plt = _pyplot()
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(11, 4))
    for j in journeys:
        label = f"λ = {j.lam:g}: {j.time_s:.1f} s, {j.energy_j / 1000:.1f} kJ"
        ax_s.plot(j.s_m, j.v_mps, label=label)
        ax_t.plot(j.t_s, j.v_mps, label=label)
    ax_s.set_xlabel("distance (m)")
    ax_t.set_xlabel("time (s)")
    for ax in (ax_s, ax_t):
        ax.set_ylabel("speed (m/s)")
        ax.grid(alpha=0.3)
    ax_s.legend()
    if title:
        fig.suptitle(title)
    _save(fig, path)


def plot_search_space(v0_mps: float, stage_tables: Sequence[TransitionTables], lam: float, path: str | Path) -> None:
    """Every feasible transition of one final-horizon sweep, coloured and widened by the
    cumulative cost of reaching its end (Figure 4), with the optimal path on top."""
    from matplotlib.collections import LineCollection

    from rtdpd.planner.sweep import cost_to_arrive, sweep
    from rtdpd.planner.tables import start_row

    plt = _pyplot()
    result = sweep(v0_mps, stage_tables, lam, final=True)
    costs = cost_to_arrive(v0_mps, stage_tables, lam, final=True)
    speeds = stage_tables[0].speeds
    x = np.concatenate([[0.0], np.cumsum([t.env.interval_m for t in stage_tables])])
    segments: list[list[tuple[float, float]]] = []
    values: list[float] = []
    v_start, e_row, t_row = start_row(stage_tables[0], v0_mps)
    first = stage_tables[0].cost(e_row, t_row, lam)
    for j in np.flatnonzero(np.isfinite(first)):
        segments.append([(x[0], v_start), (x[1], speeds[j])])
        values.append(first[j])
    for s in range(1, len(stage_tables)):
        matrix = stage_tables[s].cost_matrix(lam)
        prev = costs[s - 1]
        total = prev[:, None] + matrix
        if s == len(stage_tables) - 1:
            total[:, 1:] = np.inf
        src, dst = np.nonzero(np.isfinite(total))
        for i, j in zip(src, dst, strict=True):
            segments.append([(x[s], speeds[i]), (x[s + 1], speeds[j])])
            values.append(total[i, j])
    vals = np.asarray(values)
    norm = (vals - vals.min()) / max(np.ptp(vals), 1e-12)
    fig, ax = plt.subplots(figsize=(9, 5))
    lines = LineCollection(segments, array=norm, cmap="coolwarm", linewidths=0.3 + 2.5 * norm, alpha=0.6)
    ax.add_collection(lines)
    ax.plot(x, result.policy_mps, color="black", lw=2.5, marker="o", label=f"optimal policy, cost {result.cost:.3f}")
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(-0.05 * speeds[-1], speeds[-1] * 1.05)
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("velocity state (m/s)")
    ax.set_title(f"DP search space, λ = {lam:g}, Δv = {stage_tables[0].grid.dv_mps:g} m/s, final state 0 m/s")
    fig.colorbar(lines, ax=ax, label="normalised cumulative cost")
    ax.legend(loc="upper right")
    _save(fig, path)


def plot_flights(results: Sequence[SimResult], path: str | Path, title: str = "") -> None:
    """The panels of Figure 8: trajectory, velocity, pitch, drag force and energy over time."""
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(9, 13), sharex=True)
    panels = (
        ("north_m", "position along track (m)", 1.0),
        ("v_north_mps", "velocity (m/s)", 1.0),
        ("pitch_deg", "pitch (deg)", 1.0),
        ("drag_n", "drag force (N)", 1.0),
        ("energy_j", "energy (kJ)", 1e-3),
    )
    for r in results:
        t = r.column("t_s")
        label = f"λ = {r.lam:g}: {r.time_s:.1f} s, {r.energy_j / 1000:.1f} kJ"
        for ax, (name, _, scale) in zip(axes, panels, strict=True):
            ax.plot(t, r.column(name) * scale, label=label, lw=1.2)
    for ax, (_, ylabel, _) in zip(axes, panels, strict=True):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    _save(fig, path)


def plot_flight_log(log: dict[str, list[Any]], path: str | Path, title: str = "") -> None:
    """The panels of Figure 15: trajectory, velocity, power and energy, along-track progress
    with the replans marked by sweep kind."""
    plt = _pyplot()

    def col(name: str) -> np.ndarray:
        return np.array([np.nan if v is None or isinstance(v, str) else v for v in log.get(name, [])], dtype=float)

    t = col("t_s")
    if t.size == 0:
        raise PlotError("the flight log has no rows")
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax = axes[0, 0]
    ax.plot(col("east_m"), col("north_m"))
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("(a) trajectory")
    ax.axis("equal")
    ax = axes[0, 1]
    ax.plot(t, np.hypot(col("v_north_mps"), col("v_east_mps")), label="flown")
    ax.plot(t, np.hypot(col("sp_north_mps"), col("sp_east_mps")), label="set-point", alpha=0.7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("(b) velocity")
    ax.legend()
    ax = axes[1, 0]
    ax.plot(t, col("power_w"), label="measured power")
    ax.plot(t, col("predicted_power_w"), label="model power", alpha=0.7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("power (W)")
    energy = col("energy_j")
    if np.isfinite(energy).any():
        twin = ax.twinx()
        twin.plot(t, energy / 1000.0, color="black", lw=1, label="energy")
        twin.set_ylabel("measured energy (kJ)")
    ax.set_title("(c) power and energy")
    ax.legend(loc="upper left")
    ax = axes[1, 1]
    north = col("north_m")
    ax.plot(t, north, color="grey")
    events = log.get("event", [])
    phases = log.get("phase", [])
    for i, ev in enumerate(events):
        if isinstance(ev, str) and ev.startswith("replan"):
            final = i < len(phases) and phases[i] == "final horizon"
            ax.plot(t[i], north[i], "o", ms=3, color="tab:red" if final else "tab:blue")
    ax.plot([], [], "o", color="tab:blue", label="sweep with terminal cost")
    ax.plot([], [], "o", color="tab:red", label="finite-stage sweep")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("north (m)")
    ax.set_title("(d) progress and replans")
    ax.legend()
    for a in axes.ravel():
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    _save(fig, path)
