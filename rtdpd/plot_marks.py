"""A delivery's marks on the flight plot, from the flight log's columns: the payload's release
(the ``released:`` row of the gripper at B, ``payload released …`` of an operator's release,
``release failed: …``), the legs (the ``leg`` column: outbound, return) and where the vehicle
was when the goal changed."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Releases marked at most (a mission has one or two; a hostile log may have thousands).
MAX_RELEASES = 10

RELEASE_STYLE = {True: ("tab:green", "payload released"), False: ("tab:red", "release failed")}
RETURN_COLOUR = "tab:purple"
RETURN_LABEL = "return leg (to A)"


@dataclass(frozen=True)
class Release:
    t_s: float
    row: int
    ok: bool  # False: the gripper did not let go (the vehicle comes home with the payload)


def releases(events: Sequence[Any], t: np.ndarray) -> list[Release]:
    """The release rows of the event column, in order (at most :data:`MAX_RELEASES`)."""
    out: list[Release] = []
    for i, ev in enumerate(events):
        if not isinstance(ev, str) or i >= t.size or not np.isfinite(t[i]):
            continue
        if ev.startswith(("released:", "payload released")):
            out.append(Release(float(t[i]), i, True))
        elif ev.startswith("release failed"):
            out.append(Release(float(t[i]), i, False))
        if len(out) == MAX_RELEASES:
            break
    return out


def return_rows(legs: Sequence[Any], n: int) -> tuple[int, int] | None:
    """The rows ``[first, last]`` of the return leg (the ``leg`` column says ``return``), or None."""
    rows = [i for i, g in enumerate(legs[:n]) if g == "return"]
    return (rows[0], rows[-1]) if rows else None


def return_span(t: np.ndarray, phases: Sequence[str], rows: tuple[int, int] | None) -> tuple[float, float] | None:
    """The return leg's time span, up to the landing (which has its own shade)."""
    if rows is None:
        return None
    first, last = rows
    landing = next((i for i in range(first, min(last + 1, len(phases))) if phases[i] == "landing"), last + 1)
    times = t[first:landing]
    times = times[np.isfinite(times)]
    return (float(times[0]), float(times[-1])) if times.size > 1 else None


def position_at(north: np.ndarray, east: np.ndarray, row: int) -> tuple[float, float] | None:
    """(east, north) at ``row``, or at the nearest row before it with a fix (an event row may
    carry none), else the nearest after."""
    fix = np.flatnonzero(np.isfinite(north) & np.isfinite(east))
    if fix.size == 0:
        return None
    k = int(np.searchsorted(fix, row, side="right")) - 1
    i = int(fix[k]) if k >= 0 else int(fix[0])
    return float(east[i]), float(north[i])


def draw_track(ax: Any, north: np.ndarray, east: np.ndarray, rows: tuple[int, int] | None) -> None:
    """The flown track; a return leg in its own colour and style (it retraces the outbound one)."""
    if rows is None:
        ax.plot(east, north, color="tab:blue", lw=1.2, label="flown")
        return
    first, last = rows  # the return wide and pale under the outbound line, so both show where they meet
    ax.plot(east[: first + 1], north[: first + 1], color="tab:blue", lw=1.2, zorder=2.2, label="flown, outbound")
    ax.plot(east[first : last + 1], north[first : last + 1], color=RETURN_COLOUR, lw=4.5, alpha=0.35,
            solid_capstyle="butt", label="flown, return")  # fmt: skip
    if last + 1 < north.size:  # rows after the return leg (an older log's tail): as flown
        ax.plot(east[last:], north[last:], color="tab:blue", lw=1.2)


def draw_track_marks(ax: Any, north: np.ndarray, east: np.ndarray, found: list[Release], goal_rows: list[int]) -> None:
    """On the trajectory: where the payload was released (or the release failed) and where the
    vehicle was when the goal changed; one legend entry per kind."""
    for ok in (True, False):
        points = [p for r in found if r.ok is ok and (p := position_at(north, east, r.row)) is not None]
        if points:
            colour, label = RELEASE_STYLE[ok]
            xs, ys = zip(*points, strict=True)
            ax.plot(xs, ys, "o" if ok else "X", color=colour, ms=15 if ok else 10, mfc="none", mew=2, ls="none",
                    label=label)  # a ring around B's star  # fmt: skip
    points = [p for i in goal_rows if (p := position_at(north, east, i)) is not None]
    if points:
        xs, ys = zip(*points, strict=True)
        ax.plot(xs, ys, "D", color="tab:purple", ms=5, ls="none", label="goal changed here")


def draw_time_marks(axes: Sequence[Any], labelled: Any, found: list[Release], span: tuple[float, float] | None) -> None:
    """On every time panel: the return leg shaded and a line at each release; legend entries
    on ``labelled`` only (the panels share them)."""
    for axis in axes:
        named = axis is labelled
        if span is not None:
            axis.axvspan(span[0], span[1], color=RETURN_COLOUR, alpha=0.07, lw=0, label=RETURN_LABEL if named else None)
        seen: set[bool] = set()
        for r in found:
            colour, label = RELEASE_STYLE[r.ok]
            axis.axvline(r.t_s, color=colour, ls="-.", lw=1.2, label=label if named and r.ok not in seen else None)
            seen.add(r.ok)
