"""The console in a real browser: Debian Chromium driven by Playwright.

It loads the page, waits for the connection, checks the folders and sliders, moves a gain slider
and sees the preview change on the server, runs scripted demonstrations -> learn -> play,
exports the session and validates the download, and saves a screenshot.

Chromium is looked for at ``$CHROMIUM_PATH`` or /usr/bin/chromium. Without it the test is skipped
with the reason shown, unless ``REQUIRE_BROWSER=1`` (set by .ci/run), which makes it fail.
Set ``UPDATE_SCREENSHOT=1`` to refresh the README's screenshot (static/console.png).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from viser_client import wait_until as poll

from app.store import read_session

CHROMIUM = os.environ.get("CHROMIUM_PATH") or "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
README_SHOT = Path(__file__).resolve().parents[1] / "static" / "console.png"


def _browser_or_skip():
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
def console_page(console, **options) -> Iterator:
    """A Chromium page on the console, connected; closed afterwards (a demonstration left
    running is cancelled)."""
    sync_playwright = _browser_or_skip()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 950}, **options)
            page.goto(f"http://127.0.0.1:{console.server.get_port()}")
            wait_until(lambda: len(console.server.get_clients()) == 1, 30, "the page to connect")
            yield page
        finally:
            browser.close()
            if console.loop.mode == "demonstration":
                console.demonstrate.cancel_trial()


def test_console_in_chromium(console, tmp_path):
    with console_page(console, accept_downloads=True) as page:
        for folder in ("Session", "Demonstrate", "Learn", "Gains", "Assisted replay"):
            page.get_by_text(folder, exact=True).first.wait_for(timeout=20_000)
        for where in ("along the path", "across the path"):
            for slider in ("Heaviness", "Damping", "Stiffness"):
                assert number_input(page, f"{slider} {where}").count() == 1, slider

        # scripted demonstrations -> learnt automatically
        page.get_by_role("button", name="Scripted demonstrations (5)").click()
        wait_until(lambda: console.state.session.model is not None, 30, "the model")
        assert len(console.state.session.trials) == 5
        wait_until(lambda: console.preview.last is not None, 20, "the first preview")

        # a gain slider moved in the page changes the gains and the preview on the server
        box = number_input(page, "Stiffness along the path")
        box.fill("1200")
        box.press("Enter")
        wait_until(lambda: console.state.gains.tangential.k == 1200.0, 20, "kT = 1200")
        wait_until(lambda: console.preview.last.gains.tangential.k == 1200.0, 20, "the new preview")

        # play the assisted run (speed picked in the page) and store it
        control(page, "Speed").click()
        page.get_by_role("option", name="×0.5").click()
        wait_until(lambda: console.replay.speed.value == "×0.5", 10, "speed x0.5")
        control(page, "Speed").click()
        page.get_by_role("option", name="×1", exact=True).click()
        wait_until(lambda: console.replay.speed.value == "×1", 10, "speed x1")
        # the screenshot shows the scene, not the notices (e.g. "Software WebGL rendering")
        page.add_style_tag(content=".mantine-Notifications-root { display: none; }")
        page.get_by_role("button", name="Play assisted").click()
        wait_until(lambda: console.loop.mode == "assisted", 10, "the replay to start")
        wait_until(lambda: console.loop.sim_time() > 2.5, 10, "the run to be under way")
        # while the scene moves, software WebGL leaves the page little time for input:
        # a dispatched click skips Playwright's wait for a still page
        page.get_by_role("button", name="Pause").dispatch_event("click")
        wait_until(lambda: console.loop.paused, 10, "the pause")
        paused_at = console.loop.sim_time()
        page.wait_for_timeout(1500)  # software WebGL draws a few frames a second
        shot = tmp_path / "console.png"
        page.screenshot(path=str(shot))
        assert console.loop.sim_time() == paused_at and paused_at < 6.0
        page.get_by_role("button", name="Resume").dispatch_event("click")
        wait_until(lambda: len(console.state.session.runs) == 1, 30, "the run to be stored")
        assert console.state.session.runs[0].gains.tangential.k == 1200.0

        # export: the downloaded file is a valid session with all of it
        with page.expect_download(timeout=20_000) as info:
            page.get_by_role("button", name="Export session (JSON)").click()
        path = tmp_path / "export.json"
        info.value.save_as(path)
        exported = read_session(path)
        assert len(exported.trials) == 5 and len(exported.runs) == 1
        assert shot.stat().st_size > 20_000
        if os.environ.get("UPDATE_SCREENSHOT") == "1":
            shutil.copy(shot, README_SHOT)


def _rotation(wxyz) -> np.ndarray:
    w, x, y, z = wxyz
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def pixel_of(page, client):
    """World point -> page pixel, with the camera the client reports (OpenCV convention)."""
    cam = client.camera
    rotation, origin = _rotation(cam.wxyz), np.asarray(cam.position, float)
    width, height = cam.image_width, cam.image_height
    focal = (height / 2) / np.tan(cam.fov / 2)
    box = page.locator("canvas").first.bounding_box()

    def project(point):
        p = rotation.T @ (np.asarray(point, float) - origin)
        u, v = focal * p[0] / p[2] + width / 2, focal * p[1] / p[2] + height / 2
        return box["x"] + u * box["width"] / width, box["y"] + v * box["height"] / height

    return project


def test_a_demonstration_dragged_with_the_mouse(console):
    """The therapist's handle follows a mouse drag of its X arrow all the way to box B."""
    with console_page(console) as page:
        client = next(iter(console.server.get_clients().values()))
        page.get_by_role("button", name="Start trial").click()
        wait_until(lambda: console.loop.mode == "demonstration", 10, "the trial to start")
        page.wait_for_timeout(1500)  # software WebGL draws the handle
        project = pixel_of(page, client)
        hand = np.array(console.scene.hand_control.position, float)
        bx = console.state.scenario.field.box_b.center[0]
        arrow = np.array([0.05, 0.0, 0.0])  # on the X arrow (the gizmo's scale is 8 cm)
        x0, y0 = project(hand + arrow)
        x1, y1 = project(np.array([bx, hand[1], hand[2]]) + arrow)
        page.mouse.move(x0, y0)
        page.wait_for_timeout(600)  # the arrow highlights under the pointer
        page.mouse.down()
        start, s = time.monotonic(), 0.0
        while s < 1.0:  # paced by the clock: each move may take a few hundred ms here
            s = min(1.0, (time.monotonic() - start) / 3.0)
            page.mouse.move(x0 + s * (x1 - x0), y0 + s * (y1 - y0))
        page.wait_for_timeout(300)
        page.mouse.up()
        wait_until(lambda: console.scene.hand_control.position[0] > bx - 0.01, 10, "B")
        hand = console.demonstrate.hand
        assert hand.hand(1e9, 0, 0, 1e-3)[0] > bx - 0.01  # the simulated hand got there
        wait_until(lambda: console.loop.world.slave.x > 0.0, 10, "the slave to follow")


def test_the_emergency_stop_in_the_page_halts_a_trial(console):
    """The red button beside Start trial halts both robots mid-trial, latched until released."""
    with console_page(console) as page:
        page.get_by_role("button", name="Start trial").click()
        wait_until(lambda: console.loop.mode == "demonstration", 10, "the trial to start")
        wait_until(lambda: console.loop.sim_time() > 1.0, 10, "1 s of the trial")
        stops = page.get_by_role("button", name="EMERGENCY STOP", exact=True)
        assert stops.count() == 3  # top of the panel, Demonstrate, Assisted replay
        stops.nth(1).click(timeout=20_000)  # a real click, on the one beside Start trial
        wait_until(lambda: console.loop.stopped, 10, "the emergency stop")
        wait_until(lambda: not console.loop.running, 10, "the halted trial to end")
        world = console.loop.world
        assert world.halted and world.master.vx == world.slave.vx == 0.0
        assert console.state.session.trials == []
        (stop,) = [e for e in console.state.session.events if e.kind == "estop"]
        assert stop.during == "demonstration" and stop.sim_time >= 1.0
        releases = page.get_by_role("button", name="Release emergency stop")
        assert releases.count() == 3  # under each stop button
        release = releases.nth(1)  # the one under the stop that was pressed
        release.wait_for(timeout=10_000)
        assert page.get_by_role("button", name="Start trial").is_disabled()
        release.click()
        wait_until(lambda: not console.loop.stopped, 10, "the release")
        kinds = [e.kind for e in console.state.session.events]
        assert kinds == ["estop", "estop_released"]
