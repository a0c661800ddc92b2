"""The link's open checks' old import path; they live in :mod:`rtdpd.io.mavsdk.open_checks`."""

from rtdpd.io.mavsdk.open_checks import (
    SERIAL_GLOBS,
    SNIFF_S,
    check_bind,
    check_link_free,
    check_link_open,
    check_serial,
    holders,
    no_autopilot,
    open_failed,
    port_in_use,
    serial_devices,
    sniff_serial,
)

__all__ = [
    "SERIAL_GLOBS",
    "SNIFF_S",
    "check_bind",
    "check_link_free",
    "check_link_open",
    "check_serial",
    "holders",
    "no_autopilot",
    "open_failed",
    "port_in_use",
    "serial_devices",
    "sniff_serial",
]
