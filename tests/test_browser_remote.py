"""Remote sessions in Chromium: the login page throttles wrong passwords; an observer's clicks
change nothing but the emergency stop, which works; a therapist logged in through a slow, lossy
network path (100 ms round trip, 5 % of TCP segments lost: tests/lossy_proxy.py) drags
demonstrations with the mouse that place the token, the slave moving without a jump."""

from __future__ import annotations

import time

import numpy as np
from browser import number_input, wait_until
from lossy_proxy import LossyProxy
from test_browser import NO_NOTICES
from test_browser_drag import demonstrate
from test_remote import LOCKOUT_S, OBSERVER, THERAPIST, client_for, remote_console

from app.console.login import login_cookie
from app.sim.therapist import drop_zone_half

# [m/s]: faster than a hand carries a token (these drags: ~0.1 m/s on average; a child's reach
# is < 1 m/s, app/learn/dataset.py); the slave's start from rest peaks at ~0.7-0.8 m/s with or
# without the proxy. A slave that leapt to positions held back by a retransmission and then
# arriving together would move centimetres within a few milliseconds.
HAND_SPEED_MAX = 1.0


def new_page(chromium):
    """A page of its own (1440x900) that accepts the console's self-signed certificate."""
    context = chromium.new_context(viewport={"width": 1440, "height": 900},
                                   ignore_https_errors=True)  # fmt: skip
    return context, context.new_page()


def log_in(page, base: str, name: str, password: str) -> str:
    """Type a name and a password on the login page and press Log in: what the page says
    ("" once it has gone on to the console)."""
    from playwright.sync_api import Error as PageError

    page.goto(base + "login")
    page.fill("#name", name)
    page.fill("#password", password)
    page.click("#enter")
    end = time.monotonic() + 30
    while time.monotonic() < end:
        if not page.url.endswith("/login"):
            return ""
        try:
            said = page.locator("#said").text_content(timeout=1000) or ""
        except PageError:  # the page is going on to the console
            said = ""
        if said and not said.startswith("Checking"):
            return said
        page.wait_for_timeout(100)
    raise AssertionError("the login page said nothing in 30 s")


def test_five_wrong_passwords_on_the_login_page_are_throttled(chromium, tmp_path):
    with remote_console(tmp_path) as (console, _):
        context, page = new_page(chromium)
        try:
            for i in range(5):
                assert log_in(page, console.url, "anna", f"wrong-{i}") == (
                    "Wrong name or password."
                ), i
            began = time.monotonic()
            said = log_in(page, console.url, *THERAPIST)
            assert said.startswith("Too many wrong passwords"), said
            assert console.server.get_clients() == {}
            page.wait_for_timeout(1000 * max(0.0, LOCKOUT_S - (time.monotonic() - began)) + 300)
            log_in(page, console.url, *THERAPIST)
            wait_until(lambda: len(console.server.get_clients()) == 1, 30, "the console to open")
            assert page.url == console.url
        finally:
            context.close()


def test_an_observer_s_clicks_change_nothing_but_the_emergency_stop(chromium, tmp_path):
    with remote_console(tmp_path) as (console, _):
        context, page = new_page(chromium)
        try:
            log_in(page, console.url, *OBSERVER)
            wait_until(lambda: len(console.server.get_clients()) == 1, 30, "the page to connect")
            page.add_style_tag(content=NO_NOTICES)
            page.wait_for_timeout(1500)
            before, force = console.state.session, console.safety.force.value
            page.get_by_role("button", name="Start trial").click(timeout=20_000)
            page.get_by_text("Safety limits").click()
            box = number_input(page, "Hardest push of the robot on the hand")
            box.fill("7")
            box.press("Enter")
            page.get_by_role("button", name="Apply limits").click(timeout=20_000)
            page.wait_for_timeout(1500)
            assert console.loop.mode is None or not console.loop.running
            assert console.state.session is before and console.safety.force.value == force
            wait_until(lambda: float(box.input_value()) == force, 10, "the server's value back")
            page.get_by_role("button", name="EMERGENCY STOP").first.click(timeout=20_000)
            wait_until(console.state.latch.is_set, 10, "the stop")
            wait_until(lambda: console.state.session.events, 10, "the stop's event")
            (event,) = console.state.session.events
            assert (event.kind, event.by) == ("estop", OBSERVER[0])
        finally:
            context.close()


def _fastest(trial, signal: str) -> float:
    """The fastest speed of a trial's ``signal`` (``handle_xy``: the therapist's hand as the
    console follows the drag; ``slave_xy``) [m/s], from its 1 kHz samples."""
    xy, t = np.asarray(getattr(trial, signal), float), np.asarray(trial.t, float)
    v = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    return float(v.max())


def test_a_demonstration_dragged_through_a_slow_lossy_network_places_the_token(chromium, tmp_path):
    """The console listens on 127.0.0.2; the proxy on 127.0.0.1 at the same port, so the
    page's Host and Origin are what they would be without it; every byte goes through it."""
    with remote_console(tmp_path, host="127.0.0.2") as (console, _):
        port = console.server.get_port()
        with LossyProxy(("127.0.0.1", port), ("127.0.0.2", port), seed=1) as proxy:
            base = f"https://127.0.0.1:{port}/"
            context, page = new_page(chromium)
            try:
                log_in(page, base, *THERAPIST)
                wait_until(lambda: len(console.server.get_clients()) == 1, 60, "the page")
                page.add_style_tag(content=NO_NOTICES)
                page.wait_for_timeout(2000)
                client = next(iter(console.server.get_clients().values()))
                drags = ((3.0, 0.0), (3.0, 50.0), (4.0, -40.0))
                results = [demonstrate(page, console, client, s, bend) for s, bend in drags]
            finally:
                context.close()
        stats = proxy.stats
    lost = stats.lost / max(1, stats.segments)
    print(
          f"proxy: {stats.connections} connections, {stats.bytes / 1e6:.1f} MB in "
          f"{stats.segments} segments, {100 * lost:.1f} % lost, chunks held "
          f"{1e3 * np.median(stats.held):.0f} ms median, {1e3 * stats.longest_s:.0f} ms at "
          f"most; fastest hand {[round(_fastest(r['trial'], 'handle_xy'), 3) for r in results]}, "
          f"slave {[round(_fastest(r['trial'], 'slave_xy'), 3) for r in results]} m/s"
    )  # fmt: skip
    assert stats.bytes > 100_000 and 0.02 < lost < 0.10  # the page went through the lossy path
    assert min(stats.held) >= 0.05 - 1e-3 and stats.longest_s >= 0.3  # and was held by it
    field = console.state.scenario.field
    b, zone = np.asarray(field.box_b.center), drop_zone_half(field)
    placed = [r for r in results if r["placed"]]
    assert len(placed) >= 2
    for r in placed:
        assert np.all(np.abs(np.asarray(r["trial"].slave_xy[-1]) - b) <= zone + 1e-9)
    limit = console.state.scenario.therapist.drag_speed_limit
    for r in results:  # where the hand was fastest: [s] into the trial, and its step [mm]
        xy, t = np.asarray(r["trial"].handle_xy, float), np.asarray(r["trial"].t, float)
        step = np.hypot(*np.diff(xy, axis=0).T)
        i = int(np.argmax(step))
        print(
            f"trial {r['trial'].id}: fastest hand at {t[i]:.3f} s of {t[-1]:.1f} s, "
            f"{1e3 * step[i]:.2f} mm; steps over 1 m/s: {int((step / np.diff(t) > 1).sum())}"
        )
    for r in results:  # late positions make neither the slave nor the hand leap
        assert _fastest(r["trial"], "slave_xy") < HAND_SPEED_MAX
        # (the hand leapt 36-92 m/s over one step before it played late positions back at the
        # drag's pace; 1e-3 m/s: float32 positions over 1 ms steps)
        assert _fastest(r["trial"], "handle_xy") <= limit + 1e-3


def test_log_out_ends_the_login_and_brings_the_page_to_the_login_page(chromium, tmp_path):
    """The therapist presses *Log out* at the bottom of the panel: the page is the login page,
    reloading it stays there, the console has no client left, and the login's old cookie no
    longer opens a websocket."""
    from websockets.exceptions import InvalidStatus

    with remote_console(tmp_path) as (console, trust):
        context, page = new_page(chromium)
        try:
            log_in(page, console.url, *THERAPIST)
            wait_until(lambda: len(console.server.get_clients()) == 1, 30, "the console to open")
            page.add_style_tag(content=NO_NOTICES)
            name = login_cookie(console.server.get_port())
            (kept,) = [c for c in context.cookies() if c["name"] == name]
            link = page.get_by_role("link", name="Log out")
            assert "anna" in link.locator("xpath=..").inner_text(timeout=20_000)
            link.click(timeout=20_000)
            page.wait_for_url("**/login", timeout=20_000)
            wait_until(lambda: console.server.get_clients() == {}, 10, "the tab to be closed")
            assert [c for c in context.cookies() if c["name"] == name] == []
            page.reload()
            assert page.url.endswith("/login")
            assert page.get_by_role("heading", name="Log in to the console").is_visible()
            try:  # the old cookie, as a copy of it would be sent
                client_for(console, trust, f"{name}={kept['value']}")
            except InvalidStatus as refused:
                assert refused.response.status_code == 403
            else:
                raise AssertionError("the logged-out cookie opened a websocket")
            assert console.server.get_clients() == {}
        finally:
            context.close()
