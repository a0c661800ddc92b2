"""The exceptions rtdpd raises: one base class, each message a pilot can act on."""

from __future__ import annotations


class RtdpdError(Exception):
    """Base of every error rtdpd raises on purpose."""


class ConfigError(RtdpdError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    ``path`` is the dotted key path (``planner.horizon_stages``) so the message can
    point at the line to fix.
    """

    def __init__(self, path: str, problem: str, source: str | None = None) -> None:
        self.path = path
        self.problem = problem
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{path}: {problem}")


class PhysicsError(RtdpdError, ValueError):
    """A physics routine got input outside its domain or did not converge."""


class PlanInfeasible(RtdpdError):
    """No velocity profile satisfies the airframe's limits for the requested sweep."""
