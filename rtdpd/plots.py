"""Figures: velocity profiles and a sweep's search space (the paper's Figure 4).

matplotlib is an optional extra (``pip install 'rtdpd[plot]'``); it is imported only here,
with the non-interactive Agg backend, so a headless companion computer can draw files.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rtdpd import files, plot_marks
from rtdpd.errors import PlotError
from rtdpd.plot_legends import GridLayout, LegendSpec, clear_top, legend_below_figure, legends_below_grid

if TYPE_CHECKING:
    from rtdpd.io.ulog import UlogOverlay
    from rtdpd.planner import JourneyResult, TransitionTables
    from rtdpd.sim import SimResult


def new_figure(**kwargs: Any) -> Any:
    """A matplotlib Figure of its own: no pyplot, so no global figure registry to leak into and
    no GUI backend to pick. Laid out by the constrained engine unless ``layout`` says otherwise
    (the flight plot's margins are fixed: measuring every label costs more than drawing)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotError("plotting needs matplotlib: pip install 'rtdpd[plot]'") from exc
    kwargs.setdefault("layout", "constrained")
    return Figure(**kwargs)


def save_figure(fig: Any, path: str | Path) -> None:
    """The figure written whole to ``path`` (a temporary file beside it, renamed), or a
    :class:`PlotError`; the path is checked first (:func:`rtdpd.files.check_output`)."""
    try:
        real = files.check_output(path, files.PLOT_FORMATS, "plot")
        fmt = real.suffix[1:].lower()
        files.write_atomically(real, lambda fh: fig.savefig(fh, format=fmt, dpi=120))
    except OSError as exc:
        raise PlotError(f"cannot write {path}: {exc.strerror or exc}") from exc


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


_GOAL_RE = re.compile(r"goal (?:changed to )?(-?[0-9.eE+-]+) N (-?[0-9.eE+-]+) E")
_LAMBDA_RE = re.compile(r"(?:lambda changed to|λ) ([0-9.eE+-]+)")


_Mark = tuple[float, str, str, tuple[float, float] | None]  # time, kind, label, new goal (N, E of A)


#: Goal and λ changes marked at most (a real flight has a handful; a hostile log thousands).
MAX_MARKS = 40
#: Rows a flight plot draws at most (hours of the daemon's 10 Hz log); more are thinned.
MAX_PLOT_ROWS = 20_000


def _thinned(log: dict[str, list[Any]], max_rows: int) -> dict[str, list[Any]]:
    """Every k-th row, and every row with an event or a new phase, of a log longer than ``max_rows``."""
    n = max((len(v) for v in log.values()), default=0)
    if n <= max_rows:
        return log
    step = -(-n // max_rows)
    events, phases = log.get("event") or [None] * n, log.get("phase") or [None] * n
    keep = [i for i in range(n) if i % step == 0 or events[i] is not None or (i and phases[i] != phases[i - 1])]
    return {k: [v[i] for i in keep] if len(v) == n else v for k, v in log.items()}


def _marks(log: dict[str, list[Any]], t: np.ndarray) -> tuple[list[_Mark], tuple[float, float] | None]:
    """Goal and λ changes, and the first goal (north, east of A) from the acceptance event,
    all from the event column."""
    marks: list[_Mark] = []
    first_goal: tuple[float, float] | None = None
    for i, ev in enumerate(log.get("event", [])):
        if not isinstance(ev, str) or not np.isfinite(t[i]):
            continue
        g = _GOAL_RE.search(ev)
        if "mission accepted" in ev:
            if g and first_goal is None:
                first_goal = (float(g.group(1)), float(g.group(2)))
        elif ev.startswith("goal changed") and g:
            goal = (float(g.group(1)), float(g.group(2)))
            marks.append((float(t[i]), "goal", f"goal → {goal[0]:g} N {goal[1]:g} E", goal))
        elif ev.startswith("lambda changed"):
            lam = _LAMBDA_RE.search(ev)
            marks.append((float(t[i]), "lambda", f"λ → {lam.group(1)}" if lam else "λ changed", None))
    return marks[:MAX_MARKS], first_goal


def _along_track(north: np.ndarray, east: np.ndarray, a: np.ndarray, goals: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """Distance along the track (m): projected on A → B, and after each goal change on the new
    track from where the vehicle then was (as the mission replans it), continuing the count."""
    s = np.full(north.shape, np.nan)
    pos = np.column_stack([north, east])
    origin, offset = a, 0.0
    starts = [0, *[i for i, _ in goals[1:]]]
    ends = [*starts[1:], len(north)]
    for k, (i0, i1) in enumerate(zip(starts, ends, strict=True)):
        if k > 0:
            ok = np.flatnonzero(np.isfinite(s[:i0]))
            if ok.size:
                origin, offset = pos[ok[-1]], float(s[ok[-1]])
        d = goals[k][1] - origin
        u = d / max(float(np.hypot(*d)), 1e-9)
        s[i0:i1] = offset + (pos[i0:i1] - origin) @ u
    return s


def plot_flight_log(
    log: dict[str, list[Any]],
    path: str | Path,
    title: str = "",
    *,
    source: str | None = None,
    ulog: UlogOverlay | None = None,
) -> Any:
    """The panels of Figure 15 for one flight log: (a) the trajectory with A, B and any moved B,
    (b) speed, (c) power and energy, measured against the model's prediction, (d) along-track
    progress with the replans by sweep kind. Goal and λ changes are marked on the time panels;
    legend entries exist only for what is drawn, and a note says when the current is unknown.
    ``source`` (the log's file) goes in small print; ``ulog`` overlays PX4's own battery power
    and speed. Returns the (closed) Figure, whose artists tests may inspect. A log of more
    than :data:`MAX_PLOT_ROWS` rows is thinned (every event row kept) so that time and memory
    stay bounded."""
    fig = new_figure(figsize=(13, 9), layout=None)  # first: no matplotlib, no work on the log
    fig.subplots_adjust(left=0.055, right=0.945, bottom=0.06, top=0.93, wspace=0.34, hspace=0.2)
    log = _thinned(log, MAX_PLOT_ROWS)

    def col(name: str) -> np.ndarray:
        return np.array([np.nan if v is None or isinstance(v, str) else v for v in log.get(name, [])], dtype=float)

    t = col("t_s")
    if t.size == 0:
        raise PlotError(f"{source or 'the flight log'}: the flight log has no rows")
    north, east = col("north_m"), col("east_m")
    phases = [p if isinstance(p, str) else "" for p in log.get("phase", [""] * t.size)]
    lam = col("lambda")
    marks, first_goal = _marks(log, t)
    transport = [i for i, p in enumerate(phases) if p not in ("", "takeoff", "connecting", "idle")]
    i_a = next((i for i in transport if np.isfinite(north[i])), None)
    a = np.array([north[i_a], east[i_a]]) if i_a is not None else None

    axes = fig.subplots(2, 2)
    legs = log.get("leg") or []
    ret_rows = plot_marks.return_rows(legs, t.size)
    found = plot_marks.releases(log.get("event") or [], t)
    # (a) trajectory
    ax = axes[0, 0]
    plot_marks.draw_track(ax, north, east, ret_rows)
    goals: list[tuple[int, np.ndarray]] = []
    if a is not None:
        ax.plot(a[1], a[0], "o", color="black", ms=7, label="A (start)")
        ax.annotate("A", (a[1], a[0]), xytext=(6, 6), textcoords="offset points", weight="bold")
        if first_goal is not None and i_a is not None:
            goals.append((i_a, a + np.array(first_goal)))
        for ti, _, _, moved in marks:
            if moved is not None:
                goals.append((int(np.searchsorted(t, ti)), a + np.array(moved)))
        for k, (_, b) in enumerate(goals):
            last = k == len(goals) - 1
            ax.plot(b[1], b[0], "*" if last else "x", color="tab:red" if last else "grey", ms=12 if last else 9,
                    label="B (goal)" if last and k == 0 else ("B, moved" if last else "B, first goal"))  # fmt: skip
            ax.annotate("B" if last else "B₀", (b[1], b[0]), xytext=(6, -12), textcoords="offset points", weight="bold")
    changed_at = [int(np.searchsorted(t, ti)) for ti, kind, _, _ in marks if kind == "goal"]
    plot_marks.draw_track_marks(ax, north, east, found, changed_at)
    fix = np.isfinite(north) & np.isfinite(east)
    pts_n = np.concatenate([north[fix], [b[0] for _, b in goals]])
    pts_e = np.concatenate([east[fix], [b[1] for _, b in goals]])
    if pts_n.size:
        span = max(float(np.ptp(pts_n)), float(np.ptp(pts_e)), 1.0)
        pad = max(0.08 * span, 3.0)
        lo_n, hi_n = pts_n.min() - pad, pts_n.max() + pad
        lo_e, hi_e = pts_e.min() - pad, pts_e.max() + pad
        ax.set_xlim(lo_e, hi_e)
        ax.set_ylim(lo_n, hi_n)
        ratio = (hi_n - lo_n) / (hi_e - lo_e)
        if 0.25 <= ratio <= 4.0:
            ax.set_aspect("equal", adjustable="box")
        else:
            ax.text(0.02, 0.02, "axes not to scale", transform=ax.transAxes, fontsize=8, color="grey")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("(a) trajectory")
    # (b) speed
    ax = axes[0, 1]
    ax.plot(t, np.hypot(col("v_north_mps"), col("v_east_mps")), label="flown")
    sp = np.hypot(col("sp_north_mps"), col("sp_east_mps"))
    if np.isfinite(sp).any():
        ax.plot(t, sp, label="set-point", alpha=0.7)
    offset = _boot_offset(col("autopilot_time_s"), t, log.get("utc", []), ulog) if ulog is not None else None
    if ulog is not None and offset is not None and ulog.speed_t_s.size:
        ax.plot(ulog.speed_t_s - offset, ulog.speed_mps, color="tab:green", lw=0.8, alpha=0.8,
                label=f"PX4 ({_short(ulog.name)})")  # fmt: skip
    ax.set_xlabel("time since the mission start (s)")
    ax.set_ylabel("horizontal speed (m/s)")
    ax.set_title("(b) speed")
    # (c) power and energy
    ax = axes[1, 0]
    power, model_power = col("power_w"), col("predicted_power_w")
    energy, model_energy = col("energy_j"), col("predicted_energy_j")
    measured = bool(np.isfinite(power).any())
    if measured:
        ax.plot(t, power, color="tab:blue", lw=1, label="measured power (V·I)")
    if np.isfinite(model_power).any():
        ax.plot(t, model_power, color="tab:orange", lw=1, alpha=0.8, label="model power")
    if ulog is not None and offset is not None and ulog.power_t_s.size:
        ax.plot(ulog.power_t_s - offset, ulog.power_w, color="tab:green", lw=0.8, alpha=0.8,
                label=f"PX4 battery ({_short(ulog.name)})")  # fmt: skip
    ax.set_xlabel("time since the mission start (s)")
    ax.set_ylabel("power (W)")
    twin = None
    if np.isfinite(energy).any() or np.isfinite(model_energy).any():
        twin = ax.twinx()
        if np.isfinite(energy).any():
            twin.plot(t, energy / 1000.0, color="black", lw=1.2, label="measured energy")
        if np.isfinite(model_energy).any():
            twin.plot(t, model_energy / 1000.0, color="black", lw=1.2, ls="--", label="model energy")
        twin.set_ylabel("energy since the transport began (kJ)")
    ax.set_title("(c) power and energy")
    # (d) progress
    ax = axes[1, 1]
    if a is not None and goals:
        s = _along_track(north, east, a, goals)
        ax.plot(t, s, color="grey", label="along-track distance")
        ax.set_ylabel("distance along the track from A (m)")
    else:  # no transport (or an older log without the goal): the distance from the first fix
        ok = np.flatnonzero(np.isfinite(north))
        s = np.hypot(north - north[ok[0]], east - east[ok[0]]) if ok.size else np.full(t.shape, np.nan)
        ax.plot(t, s, color="grey", label="distance from the first position")
        ax.set_ylabel("distance (m)")
    kinds: dict[str, list[int]] = {"tab:blue": [], "tab:red": []}
    for i, ev in enumerate(log.get("event", [])):
        if isinstance(ev, str) and ev.startswith("replan") and np.isfinite(s[i]):
            kinds["tab:red" if phases[i] == "final horizon" else "tab:blue"].append(i)
    for colour, rows in kinds.items():  # one artist per kind, however many replans
        if rows:
            ax.plot(t[rows], s[rows], "o", ms=3, color=colour, ls="none")
    if kinds["tab:blue"]:
        ax.plot([], [], "o", color="tab:blue", label="replan: sweep with terminal cost")
    if kinds["tab:red"]:
        ax.plot([], [], "o", color="tab:red", label="replan: finite-stage sweep")
    ax.set_xlabel("time since the mission start (s)")
    ax.set_title("(d) progress and replans")
    # take-off and landing shaded on every time panel (the transport's energy excludes them)
    # (their legend entries in (b)'s legend only: the time panels share them)
    spans = _phase_spans(t, phases)
    for axis in (axes[0, 1], axes[1, 0], axes[1, 1]):
        for name, t0, t1 in spans:
            colour = "tab:olive" if name == "takeoff" else "tab:cyan"
            label = ("take-off" if name == "takeoff" else "landing") if axis is axes[0, 1] else None
            axis.axvspan(t0, t1, color=colour, alpha=0.12, lw=0, label=label)
    back_span = plot_marks.return_span(t, phases, ret_rows)
    plot_marks.draw_time_marks((axes[0, 1], axes[1, 0], axes[1, 1]), axes[0, 1], found, back_span)
    # goal and λ changes on every time panel; one legend entry per kind
    styles = {"goal": ("tab:purple", "goal changed"), "lambda": ("tab:brown", "λ changed")}
    for axis in (axes[0, 1], axes[1, 0], axes[1, 1]):
        seen: set[str] = set()
        stack, last_t, deepest = 0, -np.inf, -1
        span = float(np.nanmax(t) - np.nanmin(t)) or 1.0
        for ti, kind, label, _ in marks:
            colour, name = styles[kind]
            named = kind not in seen and axis is axes[0, 1]
            axis.axvline(ti, color=colour, ls=":", lw=1.2, label=name if named else None)
            seen.add(kind)
            if axis is axes[1, 1]:  # labels of changes close in time stack downwards (8 deep at most)
                stack = (stack + 1) % 8 if ti - last_t < 0.15 * span else 0
                last_t, deepest = ti, max(deepest, stack)
                axis.annotate(label, (ti, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12 - 11 * stack),
                              textcoords="offset points", fontsize=8, color=colour)  # fmt: skip
        if deepest >= 0:  # the labels in a band of their own above the progress
            clear_top(axis, 16 + 11 * deepest, GridLayout().axes_height_in)
    for axis in axes.ravel():
        axis.grid(alpha=0.3)
    # Every legend in a band of its own under its panel: none covers data. The note rides on
    # the power panel's legend as its title, so the two can never overlap.
    note = None if measured else "current unknown: energy is the model's prediction"
    specs = [LegendSpec(axis, *axis.get_legend_handles_labels()) for axis in (axes[0, 0], axes[0, 1], axes[1, 1])]
    power_legend = LegendSpec(axes[1, 0], *ax_handles(axes[1, 0], twin), title=note, title_colour="tab:red")
    legends_below_grid(fig, [specs[:2], [power_legend, specs[2]]], GridLayout())
    fig.suptitle(title or _flight_title(log, lam, goals, a))
    if source:
        fig.text(0.995, 0.995, Path(source).name, ha="right", va="top", fontsize=7, color="grey")
    save_figure(fig, path)
    return fig


def _short(name: str, most: int = 40) -> str:
    """A file name for a legend entry: at most ``most`` characters (the legend fits its panel)."""
    return name if len(name) <= most else name[: most - 13] + "…" + name[-12:]


def _phase_spans(t: np.ndarray, phases: list[str]) -> list[tuple[str, float, float]]:
    """(phase, start, end) of the take-off and the landing, each as one span."""
    out: list[tuple[str, float, float]] = []
    for name in ("takeoff", "landing"):
        idx = [i for i, p in enumerate(phases) if p == name and np.isfinite(t[i])]
        if len(idx) > 1:
            out.append((name, float(t[idx[0]]), float(t[idx[-1]])))
    return out


def ax_handles(ax: Any, twin: Any) -> tuple[list[Any], list[str]]:
    """The legend entries of an axis and its twin, in one list (a twin's lines are otherwise
    missing from the legend, or drawn over it)."""
    h, labels = ax.get_legend_handles_labels()
    if twin is not None:
        h2, l2 = twin.get_legend_handles_labels()
        h, labels = h + h2, labels + l2
    return h, labels


def _boot_offset(autopilot_s: np.ndarray, t: np.ndarray, utc: list[Any], ulog: UlogOverlay) -> float:
    """PX4 boot time minus mission time (s): from the autopilot-time column, else from the UTC
    column and the ULog's GPS time."""
    ok = np.isfinite(autopilot_s) & np.isfinite(t)
    if ok.any():
        return float(np.median(autopilot_s[ok] - t[ok]))
    if ulog.utc_minus_boot_s is not None:
        from datetime import datetime

        pairs = []
        for ti, u in zip(t, utc, strict=False):
            if isinstance(u, str) and u and np.isfinite(ti):
                epoch = datetime.fromisoformat(u.replace("Z", "+00:00")).timestamp()
                pairs.append(epoch - ulog.utc_minus_boot_s - ti)
        if pairs:
            return float(np.median(pairs))
    raise PlotError(
        "the flight log has no autopilot_time_s (an older rtdpd) and no UTC the ULog's GPS time could "
        "match: it cannot be lined up with the ULog"
    )


def _flight_title(log: dict[str, list[Any]], lam: np.ndarray, goals: list[tuple[int, np.ndarray]], a: Any) -> str:
    """The mission's own title: λ (per leg with a return leg), the distance A → B, the UTC date
    and time it started."""
    parts = ["rtdpd flight"]
    legs = log.get("leg") or []
    back = "return" in legs
    per_leg = []
    for name in ("outbound", "return") if back else (None,):
        rows = range(lam.size) if name is None else [i for i, g in enumerate(legs[: lam.size]) if g == name]
        lams = [lam[i] for i in rows if np.isfinite(lam[i])]
        if lams:
            first, last = lams[0], lams[-1]
            per_leg.append(f"{first:g}" + (f" → {last:g}" if last != first else "") + (f" {name}" if name else ""))
    if per_leg:
        parts.append("λ = " + ", ".join(per_leg))
    if goals and a is not None:
        parts.append(f"{float(np.hypot(*(goals[0][1] - a))):.0f} m to B" + (" and back" if back else ""))
        if len(goals) > 1:
            parts[-1] += f" (moved: {float(np.hypot(*(goals[-1][1] - a))):.0f} m)"
    utc = next((u for u in log.get("utc", []) if isinstance(u, str) and u), None)
    if utc:
        parts.append(utc[:16].replace("T", " ") + " UTC")
    return ", ".join(parts)
