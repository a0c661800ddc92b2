"""The flight-log figure (the paper's Figure 15 for one of our flights): four panels of one log.

Split from :mod:`rtdpd.plots` (which re-exports :func:`plot_flight_log`): the trajectory, speed,
power/energy and progress panels each draw from one parsed :class:`_FlightLog`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rtdpd import plot_marks
from rtdpd.errors import PlotError
from rtdpd.plot_figure import new_figure, save_figure
from rtdpd.plot_legends import GridLayout, LegendSpec, clear_top, legends_below_grid

if TYPE_CHECKING:
    from rtdpd.io.ulog import UlogOverlay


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


def _column(log: dict[str, list[Any]], name: str) -> np.ndarray:
    return np.array([np.nan if v is None or isinstance(v, str) else v for v in log.get(name, [])], dtype=float)


@dataclass
class _FlightLog:
    """One flight log's columns as the panels read them (NaN where a row has no value)."""

    log: dict[str, list[Any]]
    t: np.ndarray
    north: np.ndarray
    east: np.ndarray
    phases: list[str]
    marks: list[Any]
    first_goal: Any
    a: np.ndarray | None
    i_a: int | None

    def col(self, name: str) -> np.ndarray:
        return _column(self.log, name)

    @classmethod
    def read(cls, log: dict[str, list[Any]], source: str | None) -> _FlightLog:
        t = _column(log, "t_s")
        if t.size == 0:
            raise PlotError(f"{source or 'the flight log'}: the flight log has no rows")
        north, east = _column(log, "north_m"), _column(log, "east_m")
        phases = [p if isinstance(p, str) else "" for p in log.get("phase", [""] * t.size)]
        marks, first_goal = _marks(log, t)
        transport = [i for i, p in enumerate(phases) if p not in ("", "takeoff", "connecting", "idle")]
        i_a = next((i for i in transport if np.isfinite(north[i])), None)
        a = np.array([north[i_a], east[i_a]]) if i_a is not None else None
        return cls(log, t, north, east, phases, marks, first_goal, a, i_a)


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
    f = _FlightLog.read(_thinned(log, MAX_PLOT_ROWS), source)
    axes = fig.subplots(2, 2)
    ret_rows = plot_marks.return_rows(f.log.get("leg") or [], f.t.size)
    found = plot_marks.releases(f.log.get("event") or [], f.t)
    goals = _trajectory_panel(axes[0, 0], f, ret_rows, found)
    offset = _boot_offset(f.col("autopilot_time_s"), f.t, f.log.get("utc", []), ulog) if ulog is not None else None
    _speed_panel(axes[0, 1], f, ulog, offset)
    measured, twin = _power_panel(axes[1, 0], f, ulog, offset)
    _progress_panel(axes[1, 1], f, goals)
    time_axes = (axes[0, 1], axes[1, 0], axes[1, 1])
    # take-off and landing shaded on every time panel (the transport's energy excludes them)
    # (their legend entries in (b)'s legend only: the time panels share them)
    spans = _phase_spans(f.t, f.phases)
    for axis in time_axes:
        for name, t0, t1 in spans:
            colour = "tab:olive" if name == "takeoff" else "tab:cyan"
            label = ("take-off" if name == "takeoff" else "landing") if axis is axes[0, 1] else None
            axis.axvspan(t0, t1, color=colour, alpha=0.12, lw=0, label=label)
    back_span = plot_marks.return_span(f.t, f.phases, ret_rows)
    plot_marks.draw_time_marks(time_axes, axes[0, 1], found, back_span)
    _change_marks(time_axes, f)
    for axis in axes.ravel():
        axis.grid(alpha=0.3)
    # Every legend in a band of its own under its panel: none covers data. The note rides on
    # the power panel's legend as its title, so the two can never overlap.
    note = None if measured else "current unknown: energy is the model's prediction"
    specs = [LegendSpec(axis, *axis.get_legend_handles_labels()) for axis in (axes[0, 0], axes[0, 1], axes[1, 1])]
    power_legend = LegendSpec(axes[1, 0], *ax_handles(axes[1, 0], twin), title=note, title_colour="tab:red")
    legends_below_grid(fig, [specs[:2], [power_legend, specs[2]]], GridLayout())
    fig.suptitle(title or _flight_title(f.log, f.col("lambda"), goals, f.a))
    if source:
        fig.text(0.995, 0.995, Path(source).name, ha="right", va="top", fontsize=7, color="grey")
    save_figure(fig, path)
    return fig


def _trajectory_panel(ax: Any, f: _FlightLog, ret_rows: Any, found: Any) -> list[tuple[int, np.ndarray]]:
    """(a): the track, A, B (and every moved B); returns the goals as (row, NE) for the other panels."""
    north, east, t, a = f.north, f.east, f.t, f.a
    plot_marks.draw_track(ax, north, east, ret_rows)
    goals: list[tuple[int, np.ndarray]] = []
    if a is not None:
        ax.plot(a[1], a[0], "o", color="black", ms=7, label="A (start)")
        ax.annotate("A", (a[1], a[0]), xytext=(6, 6), textcoords="offset points", weight="bold")
        if f.first_goal is not None and f.i_a is not None:
            goals.append((f.i_a, a + np.array(f.first_goal)))
        for ti, _, _, moved in f.marks:
            if moved is not None:
                goals.append((int(np.searchsorted(t, ti)), a + np.array(moved)))
        for k, (_, b) in enumerate(goals):
            last = k == len(goals) - 1
            ax.plot(b[1], b[0], "*" if last else "x", color="tab:red" if last else "grey", ms=12 if last else 9,
                    label="B (goal)" if last and k == 0 else ("B, moved" if last else "B, first goal"))  # fmt: skip
            ax.annotate("B" if last else "B₀", (b[1], b[0]), xytext=(6, -12), textcoords="offset points", weight="bold")
    changed_at = [int(np.searchsorted(t, ti)) for ti, kind, _, _ in f.marks if kind == "goal"]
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
    return goals


def _speed_panel(ax: Any, f: _FlightLog, ulog: UlogOverlay | None, offset: float | None) -> None:
    """(b): flown speed, the set-point, and PX4's own speed from a ULog."""
    t = f.t
    ax.plot(t, np.hypot(f.col("v_north_mps"), f.col("v_east_mps")), label="flown")
    sp = np.hypot(f.col("sp_north_mps"), f.col("sp_east_mps"))
    if np.isfinite(sp).any():
        ax.plot(t, sp, label="set-point", alpha=0.7)
    if ulog is not None and offset is not None and ulog.speed_t_s.size:
        ax.plot(ulog.speed_t_s - offset, ulog.speed_mps, color="tab:green", lw=0.8, alpha=0.8,
                label=f"PX4 ({_short(ulog.name)})")  # fmt: skip
    ax.set_xlabel("time since the mission start (s)")
    ax.set_ylabel("horizontal speed (m/s)")
    ax.set_title("(b) speed")


def _power_panel(ax: Any, f: _FlightLog, ulog: UlogOverlay | None, offset: float | None) -> tuple[bool, Any]:
    """(c): measured and model power, energy on a twin axis; returns (measured?, the twin axis)."""
    t = f.t
    power, model_power = f.col("power_w"), f.col("predicted_power_w")
    energy, model_energy = f.col("energy_j"), f.col("predicted_energy_j")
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
    return measured, twin


def _progress_panel(ax: Any, f: _FlightLog, goals: list[tuple[int, np.ndarray]]) -> None:
    """(d): along-track progress from A, with the replans marked by sweep kind."""
    t, north, east = f.t, f.north, f.east
    if f.a is not None and goals:
        s = _along_track(north, east, f.a, goals)
        ax.plot(t, s, color="grey", label="along-track distance")
        ax.set_ylabel("distance along the track from A (m)")
    else:  # no transport (or an older log without the goal): the distance from the first fix
        ok = np.flatnonzero(np.isfinite(north))
        s = np.hypot(north - north[ok[0]], east - east[ok[0]]) if ok.size else np.full(t.shape, np.nan)
        ax.plot(t, s, color="grey", label="distance from the first position")
        ax.set_ylabel("distance (m)")
    kinds: dict[str, list[int]] = {"tab:blue": [], "tab:red": []}
    for i, ev in enumerate(f.log.get("event", [])):
        if isinstance(ev, str) and ev.startswith("replan") and np.isfinite(s[i]):
            kinds["tab:red" if f.phases[i] == "final horizon" else "tab:blue"].append(i)
    for colour, rows in kinds.items():  # one artist per kind, however many replans
        if rows:
            ax.plot(t[rows], s[rows], "o", ms=3, color=colour, ls="none")
    if kinds["tab:blue"]:
        ax.plot([], [], "o", color="tab:blue", label="replan: sweep with terminal cost")
    if kinds["tab:red"]:
        ax.plot([], [], "o", color="tab:red", label="replan: finite-stage sweep")
    ax.set_xlabel("time since the mission start (s)")
    ax.set_title("(d) progress and replans")


def _change_marks(time_axes: tuple[Any, Any, Any], f: _FlightLog) -> None:
    """Goal and λ changes on every time panel; one legend entry per kind (in the speed panel's)."""
    styles = {"goal": ("tab:purple", "goal changed"), "lambda": ("tab:brown", "λ changed")}
    first, last_axis = time_axes[0], time_axes[-1]
    t = f.t
    for axis in time_axes:
        seen: set[str] = set()
        stack, last_t, deepest = 0, -np.inf, -1
        span = float(np.nanmax(t) - np.nanmin(t)) or 1.0
        for ti, kind, label, _ in f.marks:
            colour, name = styles[kind]
            named = kind not in seen and axis is first
            axis.axvline(ti, color=colour, ls=":", lw=1.2, label=name if named else None)
            seen.add(kind)
            if axis is last_axis:  # labels of changes close in time stack downwards (8 deep at most)
                stack = (stack + 1) % 8 if ti - last_t < 0.15 * span else 0
                last_t, deepest = ti, max(deepest, stack)
                axis.annotate(label, (ti, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12 - 11 * stack),
                              textcoords="offset points", fontsize=8, color=colour)  # fmt: skip
        if deepest >= 0:  # the labels in a band of their own above the progress
            clear_top(axis, 16 + 11 * deepest, GridLayout().axes_height_in)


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
