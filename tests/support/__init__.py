"""What the tests share: waiting (bounded, failing with what was awaited), free loopback ports,
and capturing the daemon's ``log(event, level, **fields)`` calls. One place for each."""

from support.capture import EventLog
from support.ports import free_udp_port
from support.waiting import until, until_sync, wait_for

__all__ = ["EventLog", "free_udp_port", "until", "until_sync", "wait_for"]
