"""The configuration a command runs with: --config with --airframe laid over it, and the one check
``plan``, ``simulate``, ``serve`` and ``calibrate`` share, so they accept and refuse the same files."""

from __future__ import annotations

import argparse

from rtdpd.config import Config, config_source, load_config
from rtdpd.errors import ConfigError, PlanInfeasible


def load(args: argparse.Namespace) -> Config:
    """--config (default: the embedded one) with --airframe laid over it."""
    return load_config(args.config, airframe=args.airframe)


def source(args: argparse.Namespace) -> str | None:
    """Where that configuration came from, for the errors that name a file."""
    return config_source(args.config, args.airframe)


def validated(cfg: Config, source: str | None) -> Config:
    """The shared check of ``plan``, ``simulate`` and ``serve`` (rtdpd.planner.validate_config),
    so the three accept and refuse the same files; its errors name the file they came from."""
    from rtdpd.planner import validate_config

    try:
        return validate_config(cfg)
    except ConfigError as exc:
        if source is not None and exc.source is None:
            raise ConfigError(exc.path, exc.problem, source) from exc
        raise
    except PlanInfeasible as exc:  # an airframe that cannot start any journey: exit 1, as plan always did
        if source is not None:
            raise PlanInfeasible(f"{source}: {exc}") from exc
        raise
