"""rtdpd calibrate refuses fits that would mislead: the flights do not excite what is fitted (a 7 s
aborted flight; flights with a turn), the residual does not improve, values leave their physical
range or the flights disagree beyond the stated σ. Each check is listed with its figure; a refused
fit exits 1 with one line and writes no overlay, ``--force`` writes it with each reason as a
warning. Flights in simulated time: the 6-DOF simulator with PX4's control (``simulate_transport``)
flying a vehicle, its power read as the daemon logs it (BATTERY_STATUS at 2 Hz beside 10 Hz rows)."""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from test_calibrate import TRUE, airframe_cfg, write_log

from rtdpd.calibration import fit_airframe, load_flight
from rtdpd.calibration.checks import MAX_TURN_DEG, assess, turn_deg
from rtdpd.calibration.fit import FRONTAL, TOP
from rtdpd.cli import main
from rtdpd.config import Config, config_from_dict, replace_in
from rtdpd.io.flightlog import COLUMNS
from rtdpd.sim import GoalChange, SimResult, simulate_transport
from rtdpd.sim.run import LOG_COLUMNS

#: The vehicle "we did not tune for", as tools/bench_calibration.py: drag areas × 1.4, power × 0.85.
DRAG, POWER = 1.4, 0.85


def true_vehicle(base: Config) -> Config:
    data = dataclasses.asdict(base)
    fd = data["airframe"]["frame_drag"]
    fd["frontal_area_m2"] *= DRAG
    fd["top_area_m2"] *= DRAG
    data["airframe"]["power_coefficient"] *= POWER
    return config_from_dict(data)


def write_sim_log(path: Path, r: SimResult, *, transport_until_s: float | None = None) -> Path:
    """The simulated flight as the daemon logs it: 10 Hz rows, the power of the latest 2 Hz BATTERY_STATUS.
    ``transport_until_s``: the mission aborted then (the rest is Hold, outside the model's phases)."""
    log = r.log
    t_all, p_all = log[:, 0], log[:, LOG_COLUMNS.index("power_w")]
    step = max(1, round(0.1 / (t_all[1] - t_all[0])))
    rows = log[::step]
    held = np.interp(np.floor(rows[:, 0] / 0.5) * 0.5, t_all, p_all)
    volt = 16.0
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row, power in zip(rows, held, strict=True):
            d = dict(zip(LOG_COLUMNS, row, strict=True))
            aborted = transport_until_s is not None and d["t_s"] > transport_until_s
            out: dict[str, Any] = {k: d[k] for k in ("t_s", "north_m", "east_m", "down_m", "v_north_mps",
                                                     "v_east_mps", "v_down_mps")}  # fmt: skip
            out |= {"phase": "holding" if aborted else "transport", "voltage_v": volt, "current_a": power / volt,
                    "power_w": power}  # fmt: skip
            w.writerow(["" if out.get(c) is None else out[c] for c in COLUMNS])
    return path


def _good(d: Path) -> list[str]:
    """Two straight 150 m transports of the true vehicle at λ 0.3 and 0.9."""
    true = true_vehicle(Config())
    return [str(write_sim_log(d / f"good-{lam}.csv", simulate_transport(Config(), lam, 150.0, vehicle=true)))
            for lam in (0.3, 0.9)]  # fmt: skip


def _aborted(d: Path) -> list[str]:
    """7 s of a transport (simulated for the 8 s used), the rest of the log Hold."""
    r = simulate_transport(replace_in(Config(), "sim", timeout_s=8.0), 0.5, 150.0, strict=False)
    return [str(write_sim_log(d / "aborted.csv", r, transport_until_s=7.0))]


def _turned(d: Path) -> list[str]:
    """Three transports whose goal moved 6 s in: a turn of about 45° at speed."""
    return [str(write_sim_log(d / f"turned-{lam}.csv", simulate_transport(
        Config(), lam, 150.0, goal_change=GoalChange(6.0, (-40.0, 90.0))))) for lam in (0.3, 0.5, 0.9)]  # fmt: skip


class _Flights(dict[str, list[str]]):
    """The simulated logs by kind, each kind simulated when a test first asks for it (a worker
    that runs only the aborted-flight tests flies no 150 m transport)."""

    MAKERS: ClassVar[dict[str, Callable[[Path], list[str]]]] = {"good": _good, "aborted": _aborted, "turned": _turned}

    def __init__(self, directory: Path) -> None:
        super().__init__()
        self.directory = directory

    def __missing__(self, kind: str) -> list[str]:
        self[kind] = self.MAKERS[kind](self.directory)
        return self[kind]


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[str]]:
    """Simulated flight logs (about 6 s of CPU in all): good, aborted and turned."""
    return _Flights(tmp_path_factory.mktemp("calib-flights"))


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    got = capsys.readouterr()
    return code, got.out, got.err


def failed(out: dict[str, Any]) -> set[str]:
    return {c["check"] for c in out["checks"] if not c["ok"]}


def test_a_7s_aborted_flight_is_refused_and_no_overlay_written(
    flights: dict[str, list[str]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    overlay = tmp_path / "fit.yaml"
    code, out, err = run(["calibrate", *flights["aborted"], "-o", str(overlay)], capsys)
    assert code == 1 and not overlay.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "calibration refused" in lines[0] and "aborted.csv" in lines[0]
    assert "--force" in lines[0] and "duration" in lines[0]
    # Each check on a line of its own with its figure; the failed ones say what to do.
    assert "FAILED duration: 7." in out and "at least 15 s needed: fly whole transports" in out
    assert "FAILED speeds: steady flight" in out and "add a transport at another λ" in out
    assert "ok     turns: aborted.csv: the course changed 0°" in out
    assert "airframe overlay ->" not in out

    code, out, _ = run(["calibrate", *flights["aborted"], "-o", str(overlay), "--json"], capsys)
    doc = json.loads(out)
    assert code == 1 and doc["refused"] and not doc["forced"] and doc["overlay"] is None
    assert {"duration", "speeds"} <= failed(doc)
    duration = next(c for c in doc["checks"] if c["check"] == "duration")
    assert duration["value"] == pytest.approx(7.0, abs=0.2) and duration["limit"] == 15 and duration["unit"] == "s"


def test_three_flights_with_a_turn_are_refused(
    flights: dict[str, list[str]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    overlay = tmp_path / "fit.yaml"
    code, out, err = run(["calibrate", *flights["turned"], "-o", str(overlay), "--json"], capsys)
    doc = json.loads(out)
    assert code == 1 and not overlay.exists() and len(err.strip().splitlines()) == 1
    turns = [c for c in doc["checks"] if c["check"] == "turns"]
    assert len(turns) == 3 and all(not c["ok"] and c["value"] > MAX_TURN_DEG for c in turns)
    assert [Path(c["subject"]).name for c in turns] == [Path(f).name for f in flights["turned"]]
    # What the turn did to the fit: the frame's drag moved (−11 % on the bare default; halved,
    # beyond its range, with the paper's payload cube).
    after, before = doc["parameters"][FRONTAL]["after"], doc["parameters"][FRONTAL]["before"]
    assert abs(after - before) > 0.05 * before
    assert "turns" in failed(doc)


def test_force_writes_the_overlay_with_each_reason_as_a_warning(
    flights: dict[str, list[str]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    overlay = tmp_path / "fit.yaml"
    code, out, err = run(["calibrate", *flights["aborted"], "-o", str(overlay), "--force"], capsys)
    assert code == 0 and overlay.exists()
    warnings = [ln for ln in err.splitlines() if ln.startswith("rtdpd: warning: ")]
    assert any("duration: 7." in w for w in warnings) and any("speeds:" in w for w in warnings)
    assert "FAILED duration" in out and f"airframe overlay -> {overlay}" in out
    header = [ln for ln in overlay.read_text().splitlines() if ln.startswith("# WARNING")]
    assert len(header) == len(warnings) and "--force" in header[0]
    code, out, _ = run(["calibrate", *flights["aborted"], "-o", str(overlay), "--force", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and doc["forced"] and not doc["refused"] and doc["overlay"] == str(overlay)


def test_a_good_fit_passes_every_check(
    flights: dict[str, list[str]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    overlay = tmp_path / "fit.yaml"
    code, out, err = run(["calibrate", *flights["good"], "-o", str(overlay), "--json"], capsys)
    doc = json.loads(out)
    assert code == 0, err
    assert failed(doc) == set() and not doc["refused"] and not doc["forced"] and overlay.exists()
    assert {c["check"] for c in doc["checks"]} == {"duration", "speeds", "turns", "residual", "range", "determined",
                                                   "consistency", "lag"}  # fmt: skip
    true = true_vehicle(Config()).airframe.frame_drag
    assert doc["parameters"][FRONTAL]["after"] == pytest.approx(true.frontal_area_m2, rel=0.1)
    assert doc["parameters"][TOP]["after"] == pytest.approx(true.top_area_m2, rel=0.1)
    assert "WARNING" not in overlay.read_text() and "warning" not in err


def test_a_fit_no_better_than_the_configured_airframe_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Flights of the configured airframe itself: the fit can only fit the noise.
    logs = [str(write_log(tmp_path / f"same{k}.csv", Config(), seed=k)) for k in (1, 2)]
    code, out, _ = run(["calibrate", *logs, "-o", str(tmp_path / "fit.yaml"), "--json"], capsys)
    doc = json.loads(out)
    assert code == 1 and "residual" in failed(doc)
    res = next(c for c in doc["checks"] if c["check"] == "residual")
    assert res["value"] > res["limit"] and "nothing to calibrate" in res["text"]


def test_flights_that_disagree_beyond_their_sigma_are_refused(tmp_path: Path) -> None:
    # Two airframes in one calibration (say a payload that was not as configured): each flight
    # alone is well determined, and far from the other.
    logs = [write_log(tmp_path / "a.csv", airframe_cfg({FRONTAL: 0.06, TOP: 0.12}), seed=1),
            write_log(tmp_path / "b.csv", airframe_cfg({FRONTAL: 0.12, TOP: 0.24}), seed=2)]  # fmt: skip
    cfg = Config()
    samples = [load_flight(p, cfg) for p in logs]
    fit = fit_airframe(samples, cfg, drag_mode="scale")
    verdict = assess(samples, fit, cfg)
    bad = [c for c in verdict.failed if c.name == "consistency"]
    assert bad and bad[0].value is not None and bad[0].value > 4.0
    assert "disagree far beyond their σ" in bad[0].text and "a.csv alone" in bad[0].text
    # The same flights' own checks pass: it is their disagreement that is refused.
    assert not [c for c in verdict.failed if c.name in ("duration", "speeds", "turns")]


def test_values_outside_their_physical_range_or_undetermined_are_refused(tmp_path: Path) -> None:
    cfg = Config()
    samples = [load_flight(write_log(tmp_path / "f.csv", airframe_cfg(TRUE), seed=1), cfg)]
    fit = fit_airframe(samples, cfg, drag_mode="separate")
    assert not [c for c in assess(samples, fit, cfg).failed if c.name in ("range", "determined")]
    i = [p.key for p in fit.parameters].index(TOP)
    top = fit.parameters[i]
    fit.parameters[i] = dataclasses.replace(top, after=0.0, sigma=0.0)  # pushed to its bound
    bad = [c for c in assess(samples, fit, cfg).failed if c.name == "range"]
    assert [c.subject for c in bad] == [TOP] and "×0.00" in bad[0].text and "allowed ×0.5..×2" in bad[0].text
    fit.parameters[i] = dataclasses.replace(top, sigma=0.5 * top.after)
    bad = [c for c in assess(samples, fit, cfg).failed if c.name == "determined"]
    assert [c.subject for c in bad] == [TOP] and "(±50 %)" in bad[0].text and "--drag scale" in bad[0].text


def test_a_return_leg_is_not_a_turn(tmp_path: Path, flights: dict[str, list[str]]) -> None:
    """Out and back with a stop at B: the course reverses at rest, each leg is straight."""
    cfg = Config()
    f = load_flight(flights["good"][0], cfg)
    assert turn_deg(f) < 2.0
    back = dataclasses.replace(
        f,
        t_s=np.concatenate([f.t_s, f.t_s[-1] + 0.1 + f.t_s - f.t_s[0]]),
        ground_speed_mps=np.concatenate([f.ground_speed_mps, f.ground_speed_mps]),
        course_deg=np.concatenate([f.course_deg, f.course_deg + 180.0]),
    )
    assert turn_deg(back) < 2.0
    assert turn_deg(load_flight(flights["turned"][0], cfg)) > 30.0


def test_a_lag_at_the_edge_of_the_search_and_an_implausible_exponent_are_refused(tmp_path: Path) -> None:
    from rtdpd.calibration.checks import EXPONENT_RANGE, lag_inside_grid
    from rtdpd.calibration.fit import EXPONENT, LAG_GRID_S

    assert lag_inside_grid(0.1).ok and lag_inside_grid(-0.05).ok
    edge = lag_inside_grid(float(LAG_GRID_S[-1]))
    assert not edge.ok and "--power-lag" in edge.text and edge.value == pytest.approx(0.5)
    assert not lag_inside_grid(float(LAG_GRID_S[0])).ok
    cfg = Config()
    samples = [load_flight(write_log(tmp_path / "f.csv", airframe_cfg(TRUE), seed=1, noise_w=2.0), cfg)]
    fit = fit_airframe(samples, cfg, drag_mode="scale", fit_exponent=True, power_lag_s=0.0)
    verdict = assess(samples, fit, cfg, lag_estimated=False)
    assert "lag" not in {c.name for c in verdict.checks}  # given, not estimated: nothing to judge
    assert not [c for c in verdict.failed if c.name == "range"]
    i = [p.key for p in fit.parameters].index(EXPONENT)
    fit.parameters[i] = dataclasses.replace(fit.parameters[i], after=EXPONENT_RANGE[1] + 0.5)
    bad = [c for c in assess(samples, fit, cfg, lag_estimated=False).failed if c.name == "range"]
    assert EXPONENT in [c.subject for c in bad]


def test_velocity_noise_is_not_a_turn(flights: dict[str, list[str]]) -> None:
    """A GNSS velocity's noise (0.2 m/s per axis) while accelerating through 2-3 m/s is degrees of course."""
    f = load_flight(flights["good"][1], Config())
    rng = np.random.default_rng(3)
    c = np.radians(f.course_deg)
    vn = f.ground_speed_mps * np.cos(c) + rng.normal(0.0, 0.2, f.used)
    ve = f.ground_speed_mps * np.sin(c) + rng.normal(0.0, 0.2, f.used)
    noisy = dataclasses.replace(f, ground_speed_mps=np.hypot(vn, ve), course_deg=np.degrees(np.arctan2(ve, vn)))
    assert turn_deg(noisy) < MAX_TURN_DEG / 2


def test_a_thinned_log_keeps_its_flight_time(flights: dict[str, list[str]]) -> None:
    """Hours of log are thinned to 3000 samples (a second or more apart): not gaps."""
    from rtdpd.calibration.checks import modelled_time

    f = load_flight(flights["good"][0], Config())
    keep = np.arange(0, f.used, 12)  # 1.2 s apart
    thinned = dataclasses.replace(f, t_s=f.t_s[keep], power_w=f.power_w[keep], airspeed_mps=f.airspeed_mps[keep],
                                  accel_mps2=f.accel_mps2[keep], payload=f.payload[keep],
                                  ground_speed_mps=f.ground_speed_mps[keep], course_deg=f.course_deg[keep])  # fmt: skip
    full, thin = modelled_time([f]).value, modelled_time([thinned]).value
    assert full is not None and thin is not None and thin == pytest.approx(full, rel=0.1)
