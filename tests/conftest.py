"""Shared fixtures: the default configuration and its planner."""

from __future__ import annotations

import pytest

from rtdpd.config import Config
from rtdpd.paper import paper_config
from rtdpd.planner import Environment, Planner, environment_from_config


@pytest.fixture(scope="session")
def cfg() -> Config:
    return paper_config()  # the paper's set-up (Section 3.7: the weightless cube with its drag)


@pytest.fixture(scope="session")
def planner(cfg: Config) -> Planner:
    return Planner.from_config(cfg)


@pytest.fixture(scope="session")
def env(cfg: Config) -> Environment:
    return environment_from_config(cfg)
