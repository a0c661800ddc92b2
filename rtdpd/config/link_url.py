"""MAVSDK connection URLs (``link.url``, ``link.forward_url``), checked as MAVSDK 4 parses them.

MAVSDK itself answers a bad URL with CONNECTION_URL_INVALID and nothing more; here every
problem is a one-line :class:`ConfigError` naming the key and what is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass

from rtdpd.config.limits import show as _show
from rtdpd.errors import ConfigError

#: MAVSDK 4's connection schemes (its cli_arg.cpp; udp:// and tcp:// are deprecated there).
LINK_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial", "serial_flowcontrol")
#: The baud rates MAVSDK 4's serial connection accepts (others fail with BAUDRATE_UNKNOWN).
SERIAL_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000,
                1500000, 2000000, 2500000, 3000000, 3500000, 4000000)  # fmt: skip


@dataclass(frozen=True)
class LinkUrl:
    """A MAVSDK connection URL taken apart: ``host``/``port`` for UDP and TCP, ``path``/``baud`` for serial."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 0

    @property
    def serial(self) -> bool:
        return self.scheme in ("serial", "serial_flowcontrol")

    @property
    def loopback(self) -> bool:
        if self.host == "localhost":
            return True
        import ipaddress  # only the forward URL's check needs it; not loaded with rtdpd.config

        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False


def parse_link_url(key: str, url: str) -> LinkUrl:
    """Check ``url`` as MAVSDK 4 would parse it (``udpin://HOST:PORT``, ``serial:///dev/ttyACM0:921600``)
    and say what is wrong naming ``key``: MAVSDK itself only answers CONNECTION_URL_INVALID."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in LINK_SCHEMES:
        hint = (
            " (deprecated in MAVSDK: use udpin:// to listen or udpout:// to send)" if scheme in ("udp", "tcp") else ""
        )
        raise ConfigError(
            key, f"must start with one of {', '.join(s + '://' for s in LINK_SCHEMES)}; got {_show(url)}{hint}"
        )
    where, colon, number = rest.rpartition(":")
    if scheme in ("serial", "serial_flowcontrol"):
        if not colon or not where.startswith("/"):
            raise ConfigError(
                key, f"must be {scheme}:///path/to/device:BAUD (e.g. serial:///dev/ttyACM0:921600); got {_show(url)}"
            )
        if not number.isdigit() or int(number) not in SERIAL_BAUDS:
            raise ConfigError(key, f"baud rate must be one of {', '.join(map(str, SERIAL_BAUDS))}; got {_show(number)}")
        return LinkUrl(scheme, path=where, baud=int(number))
    if not colon or not where:
        raise ConfigError(key, f"must be {scheme}://HOST:PORT; got {_show(url)}")
    if not number.isdigit() or not 1 <= int(number) <= 65535:
        raise ConfigError(key, f"port must be a number within 1..65535; got {_show(number)}")
    if scheme.endswith("out") and where == "0.0.0.0":
        raise ConfigError(key, f"{scheme}:// needs the address to send to; 0.0.0.0 only works with {scheme[:-3]}in://")
    return LinkUrl(scheme, host=where, port=int(number))
