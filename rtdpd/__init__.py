"""rtdpd: fly a multi-rotor from A to B on an RTDP-optimised velocity profile."""

__version__ = "0.1.0"
