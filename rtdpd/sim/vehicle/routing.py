"""PX4's MAVLink routing between its links, for the test vehicle.

PX4 (src/modules/mavlink/mavlink_main.cpp, ``Mavlink::forward_message``) passes a message received
on one link with forwarding on (MAV_x_FORWARD, ``-f``) to the other links with forwarding on,
unless it is addressed to the autopilot itself; a message *addressed* to a system and component
goes out only on a link where that component has been heard (``component_was_seen``: any component
of the system when the target component is 0). So a ground station's COMMAND_LONG for the companion
computer's component 191 reaches the companion link only once 191 has sent something there (its
heartbeat), and the companion's COMMAND_ACK reaches the ground station's link once the ground station
has spoken on it. Messages without a target (STATUSTEXT, HEARTBEAT) go to every other link.
"""

from __future__ import annotations


class Routes:
    """Which (system, component) has been heard on which link."""

    def __init__(self) -> None:
        self._heard: dict[str, set[tuple[int, int]]] = {}

    def heard(self, port: str, system: int, component: int) -> None:
        self._heard.setdefault(port, set()).add((system, component))

    def reaches(self, port: str, target_system: int, target_component: int) -> bool:
        """Whether a message with this target goes out on ``port`` (target system 0: every link)."""
        if target_system == 0:
            return True
        heard = self._heard.get(port, set())
        if target_component == 0:
            return any(s == target_system for s, _ in heard)
        return (target_system, target_component) in heard
