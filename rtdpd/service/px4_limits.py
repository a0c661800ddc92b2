"""PX4's flight limits read when the daemon connects, and what they bound (see
:mod:`rtdpd.mission.limits` for what PX4 does with them in OFFBOARD and what the daemon does).

Each parameter is read once within ``link.call_timeout_s`` (:meth:`MavsdkLink.read_floats`);
one that does not answer, or answers outside PX4's own range, is taken from the config's
``px4:`` section and named in a warning (``link.px4_limits``). The result is a configuration
with the flight figures lowered to the limits, from which the daemon builds its planner,
missions, battery prediction and return leg.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from rtdpd.config import Config
from rtdpd.mission.limits import PARAMS, Binding, Px4Limits, bound_config


class _ParamReader(Protocol):
    def read_floats(self, names: tuple[str, ...], /) -> Awaitable[dict[str, float]]: ...


@dataclass(frozen=True)
class LimitsReading:
    limits: Px4Limits
    bindings: list[Binding]
    config: Config  # the configuration bound to the limits
    missing: list[str] = field(default_factory=list)  # read from the config instead, and why

    def to_json(self) -> dict[str, Any]:
        """For ``rtdpd status --json``: every value with its source, and what binds."""
        return {
            **self.limits.to_json(),
            "bound": [b.to_json() for b in self.bindings],
            "missing": list(self.missing),
        }


async def read_px4_limits(link: _ParamReader, cfg: Config, log: Callable[..., None]) -> LimitsReading:
    """Read the limits (bounded, see module doc), log them and bind ``cfg`` to them."""
    got = await link.read_floats(PARAMS)
    limits, missing = Px4Limits.from_autopilot(got, cfg.px4)
    bound, bindings = bound_config(cfg, limits)
    if missing:
        log(
            "link.px4_limits",
            level="warning",
            missing=missing,
            using="px4 section of the config",
            message="PX4 did not give " + ", ".join(missing) + ": planning with the config's values instead",
        )
    lowered = "; ".join(f"{b.text} ({b.key} {b.configured:g})" for b in bindings)
    log(
        "link.px4_limits",
        level="warning" if bindings else "info",  # the mission will fly slower or gentler than configured
        **{n: limits[n] for n in PARAMS},
        bound=[b.text for b in bindings] or "nothing: the configuration is within PX4's limits",
        **({"message": f"PX4's limits lower the plan: {lowered}"} if bindings else {}),
    )
    return LimitsReading(limits, bindings, bound, missing)


def limits_line(status: Mapping[str, Any]) -> str | None:
    """``rtdpd status``'s line on PX4's limits, when one binds the plan or was not read."""
    info = status.get("px4_limits")
    if not isinstance(info, Mapping):
        return None
    bound = [str(b["text"]) for b in info.get("bound", []) if isinstance(b, Mapping) and b.get("text")]
    missing = [m for m in info.get("missing", []) if isinstance(m, str)]
    parts = list(bound)
    if missing:
        parts.append("not read from PX4, the config's used: " + ", ".join(missing))
    return "limits: " + "; ".join(parts) if parts else None
