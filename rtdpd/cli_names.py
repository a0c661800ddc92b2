"""Moved to :mod:`rtdpd.cli.names`; this path keeps working."""

from rtdpd.cli.names import print_names_as_typed, refuse_empty_names

__all__ = ["print_names_as_typed", "refuse_empty_names"]
