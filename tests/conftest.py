"""Shared fixtures (the default demo session, computed once per test run, and the console) and
the ``slow`` marker."""

from __future__ import annotations

import pytest
from emulators import Emulators
from hypothesis import is_hypothesis_test

from app.config import Scenario
from app.console.server import build_console
from app.pipeline import run_demo
from app.session import Session
from app.store import SessionStore

# Modules whose every test is slow (`make test-fast` runs `pytest -m "not slow"` without them); and
# every hypothesis property test, wherever it is, is slow too. docs/testing.md lists them.
SLOW_MODULES = {
    "test_crash.py": "kills and restarts real console processes",
    "test_browser.py": "drives Chromium",
    "test_browser_long.py": "drives Chromium on a 300-recording session",
    "test_browser_words.py": "drives Chromium",
    "test_browser_plots.py": "drives Chromium through runs in real time",
    "test_browser_drag.py": "drags demonstrations with the mouse in Chromium",
    "test_browser_device.py": "picks the emulator with the mouse in Chromium and runs over it",
    "test_access.py": "pages of another origin in Chromium",
    "test_remote.py": "remote consoles over TLS, Argon2 hashes of 64 MiB each",
    "test_browser_remote.py": "logins and a demonstration through a lossy proxy in Chromium",
    "test_fuzz_sessions.py": "fuzzes the session reader with hypothesis",
    "test_properties.py": "hypothesis property tests",
    "test_console.py": "replays and drags in real time on a live console",
    "test_console_laws.py": "assisted runs and series in real time on a live console",
    "test_console_safety.py": "E-stops during real-time runs and scripted batches",
    "test_tab_gone.py": "tabs that vanish mid-drag on a live console",
    "test_report.py": "renders the paper's figures of whole sessions",
    "test_console_close.py": "closes a console in the middle of an export and a fit",
    "test_report_record.py": "renders whole sessions' reports and records a series",
    "test_console_record.py": "a live console and the progress page of a whole session",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of SLOW_MODULES and every hypothesis test ``slow``."""
    for item in items:
        if item.path.name in SLOW_MODULES or is_hypothesis_test(getattr(item, "obj", None)):
            item.add_marker(pytest.mark.slow)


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
    c = build_console(SessionStore(tmp_path / "sessions", release=True), "therapy", port=0)
    yield c
    c.close()
    c.server.stop()


@pytest.fixture(scope="module")
def chromium():
    """One Chromium for the module's tests (each test opens its own page on its own console)."""
    from browser import ARGS, CHROMIUM, browser_or_skip

    sync_playwright = browser_or_skip()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def emulators():
    """Emulator processes (``python -m app emulator``) started by a test, killed at its end."""
    e = Emulators()
    yield e
    e.stop()
