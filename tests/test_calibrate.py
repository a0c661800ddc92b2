"""rtdpd calibrate: the fit recovers known airframe parameters from synthetic logs (the planner's
model with noise), bad logs are refused naming the file, and the overlay it writes is accepted
by plan, simulate and serve over the user's own config. No real-time flight here."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtdpd.calibration import fit_airframe, load_flight
from rtdpd.calibration.fit import COEFFICIENT, EXPONENT, FRONTAL, LINEAR, TOP
from rtdpd.calibration.samples import centred_slope
from rtdpd.cli import main
from rtdpd.config import Config, config_from_dict, load_config
from rtdpd.errors import CalibrationError, FileRefused
from rtdpd.io.flightlog import COLUMNS
from rtdpd.planner import environment_from_config, reduced_model

TRUE = {FRONTAL: 0.1, TOP: 0.2, COEFFICIENT: 1.75e-8}
#: Cruise speeds (m/s) of the synthetic flight, each held a few seconds: drag from several speeds.
LEVELS = (0.0, 3.0, 6.0, 9.0, 11.0, 5.0, 0.0)


def airframe_cfg(values: dict[str, float], base: Config | None = None, **payload: Any) -> Config:
    data = dataclasses.asdict(base or Config())
    for key, v in values.items():
        node = data
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = v
    data["payload"].update(payload)
    return config_from_dict(data)


def speed_profile(levels: tuple[float, ...], hold_s: float = 5.0, ramp_s: float = 4.0, rate_hz: float = 10.0):
    """Speeds held ``hold_s`` and joined by cosine ramps: (t, v, a) at ``rate_hz``."""
    t_end = len(levels) * hold_s + (len(levels) - 1) * ramp_s
    t = np.arange(0.0, t_end, 1.0 / rate_hz)
    v, a = np.zeros_like(t), np.zeros_like(t)
    for i, ti in enumerate(t):
        k, rem = divmod(ti, hold_s + ramp_s)
        k = int(k)
        if rem < hold_s or k + 1 >= len(levels):
            v[i] = levels[min(k, len(levels) - 1)]
            continue
        u = (rem - hold_s) / ramp_s
        v0, v1 = levels[k], levels[k + 1]
        v[i] = v0 + (v1 - v0) * 0.5 * (1 - math.cos(math.pi * u))
        a[i] = (v1 - v0) * 0.5 * math.pi / ramp_s * math.sin(math.pi * u)
    return t, v, a


def write_log(
    path: Path,
    truth: Config,
    *,
    levels: tuple[float, ...] = LEVELS,
    noise_w: float = 5.0,
    seed: int = 1,
    current: str = "ok",  # "ok", "unknown" (empty), "minus1", "missing" (an older log without the column)
    release_after_s: float | None = None,
    nan_velocity: bool = False,
    takeoff_rows: int = 20,
    power_lag_s: float = 0.0,
) -> Path:
    """A flight log as the daemon writes it, its power from ``truth``'s planner model plus noise.

    ``release_after_s``: from then on the phase is ``releasing payload`` and the payload is gone."""
    rng = np.random.default_rng(seed)
    t, v, a = speed_profile(levels)
    env = environment_from_config(truth)
    carried = reduced_model(truth)
    empty = dataclasses.replace(carried, mass_kg=truth.airframe.mass_kg, payload_cd_area_m2=0.0)
    phase = np.array(["transport"] * t.size, dtype=object)
    phase[-30:] = "hover at B"
    v_p, a_p = np.interp(t - power_lag_s, t, v), np.interp(t - power_lag_s, t, a)  # what the power saw
    power = carried.power(a_p, v_p + env.headwind_mps, env.air_density_kgm3)[0]
    if release_after_s is not None:
        gone = t >= release_after_s
        phase[gone] = "releasing payload"
        power[gone] = empty.power(a_p[gone], v_p[gone], env.air_density_kgm3)[0]
    power = power + rng.normal(0.0, noise_w, t.size)
    north = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    rows: list[dict[str, Any]] = []
    for i in range(takeoff_rows):  # climbing: outside the model, skipped
        rows.append({"t_s": 0.1 * i, "phase": "takeoff", "north_m": 0.0, "east_m": 0.0, "down_m": -0.25 * i,
                     "v_north_mps": 0.0, "v_east_mps": 0.0, "v_down_mps": -2.5,
                     "voltage_v": 16.0, "current_a": 40.0, "power_w": 640.0})  # fmt: skip
    t0 = 0.1 * takeoff_rows
    for i in range(t.size):
        volt = 16.0
        row: dict[str, Any] = {"t_s": t0 + t[i], "phase": phase[i], "north_m": north[i], "east_m": 0.0,
                               "down_m": -5.0, "v_north_mps": v[i], "v_east_mps": 0.0, "v_down_mps": 0.0,
                               "voltage_v": volt, "current_a": power[i] / volt, "power_w": power[i]}  # fmt: skip
        if current in ("unknown", "missing"):
            row["current_a"] = row["power_w"] = None
        elif current == "minus1":
            row["current_a"], row["power_w"] = -1.0, -volt
        if nan_velocity:
            row["v_north_mps"] = "nan"
        rows.append(row)
    columns = COLUMNS[: COLUMNS.index("current_a")] if current == "missing" else COLUMNS
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow(["" if row.get(c) is None else row[c] for c in columns])
    return path


def test_centred_slope_is_the_derivative_of_a_smooth_speed() -> None:
    t, v, a = speed_profile((0.0, 8.0, 0.0))
    est = centred_slope(t, v, 0.5)
    assert np.max(np.abs(est - a)) < 0.1 * np.max(np.abs(a))  # a 1 s window rounds the ramp's ends


def test_fit_recovers_known_drag_areas_and_power_coefficient(tmp_path: Path) -> None:
    truth = airframe_cfg(TRUE)
    logs = [write_log(tmp_path / f"f{k}.csv", truth, seed=k) for k in (1, 2)]
    flights = [load_flight(p, Config()) for p in logs]
    assert flights[0].skipped == {"phase outside the model (take-off, landing, ...)": 20}
    fit = fit_airframe(flights, Config(), drag_mode="separate")
    for key, true in TRUE.items():
        p = next(p for p in fit.parameters if p.key == key)
        assert p.after == pytest.approx(true, rel=0.03), key
        # Sensible uncertainties: small, but not so small that the truth lies many σ away.
        assert 0 < p.sigma < 0.05 * true, key
        assert abs(p.after - true) < 5 * p.sigma, key
    assert fit.rms_after_w == pytest.approx(5.0, rel=0.15)  # down to the noise
    assert fit.rms_before_w > 3 * fit.rms_after_w
    assert fit.samples == sum(f.used for f in flights)
    assert fit.power_lag_s == pytest.approx(0.0, abs=0.02)


def test_a_lagging_power_reading_is_found_and_aligned(tmp_path: Path) -> None:
    log = write_log(tmp_path / "f.csv", airframe_cfg(TRUE), power_lag_s=0.2, noise_w=2.0)
    fit = fit_airframe([load_flight(log, Config())], Config(), drag_mode="separate")
    assert fit.power_lag_s == pytest.approx(0.2, abs=0.02)
    assert fit.value(FRONTAL) == pytest.approx(TRUE[FRONTAL], rel=0.03)


def test_one_scale_on_both_areas_and_the_exponent(tmp_path: Path) -> None:
    base = Config()
    fd = base.airframe.frame_drag
    truth_values = {FRONTAL: 1.3 * fd.frontal_area_m2, TOP: 1.3 * fd.top_area_m2, COEFFICIENT: 2.1e-8,
                    EXPONENT: 3.3}  # fmt: skip
    logs = [write_log(tmp_path / "f.csv", airframe_cfg(truth_values), noise_w=2.0)]
    fit = fit_airframe([load_flight(logs[0], base)], base, drag_mode="scale", fit_exponent=True)
    assert fit.drag_mode == "scale"
    assert fit.value(FRONTAL) == pytest.approx(truth_values[FRONTAL], rel=0.03)
    assert fit.value(TOP) / fit.value(FRONTAL) == pytest.approx(fd.top_area_m2 / fd.frontal_area_m2)
    assert fit.value(EXPONENT) == pytest.approx(3.3, abs=0.05)
    assert fit.value(COEFFICIENT) == pytest.approx(2.1e-8, rel=0.3)  # collinear with the exponent...
    assert any("correlate" in n for n in fit.notes)  # ...and the result says so


def test_released_payload_changes_the_state_from_that_row_on(tmp_path: Path) -> None:
    truth = airframe_cfg(TRUE, mass_kg=0.8)
    log = write_log(tmp_path / "f.csv", truth, release_after_s=46.0)
    (tmp_path / "f.json").write_text(json.dumps({"released": True}))
    cfg = airframe_cfg({}, mass_kg=0.8)
    samples = load_flight(log, cfg)
    assert samples.payload[0] and not samples.payload[-1]
    assert samples.skipped["payload release transient"] > 0
    fit = fit_airframe([samples], cfg, drag_mode="separate")
    assert fit.value(COEFFICIENT) == pytest.approx(TRUE[COEFFICIENT], rel=0.02)
    # The same flight taken as carrying the payload throughout fits worse.
    (tmp_path / "f.json").write_text(json.dumps({"released": False}))
    kept = fit_airframe([load_flight(log, cfg)], cfg, drag_mode="separate")
    assert kept.rms_after_w > 1.5 * fit.rms_after_w


@pytest.mark.parametrize(
    ("kind", "fragment"),
    [
        ({"current": "missing"}, "no current"),
        ({"current": "unknown"}, "no current"),
        ({"current": "minus1"}, "no current"),
        ({"nan_velocity": True}, "NaN"),
        ({"levels": (0.0, 2.0)}, "too short"),
    ],
)
def test_bad_logs_are_refused_naming_the_file(tmp_path: Path, kind: dict[str, Any], fragment: str) -> None:
    log = tmp_path / "bad-flight.csv"
    if "levels" in kind:
        write_log(log, Config(), **kind)
        text = log.read_text().splitlines()
        log.write_text("\n".join(text[:45]) + "\n")  # take-off and a couple of seconds
    else:
        write_log(log, Config(), **kind)
    with pytest.raises(CalibrationError) as info:
        load_flight(log, Config())
    assert str(log) in str(info.value) and fragment in str(info.value)


def test_hover_only_flights_cannot_tell_drag_apart(tmp_path: Path) -> None:
    log = write_log(tmp_path / "hover.csv", Config(), levels=(0.0, 0.5, 0.0))
    with pytest.raises(CalibrationError, match=r"hover\.csv: too little speed spread"):
        fit_airframe([load_flight(log, Config())], Config())


def test_not_a_flight_log(tmp_path: Path) -> None:
    log = tmp_path / "other.csv"
    log.write_text("a,b\n1,2\n")
    with pytest.raises(FileRefused, match=r"other\.csv: line 1: not an rtdpd flight log"):
        load_flight(log, Config())


def test_cli_writes_an_overlay_plan_simulate_and_serve_accept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    logs = [str(write_log(tmp_path / f"f{k}.csv", airframe_cfg(TRUE), seed=k)) for k in (1, 2)]
    base = tmp_path / "mine.yaml"
    base.write_text("planner:\n  dv_mps: 0.2\n")
    overlay = tmp_path / "fit.yaml"
    assert main(["calibrate", *logs, "--config", str(base), "-o", str(overlay), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parameters"][FRONTAL]["after"] == pytest.approx(TRUE[FRONTAL], rel=0.03)
    assert out["rms_w"]["after"] < out["rms_w"]["before"]
    assert [f["used"] for f in out["flights"]] == [f.used for f in (load_flight(p, Config()) for p in logs)]
    assert overlay.read_text().startswith("# rtdpd calibrate")
    cfg = load_config(base, airframe=overlay)  # merged over the user's config: both survive
    assert cfg.planner.dv_mps == 0.2
    assert cfg.airframe.power_coefficient == pytest.approx(TRUE[COEFFICIENT], rel=0.03)
    assert cfg.airframe.name == Config().airframe.name

    assert main(["plan", "--distance", "20", "--config", str(base), "--airframe", str(overlay), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["energy_kj"] > 0
    assert main(["simulate", "--distance", "10", "--airframe", str(overlay), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"][0]["energy_kj"] > 0
    served: list[Config] = []

    async def fake_serve(cfg: Config, log: Any) -> None:
        served.append(cfg)

    monkeypatch.setattr("rtdpd.service.serve.serve", fake_serve)
    assert main(["serve", "--config", str(base), "--airframe", str(overlay)]) == 0
    assert served[0].airframe.frame_drag.top_area_m2 == pytest.approx(TRUE[TOP], rel=0.05)


def test_cli_text_and_bad_log_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = str(write_log(tmp_path / "good.csv", airframe_cfg(TRUE)))
    assert main(["calibrate", good, "-o", str(tmp_path / "fit.yaml")]) == 0
    text = capsys.readouterr().out
    assert "RMS power residual" in text and FRONTAL in text and "±1σ" in text
    bad = str(write_log(tmp_path / "sitl.csv", Config(), current="unknown"))
    assert main(["calibrate", good, bad, "-o", str(tmp_path / "fit2.yaml")]) == 1
    assert "sitl.csv: no current" in capsys.readouterr().err
    assert not (tmp_path / "fit2.yaml").exists()
    assert main(["calibrate", good, "--no-payload", "x.csv", "-o", str(tmp_path / "f.yaml")]) == 2


def test_plot(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    log = str(write_log(tmp_path / "f.csv", airframe_cfg(TRUE)))
    png = tmp_path / "fit.png"
    assert main(["calibrate", log, "-o", str(tmp_path / "fit.yaml"), "--plot", str(png), "--json"]) == 0
    assert png.stat().st_size > 1000


def test_calibrated_on_a_bundled_airframe_the_overlay_stands_for_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # SIH's drag is linear (frame_drag.coefficient 0: its areas do nothing), so that is what is fitted.
    sih = load_config(None, airframe="sih_quadx")
    truth = airframe_cfg({LINEAR: 1.3, COEFFICIENT: 0.8 * sih.airframe.power_coefficient}, base=sih)
    log = str(write_log(tmp_path / "sih.csv", truth, levels=(0.0, 3.0, 6.0, 9.0, 4.0, 0.0), noise_w=1.0))
    overlay = tmp_path / "fit.yaml"
    assert main(["calibrate", log, "--airframe", "sih_quadx", "-o", str(overlay), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["drag_mode"] == "linear" and FRONTAL not in out["parameters"]
    cfg = load_config(None, airframe=overlay)  # the overlay alone is the calibrated SIH quadrotor
    assert cfg.airframe.rotor_count == 4 and cfg.airframe.name == sih.airframe.name
    assert cfg.airframe.frame_drag.linear_n_per_mps == pytest.approx(1.3, rel=0.03)
    assert cfg.airframe.power_coefficient == pytest.approx(truth.airframe.power_coefficient, rel=0.03)
    assert main(["calibrate", log, "--airframe", "sih_quadx", "--drag", "scale", "-o", str(overlay)]) == 1
    assert "frame_drag.coefficient is 0" in capsys.readouterr().err


def test_a_fitted_value_out_of_range_is_refused_before_writing(tmp_path: Path) -> None:
    from rtdpd.calibration.overlay import calibrated_config
    from rtdpd.errors import ConfigError

    fit = fit_airframe([load_flight(write_log(tmp_path / "f.csv", airframe_cfg(TRUE)), Config())], Config())
    fit.parameters[0] = dataclasses.replace(fit.parameters[0], after=5.0)  # beyond frontal_area_m2's 2 m²
    with pytest.raises(ConfigError, match="frontal_area_m2"):
        calibrated_config(Config(), fit)
