"""The robots picked in Chromium with the mouse (issue 21, item 5): the Safety panel's folded
*Choose the robots*, the emulator's address typed in, *Connect*; the state line says active, and a
baseline runs over the link (its round trip then shown). The picker's rules without a browser are
in tests/test_console_device.py."""

from __future__ import annotations

from browser import console_page, control, wait_until

from app.config import Scenario
from app.console.device_panel import AT_ADDRESS
from app.console.server import build_console
from app.session import Session
from app.store import SessionStore

SHORT = Scenario().model_copy(
    update={"trial": Scenario().trial.model_copy(update={"time_limit": 1.5})}
)


def click(page, locator) -> None:
    """A real mouse click in the middle of ``locator`` (scrolled into view first)."""
    locator.scroll_into_view_if_needed(timeout=15_000)
    box = locator.bounding_box(timeout=15_000)
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def text_input(page, label: str):
    """The text box of a viser text field (its label's ``for`` names no element)."""
    return page.locator(
        f"xpath=//label[normalize-space()='{label}']/ancestor::div"
        "[.//input[contains(@class, 'mantine-TextInput-input')]][1]"
        "//input[contains(@class, 'mantine-TextInput-input')]"
    ).first


def test_the_emulator_picked_with_the_mouse_is_active_and_runs(chromium, tmp_path, emulators):
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    _, port = emulators.start()
    console = build_console(store, "therapy", port=0)
    try:
        with console_page(chromium, console) as page:
            line = page.locator("p", has_text="Robots:").first  # the state line
            line.wait_for(timeout=20_000)
            assert "the simulated robots" in line.inner_text()
            click(page, page.get_by_text("Choose the robots", exact=True).first)
            click(page, control(page, "Robots"))
            click(page, page.get_by_role("option", name=AT_ADDRESS))
            wait_until(lambda: console.safety.robots.choice.value == AT_ADDRESS, 10, "the pick")
            address = text_input(page, "Address (HOST:PORT)")
            address.wait_for(state="visible", timeout=10_000)
            click(page, address)
            page.keyboard.press("Control+A")
            page.keyboard.type(f"127.0.0.1:{port}")
            page.keyboard.press("Tab")
            wait_until(lambda: console.safety.robots.address.value == f"127.0.0.1:{port}", 10,
                       "the address on the server")  # fmt: skip
            click(page, page.get_by_role("button", name="Connect"))
            wait_until(lambda: console.device == f"emulator:127.0.0.1:{port}", 20, "the connect")
            wait_until(
                lambda: f"the emulator at 127.0.0.1:{port}" in line.inner_text()
                and "active" in line.inner_text(), 20, "the page to say active",
            )  # fmt: skip
            click(page, page.get_by_role("button", name="Play unassisted baseline"))
            try:
                wait_until(lambda: console.state.session.baseline is not None, 60, "the baseline")
            except AssertionError as e:  # what the console said (a device fault on a loaded VM?)
                raise AssertionError(f"{e}; the console said: {list(console.messages)[-3:]}") from e
            wait_until(lambda: "ms round trip" in line.inner_text(), 20, "the link's round trip")
            events = [e.kind for e in console.state.session.events]
            assert "device_changed" in events and "device_fault" not in events
    finally:
        console.close()
        console.server.stop()
