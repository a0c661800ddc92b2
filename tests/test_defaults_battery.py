"""An airframe file carries its battery: the pack the battery checks plan against."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rtdpd.config import Config, bundled_airframes, load_config
from rtdpd.config.airframe_battery import pack_mah
from rtdpd.errors import ConfigError
from rtdpd.mission.energy_budget import BatteryBudget

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "config" / "rtdpd.yaml"


def _write(folder: Path, data: object, name: str) -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_sih_quadx_plans_against_its_own_pack_not_the_f550s() -> None:
    f550, sih = load_config(), load_config(airframe="sih_quadx")
    assert f550.battery.capacity_wh == 74.0
    assert (sih.battery.capacity_wh, sih.battery.cells, sih.battery.reserve_pct) == (22.2, 4, 20.0)
    # The test vehicle flies the same pack, so its remaining % means the same energy.
    assert (sih.vehicle.battery_cells, sih.vehicle.battery_capacity_mah) == (4, 1500.0)
    budget = BatteryBudget(sih.battery.capacity_wh, sih.battery.reserve_pct, 100.0)
    assert budget.available_j == pytest.approx(0.8 * 22.2 * 3600.0)


def test_the_shipped_config_leaves_the_pack_to_the_airframe() -> None:
    """/etc/rtdpd/rtdpd.yaml is a copy of config/rtdpd.yaml: it must not pin the F550's 74 Wh."""
    assert load_config(SHIPPED).battery.capacity_wh == 74.0
    cfg = load_config(SHIPPED, airframe="sih_quadx")
    assert (cfg.battery.capacity_wh, cfg.vehicle.battery_capacity_mah) == (22.2, 1500.0)


def test_a_config_files_explicit_battery_wins_over_the_airframes(tmp_path: Path) -> None:
    main = _write(tmp_path, {"battery": {"capacity_wh": 30.0}}, "main.yaml")
    cfg = load_config(main, airframe="sih_quadx")
    assert cfg.battery.capacity_wh == 30.0  # the pack plugged in today
    assert cfg.battery.cells == 4 and cfg.battery.reserve_pct == 20.0  # the rest: the airframe's
    assert cfg.vehicle.battery_capacity_mah == pack_mah(30.0, 4) == 2027.0  # the vehicle follows what is in force
    both = _write(tmp_path, {"battery": {"reserve_pct": 30.0}, "vehicle": {"battery_capacity_mah": 999.0}}, "b.yaml")
    cfg = load_config(both, airframe="sih_quadx")
    assert (cfg.battery.capacity_wh, cfg.battery.reserve_pct) == (22.2, 30.0)
    assert cfg.vehicle.battery_capacity_mah == 999.0


def test_an_airframe_file_with_a_battery(tmp_path: Path) -> None:
    frame = bundled_airframes()["sih_quadx"]
    frame["battery"] = {"capacity_wh": 99.9, "cells": 6}
    cfg = load_config(airframe=_write(tmp_path, frame, "big.yaml"))
    assert (cfg.battery.capacity_wh, cfg.battery.cells, cfg.battery.reserve_pct) == (99.9, 6, 20.0)
    assert cfg.vehicle.battery_cells == 6 and cfg.vehicle.battery_capacity_mah == pack_mah(99.9, 6)
    without = bundled_airframes()["sih_quadx"]
    del without["battery"]
    cfg = load_config(airframe=_write(tmp_path, without, "nobat.yaml"))
    assert cfg.battery == Config().battery and cfg.vehicle == Config().vehicle  # as before: the main file's


@pytest.mark.parametrize(
    ("battery", "where", "problem"),
    [
        ({"action": "land"}, "battery.action", "an airframe's battery holds capacity_wh, cells, reserve_pct"),
        ({"capacity_wh": 0.5}, "battery.capacity_wh", "1"),
        ({"cells": 2.5}, "battery.cells", "integer"),
    ],
)
def test_an_airframe_battery_is_checked_key_by_key(tmp_path: Path, battery: dict, where: str, problem: str) -> None:
    frame = bundled_airframes()["sih_quadx"]
    frame["battery"] = battery
    with pytest.raises(ConfigError) as err:
        load_config(airframe=_write(tmp_path, frame, "bad.yaml"))
    assert err.value.path == where and problem in err.value.problem
    assert "bad.yaml" in str(err.value)


def test_a_derived_vehicle_pack_stays_within_its_range(tmp_path: Path) -> None:
    frame = bundled_airframes()["sih_quadx"]
    frame["battery"] = {"capacity_wh": 1.0, "cells": 14}  # 19 mAh: below the test vehicle's 100
    cfg = load_config(airframe=_write(tmp_path, frame, "tiny.yaml"))
    assert cfg.battery.capacity_wh == 1.0 and cfg.vehicle.battery_capacity_mah == 100.0
