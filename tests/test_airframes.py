"""Airframe files: the bundled ones, laying one over a config, and the errors a pilot sees."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from rtdpd.cli import main
from rtdpd.config import AirframeConfig, Config, FrameDragConfig, bundled_airframes, load_config, parse_yaml
from rtdpd.errors import ConfigError
from rtdpd.physics.atmosphere import G0
from rtdpd.sim import Environment6Dof, Multirotor, MultirotorParams, simulate_transport

ROOT = Path(__file__).resolve().parents[1]
FILES = ROOT / "config" / "airframes"


def _write(folder: Path, data: object, name: str) -> Path:
    path = folder / name
    path.write_text(json.dumps(data), encoding="utf-8")  # JSON is YAML
    return path


@pytest.mark.parametrize("name", sorted(bundled_airframes()))
def test_config_airframes_files_equal_the_bundled_ones(name: str) -> None:
    path = FILES / f"{name}.yaml"
    assert parse_yaml(path.read_text(encoding="utf-8")) == bundled_airframes()[name]
    assert load_config(airframe=path) == load_config(airframe=name)


def test_every_file_in_config_airframes_is_bundled() -> None:
    assert sorted(p.stem for p in FILES.glob("*.yaml")) == sorted(bundled_airframes())


def test_f550_is_the_embedded_default() -> None:
    assert load_config(airframe="f550") == Config()
    assert load_config(ROOT / "config" / "rtdpd.yaml", airframe="f550") == Config()


@pytest.mark.parametrize("name", sorted(bundled_airframes()))
def test_bundled_airframes_leave_nothing_to_the_main_config(name: str, tmp_path: Path) -> None:
    """A bundled airframe sets every airframe key, so the F550's never leak into it."""
    airframe = bundled_airframes()[name]["airframe"]
    assert set(airframe) == {f.name for f in dataclasses.fields(AirframeConfig)}
    assert set(airframe["frame_drag"]) == {f.name for f in dataclasses.fields(FrameDragConfig)}
    heavy = {"airframe": {"mass_kg": 9.0, "frame_drag": {"top_area_m2": 1.0}}, "sim": {"rotor_inertia_kgm2": 0.5}}
    assert load_config(_write(tmp_path, heavy, "heavy.yaml"), airframe=name) == load_config(airframe=name)


def test_sih_quadx_is_px4s_sih_quadrotor() -> None:
    cfg = load_config(airframe="sih_quadx")
    a = cfg.airframe
    assert (a.mass_kg, a.inertia_kgm2, a.rotor_count, a.geometry) == (1.0, (0.025, 0.025, 0.030), 4, "x")
    params = MultirotorParams.from_config(dataclasses.replace(cfg, payload=dataclasses.replace(cfg.payload, mass_kg=0)))
    assert a.thrust_coefficient * cfg.sim.max_rotor_speed_rad_s**2 == pytest.approx(5.0)  # SIH_T_MAX per rotor
    assert params.max_total_thrust_n == pytest.approx(20.0)
    assert a.torque_coefficient / a.thrust_coefficient == pytest.approx(0.1 / 5.0)  # SIH_Q_MAX / SIH_T_MAX
    # SIH_L_ROLL and SIH_L_PITCH are the lever arms of PX4's X layout.
    for rotor in params.rotors:
        assert (abs(rotor.x_m), abs(rotor.y_m)) == pytest.approx((0.2, 0.2))
    assert a.frame_drag.linear_n_per_mps == 1.0 and a.frame_drag.coefficient == 0.0  # SIH_KDV, no area drag
    assert a.motor_time_constant_s == 0.05  # SIH_T_TAU


def test_sih_quadx_hovers_and_flies_a_transport() -> None:
    cfg = load_config(airframe="sih_quadx")
    veh = Multirotor(MultirotorParams.from_config(cfg), Environment6Dof(cfg), cfg.sim.dt_s, 2 * cfg.sim.dt_s)
    veh.s[6], veh.s[8] = 0.1, 0.3
    for k in range(3000):
        if k % 5 == 0:
            veh.velocity_control(veh.position_velocity((0.0, 0.0, 0.0)), 5 * cfg.sim.dt_s)
        if k % 2 == 0:
            veh.attitude_control()
        veh.step()
    assert abs(veh.ned_position()[2]) < 0.02 and max(abs(x) for x in veh.s[6:9]) < 0.01
    assert veh.rotor_wrench()[0] == pytest.approx(veh.p.mass_kg * G0, rel=1e-3)
    r = simulate_transport(cfg, 0.5, 30.0)
    assert r.final_error_m <= cfg.mission.arrival_tolerance_m and not r.plan_failures
    assert r.energy_j / r.time_s < 2 * 121.0  # a 1 kg quad, not a 3.4 kg hexa (577 W hover)


def test_airframe_keys_win_and_everything_else_stays(tmp_path: Path) -> None:
    main_file = _write(tmp_path, {"planner": {"horizon_stages": 7}, "controller": {"velocity_kp": 0.2}}, "main.yaml")
    cfg = load_config(main_file, airframe="sih_quadx")
    assert cfg.planner.horizon_stages == 7 and cfg.controller.velocity_kp == 0.2
    assert cfg.airframe == load_config(airframe="sih_quadx").airframe
    own = _write(
        tmp_path,
        {"airframe": {"mass_kg": 3.0, "frame_drag": {"linear_n_per_mps": 0.5}}, "payload": {"mass_kg": 0.5}},
        "a.yaml",
    )
    mine = load_config(main_file, airframe=own)
    assert (mine.airframe.mass_kg, mine.payload.mass_kg, mine.planner.horizon_stages) == (3.0, 0.5, 7)
    assert mine.airframe.frame_drag == dataclasses.replace(FrameDragConfig(), linear_n_per_mps=0.5)


@pytest.mark.parametrize(
    ("data", "path", "fragment"),
    [
        ({"planner": {"dv_mps": 0.2}, "airframe": {}}, "planner", "not an airframe setting; an airframe file holds"),
        ({"airframe": {}, "sim": {"dt_s": 0.001}}, "sim.dt_s", "not an airframe setting"),
        ({"controller": {"velocity_kp": 0.2}}, "airframe", "missing"),
        ({"airframe": {"mass_kg": -1}}, "airframe.mass_kg", "within (0.0, 100.0] kg"),
        ({"airframe": {"rotor_count": 5, "geometry": "x"}}, "airframe.rotor_count", "must be one of 4 (quadrotor)"),
        ([1, 2], "(top level)", "must be a mapping"),
    ],
)
def test_bad_airframe_files_name_the_file_and_key(data: object, path: str, fragment: str, tmp_path: Path) -> None:
    f = _write(tmp_path, data, "bad.yaml")
    with pytest.raises(ConfigError) as err:
        load_config(airframe=f)
    assert err.value.path == path and fragment in str(err.value)
    assert err.value.source == str(f)


def test_a_mismatch_found_after_merging_names_both_files(tmp_path: Path) -> None:
    f = _write(tmp_path, {"airframe": {"rotor_count": 4}}, "quad.yaml")
    with pytest.raises(ConfigError) as err:
        load_config(airframe=f)
    assert err.value.path == "airframe.geometry" and "for 4 rotors use x or plus" in str(err.value)
    assert err.value.source == f"the embedded default with airframe {f}"


def test_unknown_names_and_missing_files() -> None:
    with pytest.raises(ConfigError, match=r"unknown airframe 'sih_quad'; bundled: f550, sih_quadx"):
        load_config(airframe="sih_quad")
    with pytest.raises(ConfigError, match="cannot read") as err:
        load_config(airframe="no/such/airframe.yaml")
    assert err.value.source == "no/such/airframe.yaml"


def test_plan_with_the_sih_airframe(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["plan", "--lambda", "0.5", "--distance", "150", "--json"]
    assert main([*args, "--airframe", "sih_quadx"]) == 0
    quad = json.loads(capsys.readouterr().out)
    assert main(args) == 0
    hexa = json.loads(capsys.readouterr().out)
    assert quad["replans"] == hexa["replans"] == 150
    # A 1 kg quad (121 W hover) against the 3.4 kg hexa (577 W), slower for its linear drag.
    assert quad["energy_kj"] < 0.6 * hexa["energy_kj"]
    assert max(p["v_mps"] for p in quad["profile"]) < max(p["v_mps"] for p in hexa["profile"])


@pytest.mark.parametrize("command", ["plan", "simulate", "sim-vehicle", "serve", "demo"])
@pytest.mark.parametrize(
    ("airframe", "fragment"),
    [("sih_quad", "unknown airframe 'sih_quad'"), ("missing.yaml", "missing.yaml: (file): cannot read")],
)
def test_bad_airframe_exits_2_with_one_line(
    command: str,
    airframe: str,
    fragment: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main([command, "--airframe", airframe]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rtdpd: config error: ") and fragment in err
    assert err.count("\n") == 1


def test_cross_check_errors_of_the_cli_name_config_and_airframe(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, {"airframe": {"max_velocity_mps": 5.0}}, "slow.yaml")
    assert main(["plan", "--airframe", "slow.yaml"]) == 2
    err = capsys.readouterr().err
    assert "the embedded default with airframe slow.yaml: planner.v_max_mps" in err
    assert err.count("\n") == 1
