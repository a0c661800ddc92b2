"""The 6-DOF simulator: hover power against the physics module, closed-loop transports."""

from __future__ import annotations

import json

import pytest

from rtdpd.cli import main
from rtdpd.config import Config, replace_in
from rtdpd.paper import paper_config
from rtdpd.physics import air_density
from rtdpd.planner import reduced_model
from rtdpd.sim import Environment6Dof, GoalChange, Multirotor, MultirotorParams, simulate_transport


def test_simulator_hover_power_equals_the_physics_module() -> None:
    cfg = Config()
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s)
    for _ in range(2000):  # 4 s of hover under control
        veh.velocity_control((0.0, 0.0, 0.0), cfg.sim.dt_s)
        veh.attitude_control()
        veh.step()
    expected = reduced_model(cfg).hover_power(air_density(cfg.environment.altitude_m))
    assert veh.electrical_power_w() == pytest.approx(expected, rel=0.01)
    assert abs(veh.ned_position()[2]) < 0.05 and abs(veh.s[7]) < 1e-3


def test_lambda_orders_time_and_energy_in_closed_loop() -> None:
    cfg = Config()
    fast = simulate_transport(cfg, 0.2, 60.0)
    slow = simulate_transport(cfg, 0.7, 60.0)
    assert fast.time_s < slow.time_s and fast.energy_j > slow.energy_j
    for r in (fast, slow):
        assert r.final_error_m <= cfg.mission.arrival_tolerance_m
        assert r.replans == 60 and not r.plan_failures
        assert r.max_speed_mps <= cfg.controller.max_speed_mps + 0.2


def test_goal_change_is_followed() -> None:
    cfg = replace_in(Config(), "planner", interval_m=0.1)
    r = simulate_transport(cfg, 0.7, 2.5, goal_change=GoalChange(2.0, (5.0, 0.0)))
    assert r.column("north_m")[-1] == pytest.approx(5.0, abs=cfg.mission.arrival_tolerance_m)
    t, north = r.column("t_s"), r.column("north_m")
    assert north[t < 2.0].max() < 2.6  # was heading for 2.5 m until the change


def test_head_wind_costs_energy() -> None:
    calm = simulate_transport(Config(), 0.5, 40.0)
    windy = simulate_transport(replace_in(Config(), "environment", wind_speed_mps=5.0), 0.5, 40.0)
    assert windy.energy_j > calm.energy_j


def test_simulate_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--lambda", "0.5", "--distance", "20", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)  # one document, the runs as a list
    assert doc["distance_m"] == 20.0 and doc["goal_change"] is None and len(doc["runs"]) == 1
    out = doc["runs"][0]
    assert set(out) == {"lambda", "time_s", "energy_kj", "max_speed_mps", "replans", "sweep_ms_max", "final_error_m"}
    assert out["replans"] == 20 and out["final_error_m"] < 0.3
    assert main(["simulate", "--goal-change", "soon"]) == 2
    assert "--goal-change must be SECONDS:METRES" in capsys.readouterr().err


def test_constant_cruise_baseline() -> None:
    cfg = paper_config()
    r = simulate_transport(cfg, 0.5, 60.0, cruise_mps=5.0)
    assert r.replans == 0 and r.final_error_m <= cfg.mission.arrival_tolerance_m
    assert 4.9 < r.max_speed_mps < 5.2
    assert r.time_s > 60.0 / 5.0


def test_simulate_cli_writes_log_and_figure(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    csv_path, png = tmp_path / "flight.csv", tmp_path / "flight.png"
    assert (
        main(["simulate", "--lambda", "0.2,0.7", "--distance", "15", "--csv", str(csv_path), "--plot", str(png)]) == 0
    )
    text = capsys.readouterr().out
    assert "λ = 0.2: time" in text and "λ = 0.7: time" in text
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("lambda,t_s,north_m") and {r.split(",")[0] for r in rows[1:]} == {"0.2", "0.7"}
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_simulate_cli_chooses_the_controller(capsys: pytest.CaptureFixture[str]) -> None:
    out = {}
    for ctrl in ("px4", "paper"):
        assert main(["simulate", "--lambda", "0.5", "--distance", "20", "--controller", ctrl, "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["controller"] == ctrl
        out[ctrl] = doc["runs"][0]
        assert out[ctrl]["final_error_m"] < 0.3
    assert out["px4"]["time_s"] != out["paper"]["time_s"]  # two different vehicles answered


def test_simulate_json_is_one_document_for_several_lambdas(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "--lambda", "0.2,0.7", "--distance", "12", "--goal-change", "1:8", "--json"]
    assert main(args) == 0
    text = capsys.readouterr().out
    doc = json.loads(text)  # one document: json.loads refuses two lines of JSON
    assert text.count("\n") == 1 and [r["lambda"] for r in doc["runs"]] == [0.2, 0.7]
    assert doc["goal_change"] == {"t_s": 1.0, "goal_ne_m": [8.0, 0.0]}
    assert doc["runs"][0]["energy_kj"] != doc["runs"][1]["energy_kj"]  # two flights, each its own figures
