"""Shared fixtures: the default configuration and its planner."""

from __future__ import annotations

import pytest

from rtdpd.config import Config
from rtdpd.planner import Environment, Planner, environment_from_config


@pytest.fixture(scope="session")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def planner(cfg: Config) -> Planner:
    return Planner.from_config(cfg)


@pytest.fixture(scope="session")
def env(cfg: Config) -> Environment:
    return environment_from_config(cfg)
