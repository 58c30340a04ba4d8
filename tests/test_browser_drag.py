"""Demonstrations dragged with the mouse in Chromium, as the therapist's guide says: press on the
blue square (found from what is drawn: its 3-D centre projected with the camera the page
reports, and the screenshot's colour there checked), move that point to B's centre as drawn,
straight, curved or slowly, in the default view, the top view and zoomed in; then let go, or
hold still until the trial ends. Also with the mouse moves throttled to one every 0.5 s (a slow
browser). Every stored trial that placed the token ends with the slave over B's drop zone.
"""

from __future__ import annotations

import io
import time

import numpy as np
from browser import console_page, wait_until
from test_browser import NO_NOTICES, pixel_of

from app.console import camera
from app.console.camera import View
from app.console.scene import HAND, HAND_HEIGHT, HANDLE_SQUARE
from app.sim.therapist import drop_zone_half

AIM_MM = 5.0  # the square's middle ends within this of where the pointer put it [mm]


def on_handle(color, tol=70) -> bool:
    """``color`` is the handle's: the square's blue, the pink hand ball at its middle, or a mix
    of the two at the ball's edge (each channel within ``tol``: the renderer's lighting and the
    square's see-through blend with the table under it). The table, box A (brown) and box B
    (green) are further from every such mix."""
    c = np.asarray(color, float)
    mixes = [
        u * np.asarray(HANDLE_SQUARE) + (1 - u) * np.asarray(HAND) for u in np.linspace(0, 1, 21)
    ]
    return min(np.abs(c - m).max() for m in mixes) <= tol


def press_point(page, console, client) -> tuple[float, float]:
    """Where the guide says to press: the middle of the blue square, as drawn. Its 3-D centre
    (the hand) projected with the page's camera; the screenshot there must show the square's
    blue (or the pink hand ball at its middle)."""
    from PIL import Image

    hand = np.asarray(console.scene.hand_control.position, float)
    x, y = pixel_of(page, client)(hand)
    clip = {"x": round(x) - 1, "y": round(y) - 1, "width": 3, "height": 3}
    image = Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("RGB")
    seen = image.getpixel((image.width // 2, image.height // 2))
    assert on_handle(seen), (seen, (x, y))
    return x, y


def b_centre_px(page, console, client) -> tuple[float, float]:
    """B's centre as drawn: the middle of its floor."""
    bx, by = console.state.scenario.field.box_b.center
    return pixel_of(page, client)((bx, by, 0.001))


def drag(page, start, goal, seconds: float, bend: float = 0.0, every: float = 0.0) -> None:
    """Mouse down at ``start``, move to ``goal`` over ``seconds`` (a quadratic curve bent by
    ``bend`` px sideways; one move each ``every`` s if given, else as fast as the page takes
    them), the button kept down."""
    (x0, y0), (x1, y1) = start, goal
    nx, ny = -(y1 - y0), x1 - x0
    n = np.hypot(nx, ny) or 1.0
    cx, cy = (x0 + x1) / 2 + bend * nx / n, (y0 + y1) / 2 + bend * ny / n
    page.mouse.move(x0, y0)
    page.wait_for_timeout(300)  # the square highlights under the pointer
    page.mouse.down()
    begin, u = time.monotonic(), 0.0
    while u < 1.0:
        u = min(1.0, (time.monotonic() - begin) / seconds)
        a, b, c = (1 - u) ** 2, 2 * u * (1 - u), u * u
        page.mouse.move(a * x0 + b * cx + c * x1, a * y0 + b * cy + c * y1)
        if every:
            page.wait_for_timeout(every * 1000)


def demonstrate(page, console, client, seconds, bend=0.0, every=0.0, let_go=True) -> dict:
    """One trial as a therapist does it: Start trial, press on the square, drag it to B, hold
    until the token drops, then let go (or keep holding still until the trial ends)."""
    began = time.monotonic()
    page.get_by_role("button", name="Start trial").click(timeout=20_000)
    wait_until(lambda: console.loop.mode == "demonstration", 10, "the trial to start")
    page.wait_for_timeout(500)  # the square is drawn
    n = len(console.state.session.trials)
    marks = [time.monotonic()]
    start = press_point(page, console, client)
    marks.append(time.monotonic())
    drag(page, start, b_centre_px(page, console, client), seconds, bend, every)
    marks.append(time.monotonic())
    world = console.loop.world
    end = time.monotonic() + 10.0
    while world.placed_at is None and time.monotonic() < end:
        page.wait_for_timeout(100)
    marks.append(time.monotonic())
    if let_go:
        page.mouse.up()
    end = time.monotonic() + 10.0
    while console.loop.running and time.monotonic() < end:
        page.wait_for_timeout(100)
    marks.append(time.monotonic())
    square = np.asarray(console.scene.hand_control.position[:2], float)
    if not let_go:
        page.mouse.up()
    if console.loop.mode == "demonstration":
        console.demonstrate.finish_trial()  # not ended by itself: stored as it is
    wait_until(lambda: not console.loop.running, 15, "the trial to be stored")
    trial = console.state.session.trials[-1]
    assert trial.id == n + 1
    b = np.asarray(console.state.scenario.field.box_b.center)
    slave = 1e3 * np.hypot(*(np.asarray(trial.slave_xy[-1]) - b))
    print(f"trial {trial.id}: placed {trial.metrics.success}, square "
          f"{1e3 * np.hypot(*(square - b)):.1f} mm from B, slave {slave:.1f} mm, "
          f"{trial.t[-1]:.1f} s long, {time.monotonic() - began:.1f} s of wall time "
          f"(start, press, drag, drop, end: {np.round(np.diff([began, *marks]), 1)})")  # fmt: skip
    return {
        "placed": trial.metrics.success,
        "square_mm": 1e3 * float(np.hypot(*(square - b))),
        "trial": trial,
    }


def _slave_end(trial) -> np.ndarray:
    return np.asarray(trial.slave_xy[-1], float)


def _check(results, console, what: str) -> None:
    field = console.state.scenario.field
    b, zone = np.asarray(field.box_b.center), drop_zone_half(field)
    placed = [r for r in results if r["placed"]]
    aims = [r["square_mm"] for r in results]
    ends = [1e3 * float(np.hypot(*(_slave_end(r["trial"]) - b))) for r in placed]
    print(f"{what}: placed {len(placed)}/{len(results)}; the square's middle ended "
          f"{np.median(aims):.1f} mm (max {np.max(aims):.1f}) from B's centre; the slave "
          f"{np.median(ends):.1f} mm (max {np.max(ends):.1f})")  # fmt: skip
    assert len(placed) >= 9
    assert max(aims) <= AIM_MM  # the point pressed is the point that went where it was put
    for r in placed:  # a stored success ends with the slave over B's drop zone
        assert np.all(np.abs(_slave_end(r["trial"]) - b) <= zone + 1e-9)


def _to_view(page, console, client, label: str, view: View) -> None:
    page.get_by_role("button", name=label).click()
    want = camera.view_of(console.state.scenario, view)
    wait_until(lambda: np.allclose(client.camera.position, want.position, atol=1e-3), 10, label)
    page.wait_for_timeout(500)


def test_ten_demonstrations_pressed_on_the_square_and_put_on_b_place_the_token(chromium, console):
    """The guide's words, done with the mouse: press on the blue square, move it to B's centre
    (straight, curved, slowly; the default view, zoomed in, the top view), let go."""
    results = []
    with console_page(chromium, console) as page:
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(1500)
        client = next(iter(console.server.get_clients().values()))
        for seconds, bend in ((2.5, 0.0), (2.5, 0.0), (3.0, 60.0), (3.0, -60.0), (6.0, 0.0)):
            results.append(demonstrate(page, console, client, seconds, bend))
        canvas = page.locator("canvas").first.bounding_box()
        page.mouse.move(canvas["x"] + canvas["width"] / 2, canvas["y"] + canvas["height"] / 2)
        page.mouse.wheel(0, -400)  # zoomed in
        page.wait_for_timeout(800)
        results.append(demonstrate(page, console, client, 2.5))
        _to_view(page, console, client, "Top view", View.TOP)
        for seconds, bend in ((2.5, 0.0), (2.5, 0.0), (3.0, 80.0), (4.0, -50.0)):
            results.append(demonstrate(page, console, client, seconds, bend))
    _check(results, console, "pressed on the square")


def test_throttled_mouse_moves_place_the_token_and_end_over_b(chromium, console):
    """One mouse move every 0.5 s (a slow browser's drag messages): the token is placed and the
    trial ends with the slave over B, whether the therapist lets go or holds still."""
    results = []
    with console_page(chromium, console) as page:
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(1500)
        client = next(iter(console.server.get_clients().values()))
        for i, (seconds, bend) in enumerate(((3.0, 0.0), (3.0, 60.0), (4.0, -40.0)) * 3):
            results.append(demonstrate(page, console, client, seconds, bend, every=0.5,
                                       let_go=i % 2 == 0))  # fmt: skip
        _to_view(page, console, client, "Top view", View.TOP)
        results.append(demonstrate(page, console, client, 3.0, every=0.5, let_go=False))
    _check(results, console, "throttled to a move every 0.5 s")
    assert HAND_HEIGHT < 0.005  # the square lies on the table: what is seen on B is on B


def test_a_tab_closed_mid_drag_lets_go_of_the_hand_within_a_second(chromium, console):
    """The therapist's tab is closed with the mouse button still down on the square: the hand
    lets go (no force on the slave) within a second, the trial goes on, and the other tab is
    told. Before that, the same page frozen for 2 s by a busy script (as software WebGL can)
    keeps hold: the browser answers the server's pings, not the page's script."""
    with console_page(chromium, console) as watcher:
        watcher.add_style_tag(content=NO_NOTICES)
        context = chromium.new_context(viewport={"width": 1440, "height": 900})
        page = context.new_page()
        page.goto(console.url)
        wait_until(lambda: len(console.server.get_clients()) == 2, 30, "the second tab")
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(1500)
        client = next(c for c in console.server.get_clients().values()
                      if c.client_id == max(console.server.get_clients()))  # fmt: skip
        page.get_by_role("button", name="Start trial").click(timeout=20_000)
        wait_until(lambda: console.loop.mode == "demonstration", 10, "the trial to start")
        page.wait_for_timeout(500)
        start = press_point(page, console, client)
        (x0, y0), (x1, y1) = start, b_centre_px(page, console, client)
        drag(page, start, ((x0 + x1) / 2, (y0 + y1) / 2), 1.5)  # halfway, the button down
        process = console.loop.process
        wait_until(lambda: console.loop.sim_time() > 0.5, 10, "the trial's clock")
        assert not process.latest.let_go
        page.evaluate("setTimeout(() => { const t = Date.now(); while (Date.now() - t < 2000); })")
        page.wait_for_timeout(2500)  # frozen for 2 s: still connected, still holding
        assert console.demonstrate.let_go_at is None and not process.latest.let_go
        closed = time.monotonic()
        page.close()  # the tab goes, the mouse button still down in it
        wait_until(lambda: console.demonstrate.let_go_at is not None, 5, "the hand to let go")
        took = console.demonstrate.let_go_at - closed
        wait_until(lambda: process.latest.let_go, 2, "the loop to let go")
        let_go_t = console.loop.sim_time()
        wait_until(lambda: console.loop.sim_time() > let_go_t + 0.3, 5, "the trial to go on")
        s = console.loop.world.samples(0)
        f = np.hypot(*s["f_therapist_xy"].T)
        assert f[s["t"] < let_go_t - 0.5].max() > 0.1  # the hand pulled the slave while held
        assert (f[s["t"] >= let_go_t + 0.021] == 0.0).all()  # then no force at all
        assert console.loop.mode == "demonstration"
        assert any(m.title == "The dragging tab is gone" for m in console.messages)
        print(f"closed tab: let go {took * 1e3:.0f} ms after page.close()")
        assert took <= 1.0
        context.close()


def _fastest_hand(trial) -> float:
    """The hand's fastest speed over one control step of a stored trial [m/s]."""
    xy, t = np.asarray(trial.handle_xy, float), np.asarray(trial.t, float)
    return float((np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)).max())


def test_a_drag_with_mouse_moves_0_3_s_apart_moves_the_hand_at_a_hand_s_pace(chromium, console):
    """One mouse move every 0.3 s (gaps longer than the hand's 0.1 s delay, as a slow browser
    leaves): the token is placed and the hand, which leapt tens of m/s over one step at each
    gap before, stays under its speed limit. (On a loaded machine the loop's process can take
    several moves in one step of its clock: the limit is then what holds the hand back.)"""
    limit = console.state.scenario.therapist.drag_speed_limit
    with console_page(chromium, console) as page:
        page.add_style_tag(content=NO_NOTICES)
        page.wait_for_timeout(1500)
        client = next(iter(console.server.get_clients().values()))
        results = [demonstrate(page, console, client, 3.0, bend, every=0.3) for bend in (0, 50)]
    fastest = [_fastest_hand(r["trial"]) for r in results]
    print(f"mouse moves 0.3 s apart: fastest hand {np.round(fastest, 3)} m/s (limit {limit})")
    assert any(r["placed"] for r in results)
    # 1e-3 m/s: the stored positions are float32 (~1e-8 m at 0.1 m), over 1 ms steps
    assert max(fastest) <= limit + 1e-3
