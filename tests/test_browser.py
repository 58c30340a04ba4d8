"""The console in a real browser: Debian Chromium driven by Playwright.

It loads the page, waits for the connection, checks the folders and sliders, moves a gain slider
and sees the preview change on the server, runs scripted demonstrations -> learn -> play,
exports the session and validates the download, and saves a screenshot.

Chromium is looked for at ``$CHROMIUM_PATH`` or /usr/bin/chromium. Without it the test is skipped
with the reason shown, unless ``REQUIRE_BROWSER=1`` (set by .ci/run), which makes it fail.
Set ``UPDATE_SCREENSHOT=1`` to refresh the README's screenshot (static/console.png).
"""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import numpy as np
from browser import console_page, control, number_input, wait_until

from app.console import camera
from app.console.camera import View
from app.console.scene import master_area
from app.store import read_session

README_SHOT = Path(__file__).resolve().parents[1] / "static" / "console.png"


def test_console_in_chromium(chromium, console, tmp_path):
    with console_page(chromium, console, accept_downloads=True) as page:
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


def test_the_emergency_stop_in_the_page_halts_a_trial(chromium, console):
    """The red button beside Start trial halts both robots mid-trial, latched until released."""
    with console_page(chromium, console) as page:
        page.get_by_role("button", name="Start trial").click()
        wait_until(lambda: console.loop.mode == "demonstration", 10, "the trial to start")
        console.demonstrate.drag_to(-0.098, -0.07)  # the trial's clock starts when it moves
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


# --- the view and the demonstration by mouse -------------------------------------------------
NO_NOTICES = ".mantine-Notifications-root { display: none; }"  # a notice may cover the scene


def inside(quad, point) -> bool:
    """``point`` (x, y) inside the convex quadrilateral of corners ``quad`` (any order)."""
    q = np.asarray(quad, float)
    centre = q.mean(axis=0)
    q = q[np.argsort(np.arctan2(q[:, 1] - centre[1], q[:, 0] - centre[0]))]
    edges, to_point = np.roll(q, -1, axis=0) - q, np.asarray(point, float) - q
    cross = edges[:, 0] * to_point[:, 1] - edges[:, 1] * to_point[:, 0]
    return bool((cross > 0).all() or (cross < 0).all())


def corners(x0, x1, y0, y1, z=0.0) -> np.ndarray:
    return np.array([(x, y, z) for x in (x0, x1) for y in (y0, y1)])


def table_width_px(project, scenario) -> float:
    """The play table's width on the page: its corners projected, the spread of their x."""
    w, d = scenario.field.table_size
    u = [project(c)[0] for c in corners(-w / 2, w / 2, -d / 2, d / 2)]
    return max(u) - min(u)


def test_first_load_draws_the_master_in_its_area_and_the_slave_over_the_table(chromium, console):
    from PIL import Image

    scenario = console.state.scenario
    with console_page(chromium, console) as page:
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(2000)  # software WebGL draws the first frames
        client = next(iter(console.server.get_clients().values()))
        project = pixel_of(page, client)
        nodes = console.server.scene._handle_from_node_name
        at = np.asarray(nodes["/master/knob"].position, float)
        knob = project(at)
        foot = project((at[0], at[1], 0.0))  # under the knob, on the plate (the knob is raised)
        area = [project(c) for c in corners(*master_area(scenario))]
        assert inside(area, foot), (foot, area)
        w, d = scenario.field.table_size
        table = [project(c) for c in corners(-w / 2, w / 2, -d / 2, d / 2)]
        assert inside(table, project(nodes["/slave/coil"].position))
        # what the page shows there is the master's orange knob (not an empty plate)
        shot = page.screenshot()
        image = Image.open(io.BytesIO(shot)).convert("RGB")
        scale = image.width / page.viewport_size["width"]
        r, g, b = image.getpixel((round(knob[0] * scale), round(knob[1] * scale)))
        assert r > 180 and r - b > 100, (r, g, b)


def test_the_default_view_frames_the_play_table(chromium, console, tmp_path):
    """At 1440x900 the play table is drawn large beside both robots; the picture is the
    README's (UPDATE_SCREENSHOT=1 writes static/console.png)."""
    console.demonstrate.scripted_demonstrations()  # demonstrated paths, the mean and its tube
    assert console.preview.wait_idle(20)
    with console_page(chromium, console) as page:
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(2500)
        client = next(iter(console.server.get_clients().values()))
        project = pixel_of(page, client)
        width = table_width_px(project, console.state.scenario)
        canvas = page.locator("canvas").first.bounding_box()
        print(f"table width in the default view: {width:.0f} px of a {canvas['width']:.0f} px view")
        # 357 px (34 %) before the table was framed at 56 % of the width; now ~589 px
        assert width > 0.5 * canvas["width"]
        for point in corners(*master_area(console.state.scenario)):  # the master's area in view
            x, y = project(point)
            assert 0 <= x <= canvas["width"] and 0 <= y <= canvas["height"]
        shot = tmp_path / "console.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 20_000
        if os.environ.get("UPDATE_SCREENSHOT") == "1":
            shutil.copy(shot, README_SHOT)
        # the view buttons move this tab's camera: the table from above, and back
        scenario = console.state.scenario
        for label, view in (("Top view", View.TOP), ("Reset view", View.TASK)):
            page.get_by_role("button", name=label).click()
            want = camera.view_of(scenario, view)
            wait_until(
                lambda w=want: np.allclose(client.camera.position, w.position, atol=1e-3)
                and np.allclose(client.camera.look_at, w.look_at, atol=1e-3),
                30, f"the {label}",  # the camera's glide and its report back, on a loaded VM
            )  # fmt: skip
