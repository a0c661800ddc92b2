"""The flight plot's legends never cover data, and a delivery's plot marks the release, the legs
and the goal changes. Geometry is checked on the drawn artists' display coordinates."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_flightplot import without_pixels, write_log  # the flight-plot tests' own helpers

from rtdpd.io.flightlog import read_flight_log

pytest.importorskip("matplotlib")

from matplotlib.lines import Line2D
from matplotlib.text import Annotation

from rtdpd.plots import plot_flight_log


@pytest.fixture(autouse=True)
def laid_out_not_rasterised(monkeypatch: pytest.MonkeyPatch) -> None:
    """The geometry is what these tests read; the PNG itself is test_flightplot's."""
    without_pixels(monkeypatch)


DATA = Path(__file__).parent / "data"
#: A delivery the daemon flew on the test vehicle (40 m north, release at B, return leg to A,
#: land): the flight log as written, replans on both legs.
DELIVERY = DATA / "flight_delivery_return.csv"


def mission_rows(*, goal: tuple[float, float] = (60.0, 0.0), release: str | None = None, back: bool = False,
                 goal_change: tuple[float, tuple[float, float]] | None = None,
                 lam_change: tuple[float, float] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """The daemon's rows of one mission at 10 Hz: take-off, transport (replans every 0.4 s),
    hover at B, optionally a release (``ok``, ``failed``, ``operator``) and a return leg to A,
    landing. Changes are (time after the transport start, value)."""
    rows: list[dict[str, Any]] = [
        {"t_s": 0.0, "phase": "takeoff", "event": f"takeoff: mission accepted: λ 0.7, goal {goal[0]:g} N {goal[1]:g} E"}
    ]
    for k in range(1, 25):
        rows.append({"t_s": 0.1 * k, "phase": "takeoff", "north_m": 0.0, "east_m": 0.0, "down_m": -k / 2.4})
    state = {"t": 2.5, "n": 0.0, "e": 0.0, "v": 0.0, "lam": 0.7, "energy": 0.0}

    def fly(leg: str, target: tuple[float, float], changes: bool) -> None:
        start, k, aim = state["t"], 0, target
        rows.append({"t_s": start, "phase": "transport", "leg": leg, "north_m": state["n"], "east_m": state["e"],
                     "event": f"leg.start: {leg}, λ {state['lam']:g}"})  # fmt: skip
        while True:
            k += 1
            state["t"] += 0.1
            if changes and goal_change and k == round(goal_change[0] * 10):
                aim = goal_change[1]
                rows.append({"t_s": state["t"], "phase": "transport", "leg": leg,
                             "event": f"goal changed to {aim[0]:g} N {aim[1]:g} E"})  # fmt: skip
            if changes and lam_change and k == round(lam_change[0] * 10):
                state["lam"] = lam_change[1]
                rows.append({"t_s": state["t"], "phase": "transport", "leg": leg,
                             "event": f"lambda changed to {lam_change[1]:g}"})  # fmt: skip
            dn, de = aim[0] - state["n"], aim[1] - state["e"]
            d = math.hypot(dn, de)
            if d < 0.05:
                break
            state["v"] = min(state["v"] + 0.3, 8.0, math.sqrt(2.0 * 3.0 * d))
            step = min(0.1 * state["v"], d)
            state["n"] += step * dn / d
            state["e"] += step * de / d
            state["energy"] += 70.0
            row: dict[str, Any] = {
                "t_s": state["t"], "phase": "final horizon" if d < 15 else "transport", "leg": leg,
                "north_m": state["n"], "east_m": state["e"], "down_m": -10.0,
                "v_north_mps": state["v"] * dn / d, "v_east_mps": state["v"] * de / d,
                "power_w": 700.0, "energy_j": state["energy"], "predicted_power_w": 680.0,
                "predicted_energy_j": state["energy"] * 0.97, "lambda": state["lam"],
            }  # fmt: skip
            if k % 4 == 0:
                row["event"] = f"replan at boundary {k // 4}"
            rows.append(row)
        for _ in range(20):  # hover
            state["t"] += 0.1
            rows.append({"t_s": state["t"], "phase": "hover at B", "leg": leg, "north_m": state["n"],
                         "east_m": state["e"], "down_m": -10.0, "lambda": state["lam"]})  # fmt: skip

    fly("outbound", goal, True)
    if release is not None:
        text = {"ok": "released: RELEASED; waiting 1.2 s for the EPM", "operator": "payload released at B (operator)",
                "failed": "release failed: no answer; not released: returning with the payload"}[release]  # fmt: skip
        state["t"] += 0.1
        rows.append({"t_s": state["t"], "phase": "releasing payload", "leg": "outbound", "event": text})
    if back:
        fly("return", (0.0, 0.0), False)
    leg = "return" if back else "outbound"
    for k in range(30):
        rows.append({"t_s": state["t"] + 0.1 * (k + 1), "phase": "landing", "leg": leg, "north_m": state["n"],
                     "east_m": state["e"], "down_m": -10.0 + k / 3})  # fmt: skip
    return rows


def _renderer(fig: Any) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    return canvas.get_renderer()


def _legends(fig: Any) -> list[Any]:
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]


def _drawn_points(fig: Any) -> list[tuple[str, np.ndarray, float]]:
    """(what, display points, marker radius px) of every line and marker drawn inside its axes
    (vertical marks span the panel and are drawn too: their visible length is checked as well)."""
    out = []
    for ax in fig.axes:
        box = ax.get_window_extent()
        for line in ax.lines:
            if not line.get_visible():
                continue
            xy = np.asarray(line.get_xydata(), dtype=float)
            xy = xy[np.isfinite(xy).all(axis=1)]
            if xy.size == 0:
                continue
            vertical = xy.shape[0] == 2 and len(set(xy[:, 0])) == 1
            if vertical:  # axvline: a vertical segment, sampled
                xy = np.column_stack([np.full(50, xy[0, 0]), np.linspace(xy[0, 1], xy[1, 1], 50)])
            pts = line.get_transform().transform(xy)
            inside = (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)
            radius = 0.0 if line.get_marker() in (None, "None", "", " ") else line.get_markersize() * fig.dpi / 144
            kind = "vertical mark " if vertical else ""
            out.append((f"{kind}{line.get_label()} in {ax.get_title() or 'twin'}", pts[inside], radius))
    return out


def assert_no_legend_covers_data(fig: Any) -> None:
    renderer = _renderer(fig)
    legends = _legends(fig)
    assert legends, "the plot has legends"
    fig_box = fig.bbox
    for legend in legends:
        box = legend.get_window_extent(renderer)
        assert fig_box.x0 <= box.x0 and box.x1 <= fig_box.x1 and fig_box.y0 <= box.y0, "legend cut off"
        for what, pts, r in _drawn_points(fig):
            hit = (
                (pts[:, 0] >= box.x0 - r)
                & (pts[:, 0] <= box.x1 + r)
                & (pts[:, 1] >= box.y0 - r)
                & (pts[:, 1] <= box.y1 + r)
            )
            assert not hit.any(), f"a legend covers {what} at {pts[hit][:3]}"
        for ax in fig.axes:  # nor any panel, its labels or the texts on it (A, B, the changes)
            assert not box.overlaps(ax.get_window_extent()), f"a legend overlaps the panel {ax.get_title()}"
            texts = [ax.xaxis.label, ax.title, *ax.texts]
            for text in texts:
                if text.get_text() and not isinstance(text, Annotation):
                    assert not box.overlaps(text.get_window_extent(renderer)), f"a legend covers {text.get_text()!r}"
    for a in legends:  # nor each other
        for b in legends:
            if a is not b:
                assert not a.get_window_extent(renderer).overlaps(b.get_window_extent(renderer))


def legend_labels(fig: Any) -> list[str]:
    return [t.get_text() for legend in _legends(fig) for t in legend.get_texts()]


def test_the_daemons_delivery_plot_marks_release_and_legs_and_no_legend_covers_data(tmp_path: Path) -> None:
    log = read_flight_log(DELIVERY)
    fig = plot_flight_log(log, tmp_path / "delivery.png", source=str(DELIVERY))
    assert_no_legend_covers_data(fig)
    labels = legend_labels(fig)
    marks = {"flown, outbound", "flown, return", "payload released", "return leg (to A)", "A (start)", "B (goal)"}
    assert marks <= set(labels)
    for legend in _legends(fig):  # an entry once, however many panels draw it: the time panels share one legend
        names = [t.get_text() for t in legend.get_texts()]
        assert len(names) == len(set(names)), names
    assert labels.count("return leg (to A)") == 1 and labels.count("payload released") == 2  # the track's ring, too
    title = fig._suptitle.get_text()
    assert "λ = 0.7 outbound, 0.5 return" in title and "40 m to B and back" in title
    events = log["event"]
    released = next(t for t, e in zip(log["t_s"], events, strict=True) if isinstance(e, str) and e[:8] == "released")
    ret = next(t for t, g in zip(log["t_s"], log["leg"], strict=True) if g == "return")
    landing = next(t for t, p, g in zip(log["t_s"], log["phase"], log["leg"], strict=True)
                   if g == "return" and p == "landing")  # fmt: skip
    for ax in fig.axes[1:4]:  # the time panels (the twin of (c) is the fifth axes)
        marks = [ln for ln in ax.lines if ln.get_label() != "_nolegend_" and ln.get_linestyle() == "-."]
        assert [ln.get_xdata()[0] for ln in marks] == [pytest.approx(released)]
        shade = [p for p in ax.patches if p.get_facecolor()[:3] == pytest.approx((0.580, 0.404, 0.741), abs=1e-2)]
        assert len(shade) == 1
        x0, x1 = shade[0].get_x(), shade[0].get_x() + shade[0].get_width()
        assert x0 == pytest.approx(ret) and x1 < landing  # the return leg, up to the landing's own shade
    ring = next(ln for ln in fig.axes[0].lines if ln.get_label() == "payload released")
    assert ring.get_ydata()[0] == pytest.approx(40.0, abs=0.2) and abs(ring.get_xdata()[0]) < 0.2  # at B
    # Both legs' replans are drawn, inside the progress panel.
    replans = [ln for ln in fig.axes[3].lines if ln.get_marker() == "o" and len(ln.get_xdata())]
    assert sum(int(np.sum(np.asarray(ln.get_xdata()) > ret)) for ln in replans) > 10


@pytest.mark.parametrize(
    "case",
    [
        {"release": "ok", "back": True},
        {"release": "failed", "back": True},
        {"release": "operator", "back": False, "goal": (0.0, -70.0)},  # west: the track is wide, not tall
        {"goal_change": (3.0, (60.0, 25.0)), "lam_change": (5.0, 0.3)},
        {"goal_change": (2.0, (-20.0, 5.0)), "goal": (80.0, 0.0)},  # B moved behind A: the first B far out
        {"goal_change": (7.0, (62.0, 4.0)), "lam_change": (7.2, 0.3)},  # late: the labels over the progress's top
    ],
    ids=["delivery", "release-failed", "operator-release-west", "goal-and-lambda", "goal-behind", "late-changes"],
)
def test_no_legend_covers_data(tmp_path: Path, case: dict[str, Any]) -> None:
    path = write_log(tmp_path, "f", mission_rows(**case))
    fig = plot_flight_log(read_flight_log(path), tmp_path / "f.png", source=str(path))
    assert_no_legend_covers_data(fig)
    labels = legend_labels(fig)
    if case.get("release") == "failed":
        assert "release failed" in labels and "payload released" not in labels
    if case.get("back"):
        assert {"flown, outbound", "flown, return", "return leg (to A)"} <= set(labels)
    else:
        assert "flown" in labels and "return leg (to A)" not in labels
    if "goal_change" in case:
        assert {"B, first goal", "B, moved", "goal changed here", "goal changed"} <= set(labels)
        here = next(ln for ln in fig.axes[0].lines if ln.get_label() == "goal changed here")
        track = next(ln for ln in fig.axes[0].lines if ln.get_label() == "flown")
        xy = np.column_stack([track.get_xdata(), track.get_ydata()])
        at = np.array([here.get_xdata()[0], here.get_ydata()[0]])
        assert np.nanmin(np.hypot(*(xy - at).T)) < 1e-9  # a point the vehicle flew through
    if "lam_change" in case:
        assert "λ changed" in labels
    assert_change_labels_clear_of_progress(fig)


def assert_change_labels_clear_of_progress(fig: Any) -> None:
    """The goal and λ labels on the progress panel stand in a band above what it plots."""
    ax, renderer = fig.axes[3], _renderer(fig)
    labels = [t for t in ax.texts if isinstance(t, Annotation)]
    drawn = [d for d in _drawn_points(fig) if d[0].endswith(ax.get_title()) and not d[0].startswith("vertical")]
    for text in labels:
        box = text.get_window_extent(renderer)
        for what, pts, r in drawn:
            hit = (
                (pts[:, 0] >= box.x0 - r)
                & (pts[:, 0] <= box.x1 + r)
                & (pts[:, 1] >= box.y0 - r)
                & (pts[:, 1] <= box.y1 + r)
            )
            assert not hit.any(), f"the label {text.get_text()!r} covers {what}"


def test_a_flight_without_any_mark_has_no_marks_legend_entries(tmp_path: Path) -> None:
    path = write_log(tmp_path, "plain", mission_rows())
    fig = plot_flight_log(read_flight_log(path), tmp_path / "plain.png")
    assert_no_legend_covers_data(fig)
    labels = set(legend_labels(fig))
    assert not labels & {"payload released", "release failed", "return leg (to A)", "goal changed here", "λ changed"}
    assert isinstance(fig.axes[0].lines[0], Line2D) and fig.axes[0].lines[0].get_label() == "flown"


def test_the_simulation_and_profile_figures_keep_their_legend_under_the_panels(tmp_path: Path) -> None:
    from rtdpd.config import Config
    from rtdpd.planner import Planner, environment_from_config, fly_receding_horizon
    from rtdpd.plots import plot_flights, plot_profile
    from rtdpd.sim import GoalChange, simulate_transport

    cfg = Config()
    flights = [simulate_transport(cfg, lam, 12.0, goal_change=GoalChange(1.0, (16.0, 0.0))) for lam in (0.2, 0.7)]
    planner = Planner.from_config(cfg)
    journey = fly_receding_horizon(planner, 30.0, 0.5, environment_from_config(cfg))
    for fig in (plot_flights(flights, tmp_path / "sim.png", goal_change_s=1.0),
                plot_profile([journey], tmp_path / "plan.png")):  # fmt: skip
        renderer = _renderer(fig)
        assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes)
        box = fig.legends[0].get_window_extent(renderer)
        assert fig.bbox.y0 <= box.y0
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), ax.get_ylabel()
            assert not box.overlaps(ax.xaxis.label.get_window_extent(renderer))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert len(labels) == 1 and labels[0].startswith("λ = 0.5")
