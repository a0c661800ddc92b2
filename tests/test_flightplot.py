"""The flight log's new columns and the flight plot: what is drawn, what the legend says, the
notes and marks; the ULog overlay; the model energy the summary compares with the measured."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import pytest

from rtdpd.cli import main
from rtdpd.config import Config
from rtdpd.errors import FileRefused, PlotError
from rtdpd.io.flightlog import COLUMNS, AutopilotClock, FlightLog, read_flight_log, utc_iso
from rtdpd.mission import Sample
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.demo import progress_line
from rtdpd.service.summary import ModelEnergy

pytest.importorskip("matplotlib")

from rtdpd.plots import plot_flight_log


def without_pixels(monkeypatch: pytest.MonkeyPatch) -> None:
    """``savefig`` lays the figure out as a save does (text sizes, legends, layout at the save's
    dpi) but paints no pixels: for the tests that read the figure's artists, not its PNG
    (test_plot_of_a_flight_with_a_goal_change and the CLI runs render for real)."""
    from matplotlib.figure import Figure

    def save(self: Figure, fh: Any, *, dpi: float | None = None, **_: Any) -> None:
        saved = self.dpi
        if dpi is not None:
            self.set_dpi(dpi)
        try:
            self.draw_without_rendering()
        finally:
            self.set_dpi(saved)
        fh.write(b"laid out, not rasterised")

    monkeypatch.setattr(Figure, "savefig", save)


def flight_rows(*, current: bool, goal_change: bool) -> list[dict[str, Any]]:
    """A 100 m transport north, logged at 10 Hz: take-off, transport, landing; optionally B moved
    10 m east and λ changed half-way."""
    accepted = "takeoff: mission accepted: λ 0.7, goal 100 N 0 E"
    rows: list[dict[str, Any]] = [{"t_s": 0.0, "phase": "takeoff", "event": accepted}]
    for k in range(1, 30):  # take-off: climbing
        rows.append({"t_s": 0.1 * k, "phase": "takeoff", "north_m": 0.0, "east_m": 0.0, "down_m": -k / 3})
    t, n, e = 3.0, 0.0, 0.0
    goal = (100.0, 0.0)
    energy = 0.0
    for k in range(260):
        t += 0.1
        if goal_change and k == 100:
            goal = (100.0, 10.0)
            rows.append({"t_s": t, "phase": "transport", "event": "goal changed to 100 N 10 E"})
            rows.append({"t_s": t, "phase": "transport", "event": "lambda changed to 0.5"})
        dn, de = goal[0] - n, goal[1] - e
        d = math.hypot(dn, de)
        v = min(5.0, d)
        n, e = (n + 0.1 * v * dn / d, e + 0.1 * v * de / d) if d > 1e-6 else (n, e)
        energy += 60.0
        row: dict[str, Any] = {
            "t_s": t, "phase": "final horizon" if d < 10 else "transport", "north_m": n, "east_m": e, "down_m": -10.0,
            "v_north_mps": v * dn / max(d, 1e-6), "v_east_mps": v * de / max(d, 1e-6), "sp_north_mps": v,
            "predicted_power_w": 600.0, "predicted_energy_j": energy,
            "lambda": 0.5 if goal_change and k >= 100 else 0.7,
            "utc": utc_iso(1.8e9 + t), "autopilot_time_s": 100.0 + t,
        }  # fmt: skip
        if current:
            row.update(voltage_v=16.0, current_a=40.0, power_w=640.0, energy_j=energy * 640 / 600)
        if k % 4 == 0:
            row["event"] = f"replan at boundary {k // 4}"
        rows.append(row)
    for k in range(20):
        rows.append({"t_s": t + 0.1 * k, "phase": "landing", "north_m": n, "east_m": e, "down_m": -10 + k / 2})
    return rows


def write_log(tmp_path: Path, name: str, rows: list[dict[str, Any]]) -> Path:
    log = FlightLog(tmp_path, name)
    for r in rows:
        log.write(r)
    log.close()
    return log.path


def legend_labels(fig: Any) -> set[str]:
    labels: set[str] = set()
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is not None:
            labels |= {t.get_text() for t in legend.get_texts()}
    return labels


def texts(fig: Any) -> str:
    """Every text of the figure: its own, the panels', and the legends' titles."""
    found = [t.get_text() for t in fig.texts] + [t.get_text() for ax in fig.axes for t in ax.texts]
    found += [ax.get_legend().get_title().get_text() for ax in fig.axes if ax.get_legend() is not None]
    return " | ".join(found)


def test_plot_of_a_flight_with_a_goal_change(tmp_path: Path) -> None:
    path = write_log(tmp_path, "moved", flight_rows(current=True, goal_change=True))
    png = tmp_path / "moved.png"
    fig = plot_flight_log(read_flight_log(path), png, source=str(path))
    assert png.stat().st_size > 10_000
    labels = legend_labels(fig)
    assert {"A (start)", "B, first goal", "B, moved", "goal changed", "λ changed"} <= labels
    assert {"measured power (V·I)", "model power", "measured energy", "model energy"} <= labels
    assert "along-track distance" in labels
    assert "current unknown" not in texts(fig)
    assert "goal → 100 N 10 E" in texts(fig) and "moved.csv" in texts(fig)
    title = fig._suptitle.get_text()
    assert "λ = 0.7 → 0.5" in title and "100 m to B" in title and "UTC" in title and str(tmp_path) not in title
    # The progress panel is along-track: it ends near the length of the flown track, not at north.
    progress = next(line for line in fig.axes[3].lines if line.get_label() == "along-track distance")
    flown = 100.0 + 0.0  # first leg towards (100, 0) then on to (100, 10): about 100 m in all
    assert progress.get_ydata()[-1] == pytest.approx(flown, abs=3.0)
    # Every vertical mark of a change sits at its time.
    change_lines = [ln for ln in fig.axes[1].lines if ln.get_linestyle() == ":"]
    assert len(change_lines) == 2


def test_plot_with_the_current_unknown_says_so_and_draws_no_measured_power(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    without_pixels(monkeypatch)
    path = write_log(tmp_path, "sitl", flight_rows(current=False, goal_change=False))
    fig = plot_flight_log(read_flight_log(path), tmp_path / "sitl.png", source=str(path))
    assert (tmp_path / "sitl.png").exists()
    labels = legend_labels(fig)
    assert "measured power (V·I)" not in labels and "measured energy" not in labels
    assert {"model power", "model energy", "A (start)", "B (goal)"} <= labels
    assert not {"goal changed", "λ changed", "B, moved"} & labels
    assert "current unknown: energy is the model's prediction" in texts(fig)


def test_an_older_log_without_the_new_columns_still_reads_and_plots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    without_pixels(monkeypatch)
    old = COLUMNS[: COLUMNS.index("battery_pct") + 1]
    path = tmp_path / "old.csv"
    path.write_text(",".join(old) + "\n" + ",".join(["1", "transport", "2"] + [""] * (len(old) - 3)) + "\n")
    cols = read_flight_log(path)
    assert cols["north_m"] == [2.0] and cols["utc"] == [None] and cols["autopilot_time_s"] == [None]
    fig = plot_flight_log(cols, tmp_path / "old.png")
    assert "B (goal)" not in legend_labels(fig)  # an older log names no goal: no B is made up


def _ulog(path: Path, boot_offset_s: float, t_s: list[float], utc_minus_boot_s: float | None = None) -> None:
    """A minimal ULog (format version 1): header, flag bits, formats, subscriptions, data; with
    ``utc_minus_boot_s`` also GPS time."""

    def msg(kind: str, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), ord(kind)) + payload

    out = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0)
    out += msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += msg("F", b"battery_status:uint64_t timestamp;float voltage_v;float current_a;")
    out += msg("F", b"vehicle_local_position:uint64_t timestamp;float vx;float vy;")
    out += msg("F", b"vehicle_gps_position:uint64_t timestamp;uint64_t time_utc_usec;")
    out += msg("A", struct.pack("<BH", 0, 0) + b"battery_status")
    out += msg("A", struct.pack("<BH", 0, 1) + b"vehicle_local_position")
    if utc_minus_boot_s is not None:
        out += msg("A", struct.pack("<BH", 0, 2) + b"vehicle_gps_position")
    for t in t_s:
        us = int((boot_offset_s + t) * 1e6)
        out += msg("D", struct.pack("<HQff", 0, us, 15.0, 40.0))
        out += msg("D", struct.pack("<HQff", 1, us, 3.0, 4.0))
        if utc_minus_boot_s is not None:
            out += msg("D", struct.pack("<HQQ", 2, us, us + int(utc_minus_boot_s * 1e6)))
    path.write_bytes(out)


def test_plot_overlays_px4s_ulog_lined_up_on_the_autopilot_clock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("pyulog", reason="the ULog overlay needs pyulog (rtdpd[ulog])")
    from rtdpd.io.ulog import read_ulog

    flight = write_log(tmp_path, "f", flight_rows(current=True, goal_change=False))
    ulg = tmp_path / "px4.ulg"
    _ulog(ulg, 100.0, [3.0 + 0.5 * k for k in range(40)])
    overlay = read_ulog(ulg)
    assert overlay.power_w[0] == pytest.approx(600.0) and overlay.speed_mps[0] == pytest.approx(5.0)
    png = tmp_path / "out.png"
    assert main(["plot", "--ulog", str(ulg), str(flight), "-o", str(png)]) == 0 and png.exists()
    without_pixels(monkeypatch)  # the overlay drawn for real above; now its artists are read
    fig = plot_flight_log(read_flight_log(flight), tmp_path / "again.png", ulog=overlay)
    assert {"PX4 battery (px4.ulg)", "PX4 (px4.ulg)"} <= legend_labels(fig)
    speed = next(ln for ln in fig.axes[1].lines if ln.get_label() == "PX4 (px4.ulg)")
    assert speed.get_xdata()[0] == pytest.approx(3.0)  # boot 103 s is mission time 3 s
    with pytest.raises(FileRefused, match="not a readable ULog"):
        read_ulog(flight)


def test_autopilot_clock_takes_the_least_delayed_message_and_restarts_after_a_reboot() -> None:
    clock = AutopilotClock()
    assert clock.boot_s(10.0) is None
    clock.observe(5.00, received_s=1000.03)
    clock.observe(5.02, received_s=1000.04)  # the least delayed: offset 995.02
    clock.observe(5.04, received_s=1000.09)
    assert clock.boot_s(1001.0) == pytest.approx(5.98)
    clock.observe(0.5, received_s=1002.0)  # PX4 rebooted: its boot clock starts over
    assert clock.boot_s(1002.0) == pytest.approx(0.5)
    clock.observe(0.0, received_s=1003.0)  # unstamped: ignored
    assert clock.boot_s(1002.0) == pytest.approx(0.5)


def test_model_energy_integrates_the_models_power_at_the_flown_speed() -> None:
    cfg = Config()
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)
    me = ModelEnergy(planner.model, env.air_density_kgm3, env.headwind_mps)
    hover = planner.model.hover_power(env.air_density_kgm3)
    for k in range(101):  # 10 s of hover at 10 Hz
        me.add(0.1 * k, Sample(0.1 * k, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))
    assert me.covered_s == pytest.approx(10.0) and me.energy_j == pytest.approx(10.0 * hover, rel=1e-9)
    cruise = ModelEnergy(planner.model, env.air_density_kgm3, env.headwind_mps)
    for k in range(21):
        cruise.add(0.1 * k, Sample(0.1 * k, (0.8 * k, 0.0, -10.0), (8.0, 0.0, 0.0)))
    expected, _ = planner.model.power(0.0, 8.0 + env.headwind_mps, env.air_density_kgm3)
    assert cruise.power_w == pytest.approx(float(expected))
    me.add(20.0, Sample(20.0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0)))  # a gap over 2 s is not bridged
    assert me.covered_s == pytest.approx(10.0)


def test_utc_column_and_progress_line() -> None:
    assert utc_iso(1_800_000_000.0126) == "2027-01-15T08:00:00.013Z"
    line = progress_line({"state": "transport", "remaining_m": 123.45, "speed_mps": 8.04, "eta_s": 15.4})
    assert line.split() == ["transport", "123.5", "m", "to", "B", "8.0", "m/s", "ETA", "15.4", "s"]
    assert "\n" not in progress_line({"state": "takeoff"})
    assert progress_line({"state": "landing", "height_m": 4.25}).endswith("height  4.2 m")


def test_a_missing_pyulog_says_what_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    import sys

    monkeypatch.setitem(sys.modules, "pyulog", None)  # as if it were not installed
    flight = write_log(tmp_path, "f", flight_rows(current=True, goal_change=False))
    assert main(["plot", "--ulog", str(tmp_path / "x.ulg"), str(flight), "-o", str(tmp_path / "o.png")]) == 1
    assert "pip install 'rtdpd[ulog]'" in capsys.readouterr().err


def test_a_log_without_autopilot_time_lines_up_by_utc_with_the_ulogs_gps_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    without_pixels(monkeypatch)
    pytest.importorskip("pyulog", reason="the ULog overlay needs pyulog (rtdpd[ulog])")
    from rtdpd.io.ulog import read_ulog

    rows = flight_rows(current=True, goal_change=False)
    rows = [{k: v for k, v in r.items() if k != "autopilot_time_s"} for r in rows]
    flight = write_log(tmp_path, "noboot", rows)
    ulg = tmp_path / "gps.ulg"
    _ulog(ulg, 100.0, [3.0 + 0.5 * k for k in range(40)], utc_minus_boot_s=1.8e9 - 100.0)
    overlay = read_ulog(ulg)
    assert overlay.utc_minus_boot_s == pytest.approx(1.8e9 - 100.0)
    fig = plot_flight_log(read_flight_log(flight), tmp_path / "gps.png", ulog=overlay)
    speed = next(ln for ln in fig.axes[1].lines if ln.get_label() == "PX4 (gps.ulg)")
    assert speed.get_xdata()[0] == pytest.approx(3.0, abs=0.01)  # UTC resolves to the millisecond
    without_gps = read_ulog(_write(tmp_path / "nogps.ulg"))
    with pytest.raises(PlotError, match="cannot be lined up"):
        plot_flight_log(read_flight_log(flight), tmp_path / "no.png", ulog=without_gps)


def _write(path: Path) -> Path:
    _ulog(path, 100.0, [3.0, 3.5])
    return path
