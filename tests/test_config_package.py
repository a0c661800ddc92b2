"""The rtdpd.config package: the old module's names all still import from it, it stays light to
import, and the rules in the schema's field metadata are the ones validation reads."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import typing

import pytest

import rtdpd.config
from rtdpd.config import Config
from rtdpd.config.validation import FieldRules

#: Every public name of the single-module rtdpd/config.py this package replaced.
OLD_NAMES = [
    "AIRFRAME_SECTIONS",
    "AIRFRAME_SIM_KEYS",
    "AirframeConfig",
    "BatteryConfig",
    "Config",
    "ControllerConfig",
    "EnvelopeConfig",
    "EnvironmentConfig",
    "FrameDragConfig",
    "GcsConfig",
    "GripperConfig",
    "LINK_SCHEMES",
    "LinkConfig",
    "LinkUrl",
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_NUMBER_DIGITS",
    "MAX_STRING_CHARS",
    "MissionConfig",
    "OFFBOARD_LOSS_ENDS_FLIGHT",
    "OFFBOARD_LOSS_KEEPS_FLYING",
    "PayloadConfig",
    "PlannerConfig",
    "PowerConfig",
    "Px4Config",
    "ROTOR_COUNTS",
    "SERIAL_BAUDS",
    "SHOW_CHARS",
    "ServiceConfig",
    "SimConfig",
    "TelemetryConfig",
    "VehicleConfig",
    "airframe_overlay",
    "bundled_airframes",
    "config_from_dict",
    "config_source",
    "load_config",
    "parse_link_url",
    "parse_yaml",
    "replace_in",
]


def test_every_name_of_the_old_module_imports_from_the_package() -> None:
    assert sorted(rtdpd.config.__all__) == sorted(OLD_NAMES)
    for name in OLD_NAMES:
        assert getattr(rtdpd.config, name) is not None, name
    namespace: dict[str, object] = {}
    exec("from rtdpd.config import *", namespace)
    assert set(OLD_NAMES) <= set(namespace)


def test_the_old_airframe_modules_still_import() -> None:
    from rtdpd.airframe_battery import AIRFRAME_BATTERY_KEYS, pack_mah, with_battery
    from rtdpd.airframes import BUNDLED
    from rtdpd.config import airframe_battery

    assert pack_mah is airframe_battery.pack_mah and with_battery is airframe_battery.with_battery
    assert AIRFRAME_BATTERY_KEYS == ("capacity_wh", "cells", "reserve_pct")
    assert set(BUNDLED) < set(rtdpd.config.bundled_airframes())


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'parse_yml'"):
        _ = rtdpd.config.parse_yml  # type: ignore[attr-defined]


_PROBE = """
import json, sys
import rtdpd.config
before = sorted(m for m in sys.modules if m.split(".")[0] in ("yaml", "numpy", "mavsdk"))
rtdpd.config.load_config()
default = sorted(m for m in sys.modules if m.split(".")[0] == "yaml")
from rtdpd.config import parse_yaml
data = parse_yaml("a: 1")
print(json.dumps({"before": before, "default": default, "data": data, "yaml": "yaml" in sys.modules}))
"""


def test_importing_it_loads_no_yaml_until_a_file_is_read() -> None:
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=60, check=True)
    reply = json.loads(out.stdout.strip().splitlines()[-1])
    assert reply["before"] == []  # no PyYAML, let alone numpy or mavsdk
    assert reply["default"] == []  # the embedded default needs no parser
    assert reply["data"] == {"a": 1} and reply["yaml"] is True


def _fields(cls: type) -> typing.Iterator[tuple[str, dataclasses.Field[object]]]:
    for f in dataclasses.fields(cls):
        hint = typing.get_type_hints(cls)[f.name]
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            yield from ((f"{f.name}.{p}", g) for p, g in _fields(hint))
        else:
            yield f.name, f


def test_field_metadata_holds_only_the_rules_validation_reads() -> None:
    known = set(FieldRules.__annotations__)
    seen: set[str] = set()
    for path, f in _fields(Config):
        extra = set(f.metadata) - known
        assert not extra, f"{path}: metadata keys {sorted(extra)} are not FieldRules"
        seen |= set(f.metadata)
    assert seen == known  # every rule is used by some field
