"""Configuration: YAML mapped onto frozen dataclasses, validated key by key.

The dataclass defaults *are* the embedded default (the DJI F550 of the paper's Table 1);
``config/rtdpd.yaml`` spells the same values out with comments, and a test keeps the two
equal. Every error names the dotted key path and what is allowed, because the person
reading it is standing next to a drone with a laptop.

One job per module: :mod:`~rtdpd.config.schema` (the sections and their fields' rules),
:mod:`~rtdpd.config.validation` (a mapping held to those rules), :mod:`~rtdpd.config.checks`
(rules across fields), :mod:`~rtdpd.config.bounded_yaml` and :mod:`~rtdpd.config.limits` (what a
file may make us read and build), :mod:`~rtdpd.config.loader` (files and mappings to a
:class:`Config`), :mod:`~rtdpd.config.airframes` (airframe files laid over a config, the bundled
ones in :mod:`rtdpd.airframes`, their pack in :mod:`~rtdpd.config.airframe_battery`) and
:mod:`~rtdpd.config.link_url` (MAVSDK connection URLs). Import from here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rtdpd.config.airframes import AIRFRAME_SECTIONS, AIRFRAME_SIM_KEYS, airframe_overlay, bundled_airframes
from rtdpd.config.limits import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_NODES,
    MAX_NUMBER_DIGITS,
    MAX_STRING_CHARS,
    SHOW_CHARS,
)
from rtdpd.config.link_url import LINK_SCHEMES, SERIAL_BAUDS, LinkUrl, parse_link_url
from rtdpd.config.loader import config_from_dict, config_source, load_config, replace_in
from rtdpd.config.schema import (
    OFFBOARD_LOSS_ENDS_FLIGHT,
    OFFBOARD_LOSS_KEEPS_FLYING,
    ROTOR_COUNTS,
    AirframeConfig,
    BatteryConfig,
    Config,
    ControllerConfig,
    EnvelopeConfig,
    EnvironmentConfig,
    FrameDragConfig,
    GcsConfig,
    GripperConfig,
    LinkConfig,
    MissionConfig,
    PayloadConfig,
    PlannerConfig,
    PowerConfig,
    Px4Config,
    ServiceConfig,
    SimConfig,
    TelemetryConfig,
    VehicleConfig,
)

if TYPE_CHECKING:
    from rtdpd.config.bounded_yaml import parse_yaml


def __getattr__(name: str) -> object:
    """``parse_yaml`` on first use: PyYAML is not imported with rtdpd.config (see rtdpd.config.loader)."""
    if name == "parse_yaml":
        from rtdpd.config.bounded_yaml import parse_yaml

        return parse_yaml
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "AIRFRAME_SECTIONS",
    "AIRFRAME_SIM_KEYS",
    "LINK_SCHEMES",
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_NUMBER_DIGITS",
    "MAX_STRING_CHARS",
    "OFFBOARD_LOSS_ENDS_FLIGHT",
    "OFFBOARD_LOSS_KEEPS_FLYING",
    "ROTOR_COUNTS",
    "SERIAL_BAUDS",
    "SHOW_CHARS",
    "AirframeConfig",
    "BatteryConfig",
    "Config",
    "ControllerConfig",
    "EnvelopeConfig",
    "EnvironmentConfig",
    "FrameDragConfig",
    "GcsConfig",
    "GripperConfig",
    "LinkConfig",
    "LinkUrl",
    "MissionConfig",
    "PayloadConfig",
    "PlannerConfig",
    "PowerConfig",
    "Px4Config",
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
