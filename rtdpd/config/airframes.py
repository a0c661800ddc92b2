"""Airframe files: a partial config (``airframe:``, and ``controller:``, ``payload:``, ``battery:``,
the motor keys of ``sim:``) laid over the main one by ``load_config(airframe=...)``.

By bundled name (:func:`bundled_airframes`) or by path; a file is read through the same bounded
reader as a config and checked key by key, and its errors name it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING

from rtdpd import airframes as bundled
from rtdpd.config import airframe_battery
from rtdpd.config.limits import show as _show
from rtdpd.config.limits import show_key as _show_key
from rtdpd.config.schema import AirframeConfig, BatteryConfig, Config, SimConfig
from rtdpd.config.validation import build, with_source
from rtdpd.errors import ConfigError

if TYPE_CHECKING:
    from pathlib import Path

#: Sections an airframe file may hold; of ``sim`` only the keys that describe the motors.
AIRFRAME_SECTIONS = ("airframe", "controller", "payload", "battery", "sim")
AIRFRAME_SIM_KEYS = ("max_rotor_speed_rad_s", "rotor_inertia_kgm2")


def _plain(value: object) -> object:
    """Dataclass-dict values as YAML would give them (tuples as lists)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _plain_file(data: Mapping[str, object]) -> dict[str, object]:
    return {k: _plain(v) for k, v in data.items()}


def bundled_airframes() -> dict[str, dict[str, object]]:
    """The airframes rtdpd ships, name → airframe-file data (fresh copies).

    ``f550`` is the embedded default's airframe and motors, so ``--airframe f550`` puts a
    main file's airframe back to the paper's; the others are in :mod:`rtdpd.airframes`.
    """
    sim = SimConfig()
    f550: dict[str, object] = {
        "airframe": _plain(dataclasses.asdict(AirframeConfig())),
        "battery": {key: getattr(BatteryConfig(), key) for key in airframe_battery.AIRFRAME_BATTERY_KEYS},
        "sim": {key: getattr(sim, key) for key in AIRFRAME_SIM_KEYS},
    }
    return {"f550": f550, **{name: _plain_file(data) for name, data in bundled.BUNDLED.items()}}


def airframe_overlay(airframe: str | Path) -> dict[str, object]:
    """The data of an airframe file, by bundled name or path, checked key by key.

    A name that is not bundled is read as a file (through the same bounded reader as a
    config) when it looks like one: it has a directory part or a ``.yaml``/``.yml`` suffix,
    or exists. The file must hold an ``airframe:`` section and nothing but
    :data:`AIRFRAME_SECTIONS`; errors name the file.
    """
    known = bundled_airframes()
    text = str(airframe)
    if text in known:
        return known[text]
    names = ", ".join(known)
    # pathlib and PyYAML only once a file is read: importing rtdpd.config stays light (rtdpd.config.loader)
    from pathlib import Path

    from rtdpd.config.bounded_yaml import read_yaml_file

    if not text or "\x00" in text:
        raise ConfigError("(airframe)", f"{_show(text)} is not an airframe name or file; bundled: {names}")
    path = Path(text)
    if path.parent == Path(".") and path.suffix not in (".yaml", ".yml") and not os.path.lexists(path):
        raise ConfigError("(airframe)", f"unknown airframe {_show(text)}; bundled: {names}, or give an airframe file")
    data = read_yaml_file(path)
    try:
        return _checked_airframe_file(data)
    except ConfigError as exc:
        if (named := with_source(exc, text)) is exc:
            raise
        raise named from exc


def _checked_airframe_file(data: object) -> dict[str, object]:
    """``data`` if it is an airframe file: only its sections and keys, each valid as in a config."""
    if not isinstance(data, dict):
        raise ConfigError("(top level)", f"must be a mapping of keys, got {type(data).__name__}")
    allowed = f"an airframe file holds {', '.join(AIRFRAME_SECTIONS[:-1])} and sim ({', '.join(AIRFRAME_SIM_KEYS)})"
    for key in data:
        if key not in AIRFRAME_SECTIONS:
            raise ConfigError(_show_key(key), f"not an airframe setting; {allowed}")
    if "airframe" not in data:
        raise ConfigError("airframe", f"missing: an airframe file needs this section ({allowed})")
    sim = data.get("sim")
    if isinstance(sim, dict):
        for key in sim:
            if key not in AIRFRAME_SIM_KEYS:
                raise ConfigError(f"sim.{_show_key(key)}", f"not an airframe setting; {allowed}")
    battery = data.get("battery")
    if isinstance(battery, dict):
        for key in battery:
            if key not in airframe_battery.AIRFRAME_BATTERY_KEYS:
                keys = ", ".join(airframe_battery.AIRFRAME_BATTERY_KEYS)
                where = f"battery.{_show_key(key)}"
                raise ConfigError(where, f"not an airframe setting; an airframe's battery holds {keys}")
    build(Config, data, "")  # every key and value as a config file would be checked
    return data
