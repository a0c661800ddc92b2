"""Figures: velocity profiles and a sweep's search space (the paper's Figure 4).

matplotlib is an optional extra (``pip install 'rtdpd[plot]'``); it is imported only here,
with the non-interactive Agg backend, so a headless companion computer can draw files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rtdpd.plot_figure import new_figure as new_figure
from rtdpd.plot_figure import save_figure as save_figure
from rtdpd.plot_flight import MAX_PLOT_ROWS as MAX_PLOT_ROWS
from rtdpd.plot_flight import plot_flight_log as plot_flight_log
from rtdpd.plot_legends import legend_below_figure

if TYPE_CHECKING:
    from rtdpd.planner import JourneyResult, TransitionTables
    from rtdpd.sim import SimResult


def plot_profile(journeys: Sequence[JourneyResult], path: str | Path, title: str = "") -> Any:
    """Speed over distance and over time for one or more λ; returns the Figure."""
    fig = new_figure(figsize=(11, 4))
    ax_s, ax_t = fig.subplots(1, 2)
    for j in journeys:
        label = f"λ = {j.lam:g}: {j.time_s:.1f} s, {j.energy_j / 1000:.1f} kJ"
        ax_s.plot(j.s_m, j.v_mps, label=label)
        ax_t.plot(j.t_s, j.v_mps, label=label)
    ax_s.set_xlabel("distance (m)")
    ax_t.set_xlabel("time (s)")
    for ax in (ax_s, ax_t):
        ax.set_ylabel("speed (m/s)")
        ax.grid(alpha=0.3)
    legend_below_figure(fig, [ax_s])  # under the panels: a legend inside hides a profile
    if title:
        fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_search_space(v0_mps: float, stage_tables: Sequence[TransitionTables], lam: float, path: str | Path) -> Any:
    """Every feasible transition of one final-horizon sweep, coloured and widened by the
    cumulative cost of reaching its end (Figure 4), with the optimal path on top; returns the Figure."""
    from matplotlib.collections import LineCollection

    from rtdpd.planner.sweep import cost_to_arrive, sweep
    from rtdpd.planner.tables import start_row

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
    fig = new_figure(figsize=(9, 5))
    ax = fig.subplots()
    lines = LineCollection(segments, array=norm, cmap="coolwarm", linewidths=0.3 + 2.5 * norm, alpha=0.6)
    ax.add_collection(lines)
    ax.plot(x, result.policy_mps, color="black", lw=2.5, marker="o", label=f"optimal policy, cost {result.cost:.3f}")
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(-0.05 * speeds[-1], speeds[-1] * 1.05)
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("velocity state (m/s)")
    ax.set_title(f"DP search space, λ = {lam:g}, Δv = {stage_tables[0].grid.dv_mps:g} m/s, final state 0 m/s")
    fig.colorbar(lines, ax=ax, label="normalised cumulative cost")
    legend_below_figure(fig, [ax], ncol=1)  # the transitions fill the whole panel
    save_figure(fig, path)
    return fig


def plot_flights(
    results: Sequence[SimResult], path: str | Path, title: str = "", *, goal_change_s: float | None = None
) -> Any:
    """The panels of Figure 8: trajectory, velocity, pitch, drag force and energy over time;
    ``goal_change_s`` (``simulate --goal-change``) is marked on every panel. Returns the Figure."""
    fig = new_figure(figsize=(9, 13))
    axes = fig.subplots(5, 1, sharex=True)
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
        if goal_change_s is not None:
            ax.axvline(goal_change_s, color="tab:purple", ls=":", lw=1.2, label="goal changed")
    legend_below_figure(fig, [axes[0]])  # under the panels, where no flight is drawn
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    save_figure(fig, path)
    return fig


