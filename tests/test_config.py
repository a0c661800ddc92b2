"""Configuration loading: the shipped YAML is the embedded default, and every kind of bad
value is an error that names its key path."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtdpd.config import Config, config_from_dict, load_config, replace_in
from rtdpd.errors import ConfigError

SHIPPED = Path(__file__).resolve().parents[1] / "config" / "rtdpd.yaml"


def test_shipped_yaml_equals_embedded_default() -> None:
    assert load_config(SHIPPED) == Config()
    assert load_config(None) == Config()


def test_default_is_table_1_f550() -> None:
    cfg = Config()
    a = cfg.airframe
    assert (a.mass_kg, a.arm_length_m, a.rotor_count) == (3.4, 0.27, 6)
    assert (a.thrust_coefficient, a.power_coefficient, a.power_exponent) == (9.85e-6, 2e-8, 3.3659)
    assert a.max_velocity_mps == 12.0 and a.inertia_kgm2 == (0.037, 0.037, 0.05)
    assert cfg.payload.frontal_area_m2 == 0.12
    assert (cfg.controller.velocity_kp, cfg.controller.attitude_kd, cfg.controller.position_kp) == (0.15, 8.0, 0.4)


@pytest.mark.parametrize(
    ("data", "path", "fragment"),
    [
        ({"planner": {"horizon_stagse": 10}}, "planner.horizon_stagse", "unknown key; allowed here: interval_m"),
        ({"plannr": {}}, "plannr", "unknown key"),
        ({"planner": {"horizon_stages": "ten"}}, "planner.horizon_stages", "must be an integer"),
        ({"planner": {"horizon_stages": 2.5}}, "planner.horizon_stages", "must be an integer"),
        ({"planner": {"dv_mps": True}}, "planner.dv_mps", "must be a number"),
        ({"planner": {"default_lambda": 1.5}}, "planner.default_lambda", "within [0.0, 1.0]"),
        ({"airframe": {"mass_kg": 0}}, "airframe.mass_kg", "within (0.0, 100.0] kg"),
        ({"airframe": {"mass_kg": float("nan")}}, "airframe.mass_kg", "finite"),
        ({"airframe": {"inertia_kgm2": [1, 2]}}, "airframe.inertia_kgm2", "list of 3 numbers"),
        ({"airframe": {"inertia_kgm2": [1, "x", 2]}}, "airframe.inertia_kgm2[1]", "must be a number"),
        ({"airframe": {"frame_drag": {"coefficent": 1}}}, "airframe.frame_drag.coefficent", "unknown key"),
        ({"airframe": {"frame_drag": 3}}, "airframe.frame_drag", "must be a mapping"),
        ({"environment": {"hellman": "windy"}}, "environment.hellman", "must be one of unstable-open-water"),
        ({"environment": {"hellman": 1.2}}, "environment.hellman", "within [0.0, 1.0]"),
        ({"planner": {"energy_norm_j": "lots"}}, "planner.energy_norm_j", "a number or auto"),
        ({"planner": {"v_max_mps": 13.0}}, "planner.v_max_mps", "exceeds airframe.max_velocity_mps"),
        ({"environment": {"altitude_m": 5, "ground_elevation_m": 10}}, "environment.altitude_m", "not above"),
        ([1, 2], "(top level)", "must be a mapping"),
    ],
)
def test_bad_values_name_their_key(data: object, path: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert err.value.path == path
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_good_values_are_coerced() -> None:
    cfg = config_from_dict(
        {
            "planner": {"interval_m": 2, "energy_norm_j": 5000, "time_norm_s": "auto"},
            "environment": {"hellman": 0.3},
            "airframe": {"inertia_kgm2": [1, 2, 3]},
        }
    )
    assert cfg.planner.interval_m == 2.0 and isinstance(cfg.planner.interval_m, float)
    assert cfg.planner.energy_norm_j == 5000.0 and cfg.planner.time_norm_s is None
    assert cfg.environment.hellman_exponent == 0.3
    assert cfg.airframe.inertia_kgm2 == (1.0, 2.0, 3.0)
    assert config_from_dict({"environment": {"hellman": "stable-inhabited"}}).environment.hellman_exponent == 0.60


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  horizon_stagse: 10\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: planner\.horizon_stagse: unknown key"):
        load_config(bad)
    broken = tmp_path / "broken.yaml"
    broken.write_text("planner: [\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: line \d+: not valid YAML"):
        load_config(broken)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(empty) == Config()


def test_replace_in_validates() -> None:
    cfg = replace_in(Config(), "planner", dv_mps=0.5)
    assert cfg.planner.dv_mps == 0.5
    with pytest.raises(ConfigError, match=r"planner\.dv_mps"):
        replace_in(Config(), "planner", dv_mps=-1.0)
