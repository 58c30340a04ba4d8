"""Shared fixtures: the default demo session is computed once per test run."""

from __future__ import annotations

import pytest

from app.config import Scenario
from app.pipeline import run_demo
from app.session import Session


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def demo_session(scenario: Scenario) -> Session:
    """Baseline, 5 scripted demonstrations, the model and the six Table 1 runs (seed 0)."""
    return run_demo(scenario, seed=0, name="demo")
