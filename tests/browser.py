"""Helpers of the real-browser tests (Chromium driven by Playwright); the ``chromium`` fixture
that uses them is in conftest.py.

Chromium is looked for at ``$CHROMIUM_PATH`` or /usr/bin/chromium. Without it a browser test is
skipped with the reason shown, unless ``REQUIRE_BROWSER=1`` (set by .ci/run), which makes it fail.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from viser_client import wait_until as poll

CHROMIUM = os.environ.get("CHROMIUM_PATH") or "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def browser_or_skip():
    if not Path(CHROMIUM).exists():
        reason = f"no Chromium at {CHROMIUM} (set CHROMIUM_PATH, or apt-get install chromium)"
        if os.environ.get("REQUIRE_BROWSER") == "1":
            pytest.fail(f"REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:  # pragma: no cover - playwright is in the test extra
        if os.environ.get("REQUIRE_BROWSER") == "1":
            pytest.fail(f"REQUIRE_BROWSER=1 but playwright is missing: {e}")
        pytest.skip(f"playwright is missing: {e}")
    return sync_playwright


def wait_until(predicate, timeout=30.0, what="condition"):
    if not poll(predicate, timeout):
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def control(page, label: str):
    """The element a GUI label points at (<label for=...>): a slider's root, a select's input."""
    exact = re.compile(f"^{re.escape(label)}$")  # "Speed", not "Master speed limit [m/s]"
    target = page.locator("label", has_text=exact).first.get_attribute("for")
    return page.locator(f"[id='{target}']")


def number_input(page, label: str):
    """The number box beside a viser slider."""
    return control(page, label).locator("xpath=..").locator("input.mantine-NumberInput-input")


@contextlib.contextmanager
def console_page(chromium, console, **options) -> Iterator:
    """A Chromium page (1440x900) on the console, connected; closed afterwards (a
    demonstration left running is cancelled)."""
    context = chromium.new_context(viewport={"width": 1440, "height": 900}, **options)
    try:
        page = context.new_page()
        page.goto(console.url)
        wait_until(lambda: len(console.server.get_clients()) == 1, 30, "the page to connect")
        yield page
    finally:
        context.close()
        if console.loop.mode == "demonstration":
            console.demonstrate.cancel_trial()


# --- uPlot plots (tests/test_browser_plots.py) -------------------------------------------------
# viser registers each inline uPlot chart under window.__viserTestpoints.uplots (its own E2E
# testpoint); the chart is found by the start of its title
_CHART_JS = """(title) => {
  const all = Object.values((window.__viserTestpoints || {}).uplots || {});
  const entry = all.find(e => {
    const t = e.chart.root.querySelector('.u-title');
    return t && t.textContent.startsWith(title);
  });
  if (!entry) return null;
  const c = entry.chart, x = c.data[0];
  return {x: [c.scales.x.min, c.scales.x.max], y: [c.scales.y.min, c.scales.y.max],
          n: x.length, last: x.length ? x[x.length - 1] : null,
          title: c.root.querySelector('.u-title').textContent};
}"""


def plot_state(page, title: str) -> dict | None:
    """What the browser's uPlot chart titled ``title…`` holds: its x and y scale ranges (``x``,
    ``y``: [min, max]), the number of points ``n`` and the ``last`` time; None if not drawn."""
    return page.evaluate(_CHART_JS, title)


def plot_time_under_pointer(page, title: str, fraction: float) -> tuple[float, float]:
    """Hover the plot titled ``title…`` at ``fraction`` of its plot area's width (half its
    height) and read the time the legend shows [s]; also the fraction the pointer landed at.
    viser replaces a plot's element when its data change, so a stale element is looked up
    again."""
    for attempt in range(5):
        try:
            plot = page.locator(".uplot:visible", has_text=title).first
            # scrollIntoView, not Playwright's scroll that waits for the element to stand
            # still over two animation frames: a loaded software-rendered page may not get there
            plot.evaluate("el => el.scrollIntoView({block: 'center'})", timeout=15_000)
            page.wait_for_timeout(300)
            area = plot.locator(".u-over").first
            box = area.bounding_box(timeout=15_000)
            x = round(box["x"] + box["width"] * fraction)
            page.mouse.move(x, box["y"] + box["height"] / 2)
            page.wait_for_timeout(300)
            value = (
                plot.locator(".u-legend .u-series")
                .first.locator(".u-value")
                .inner_text(timeout=5_000)
            )
            return float(value), (x - box["x"]) / box["width"]
        except Exception:
            if attempt == 4:
                raise
            page.wait_for_timeout(500)
    raise AssertionError("unreachable")
