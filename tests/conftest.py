"""Shared fixtures: the default demo session (computed once per test run) and the console."""

from __future__ import annotations

import pytest

from app.config import Scenario
from app.console.server import build_console
from app.pipeline import run_demo
from app.session import Session
from app.store import SessionStore


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def demo_session(scenario: Scenario) -> Session:
    """Baseline, 5 scripted demonstrations, the model and the six Table 1 runs (seed 0)."""
    return run_demo(scenario, seed=0, name="demo")


@pytest.fixture
def console(tmp_path):
    """The console on a real ViserServer (127.0.0.1, any free port) with the session "therapy"
    in a store of its own; its workers and server are stopped afterwards."""
    c = build_console(SessionStore(tmp_path / "sessions"), "therapy", port=0)
    yield c
    c.close()
    c.server.stop()
