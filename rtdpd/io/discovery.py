"""The link's system bookkeeping's old import path; it lives in :mod:`rtdpd.io.mavsdk.discovery`."""

from rtdpd.io.mavsdk.discovery import LISTEN_S, WATCH_S, Discovery, Heard

__all__ = ["LISTEN_S", "WATCH_S", "Discovery", "Heard"]
