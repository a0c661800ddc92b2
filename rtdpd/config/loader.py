"""From files and mappings to a :class:`Config`: the one way a configuration is made.

:func:`load_config` reads a YAML file (or takes the embedded default) and lays an airframe file
over it; :func:`config_from_dict` validates a parsed mapping field by field, then across fields;
:func:`replace_in` changes one section of a config as a file would. Every error is a
:class:`ConfigError` naming the key path and, when there is one, the file.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from rtdpd.config import airframe_battery
from rtdpd.config.airframes import airframe_overlay
from rtdpd.config.checks import cross_checks
from rtdpd.config.schema import Config
from rtdpd.config.validation import build, with_source
from rtdpd.errors import ConfigError

if TYPE_CHECKING:
    from pathlib import Path


def config_from_dict(data: object, source: str | None = None) -> Config:
    """Validate a parsed mapping into a :class:`Config`; errors name the key path."""
    try:
        cfg = build(Config, data, "")
        cross_checks(cfg)
    except ConfigError as exc:
        if (named := with_source(exc, source)) is exc:
            raise
        raise named from exc
    return cfg


def load_config(path: str | Path | None = None, airframe: str | Path | None = None) -> Config:
    """Read a YAML file (or return the embedded default when ``path`` is None), with an
    airframe file laid over it.

    ``airframe`` is a bundled airframe's name (:func:`bundled_airframes`: ``f550``,
    ``sih_quadx``) or the path of an airframe file (see :func:`airframe_overlay`); its keys
    win over the main file's, which keeps everything it does not set.

    Whatever the files hold, the outcome is a :class:`Config` or a :class:`ConfigError`
    naming the file, in bounded time and memory (see :mod:`rtdpd.config.limits`).
    """
    source = None if path is None else str(path)
    main = None if path is None else _read(path)
    cfg = Config() if path is None else config_from_dict(main, source=source)
    if airframe is None:
        return cfg
    base: dict[str, object] = dataclasses.asdict(cfg)
    overlay = airframe_battery.with_battery(airframe_overlay(airframe), main, dataclasses.asdict(cfg.battery))
    return config_from_dict(_merged(base, overlay), source=config_source(path, airframe))


def _read(path: str | Path) -> object:
    # PyYAML is imported when a file is read, not with rtdpd.config: the CLI's light commands
    # and every user of the embedded default start without it.
    from rtdpd.config.bounded_yaml import read_yaml_file

    return read_yaml_file(path)


def config_source(path: str | Path | None, airframe: str | Path | None) -> str | None:
    """How an error names a configuration: the file, and the airframe laid over it."""
    if airframe is None:
        return None if path is None else str(path)
    return f"{'the embedded default' if path is None else path} with airframe {airframe}"


def _merged(base: dict[str, object], overlay: dict[str, object]) -> dict[str, object]:
    """``base`` with ``overlay``'s values; mappings merge key by key, anything else replaces."""
    out = dict(base)
    for key, value in overlay.items():
        below = out.get(key)
        if isinstance(value, dict) and isinstance(below, dict):
            out[key] = _merged(below, value)
        else:
            out[key] = value
    return out


def replace_in(cfg: Config, section: str, **changes: object) -> Config:
    """Return ``cfg`` with fields of one section changed, validated like a file would be."""
    current = dataclasses.asdict(cfg)
    current[section].update(changes)
    return config_from_dict(current)
