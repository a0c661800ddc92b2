"""The daemon as a MAVLink component of its own on the autopilot link, for ground-station commands.

MAVSDK 4's MavlinkDirectServer plugin, on a server component with ``gcs.component_id`` (191,
MAV_COMP_ID_ONBOARD_COMPUTER, by default; MAVSDK's own stays 195), hands over the COMMAND_LONG and
COMMAND_INT addressed to that component and nothing else; MAVSDK then acks none of them itself, so
every command gets exactly the COMMAND_ACK the service sends. A ground station reaches it through
PX4's MAVLink forwarding (MAV_x_FORWARD on the GCS link and on the companion link), which passes on
what is not addressed to the autopilot (component 1); the ACK and STATUSTEXT go back the same way.

Callbacks arrive on MAVSDK's threads; :class:`GcsLink` hands each command, parsed into a
:class:`ReceivedCommand`, to ``on_command`` there (the service moves it onto its loop). Sending is a
blocking C call: call :meth:`GcsLink.send_ack` and :meth:`GcsLink.send_text` from a worker thread.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ReceivedCommand:
    """One COMMAND_LONG (or COMMAND_INT) for our component; NaN parameters are None."""

    kind: str  # "COMMAND_LONG" or "COMMAND_INT"
    command: int
    params: tuple[float | None, ...]  # param1 .. param7 (COMMAND_INT: x, y, z as 5 .. 7)
    confirmation: int
    source: tuple[int, int]  # (system, component) of the sender
    target: tuple[int, int]


def _param(value: object) -> float | None:
    """A float32 parameter as the number that was typed (0.9, not 0.8999999761581421); NaN: None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    v = float(value)
    return float(f"{v:.7g}") if math.isfinite(v) else None


def parse_command(kind: str, source: tuple[int, int], fields_json: str) -> ReceivedCommand | None:
    """A received command from MAVSDK's JSON fields (NaN arrives as null); None if it does not parse."""
    try:
        f = json.loads(fields_json)
    except (ValueError, TypeError):
        return None
    if not isinstance(f, dict) or not isinstance(f.get("command"), int):
        return None
    names = ("param1", "param2", "param3", "param4") + (
        ("x", "y", "z") if kind == "COMMAND_INT" else ("param5", "param6", "param7")
    )
    confirmation = f.get("confirmation", 0)
    ts, tc = f.get("target_system", 0), f.get("target_component", 0)
    return ReceivedCommand(
        kind=kind,
        command=int(f["command"]),
        params=tuple(_param(f.get(n)) for n in names),
        confirmation=confirmation if isinstance(confirmation, int) else 0,
        source=source,
        target=(ts if isinstance(ts, int) else 0, tc if isinstance(tc, int) else 0),
    )


class GcsLink:
    """Commands for ``component_id`` in, COMMAND_ACK and STATUSTEXT out (see the module docstring)."""

    def __init__(
        self,
        mavsdk: Any,
        component_id: int,
        commands: Iterable[int],
        on_command: Callable[[ReceivedCommand], None],
    ) -> None:
        from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage

        self._message = MavlinkMessage
        component = mavsdk.server_component_by_id(component_id)
        if component is None:
            raise RuntimeError(f"MAVSDK gave no server component {component_id}")
        self.component_id = component_id
        self._plugin: Any = MavlinkDirectServer(component)
        self._on_command = on_command
        self._handles = [self._plugin.subscribe_command(c, self._received) for c in commands]

    def _received(self, msg: Any, _user_data: Any = None) -> None:
        cmd = parse_command(msg.message_name, (int(msg.system_id), int(msg.component_id)), msg.fields_json)
        if cmd is not None:
            self._on_command(cmd)

    def _send(self, name: str, target: tuple[int, int], fields: Mapping[str, object]) -> None:
        self._plugin.send_message(
            self._message(
                message_name=name,
                system_id=0,
                component_id=self.component_id,
                target_system_id=target[0],
                target_component_id=target[1],
                fields_json=json.dumps(fields),
            )
        )

    def send_ack(self, cmd: ReceivedCommand, result: int, reason: int, progress: int = 0) -> None:
        """COMMAND_ACK to the sender: MAV_RESULT ``result``, our reason code in ``result_param2``."""
        fields = {
            "command": cmd.command,
            "result": result,
            "progress": progress,
            "result_param2": reason,
            "target_system": cmd.source[0],
            "target_component": cmd.source[1],
        }
        self._send("COMMAND_ACK", cmd.source, fields)

    def send_text(self, text: str, severity: int, text_id: int = 0, chunk_seq: int = 0) -> None:
        """One STATUSTEXT (≤ 50 bytes); ``text_id``/``chunk_seq`` join the chunks of a longer one."""
        self._send("STATUSTEXT", (0, 0), {"severity": severity, "text": text, "id": text_id, "chunk_seq": chunk_seq})

    def close(self) -> None:
        for h in self._handles:
            with contextlib.suppress(Exception):
                self._plugin.unsubscribe_command(h)
        self._handles = []
        with contextlib.suppress(Exception):
            self._plugin.destroy()
