"""The console in Chromium (as tests/test_browser.py, whose fixtures it shares): plots in
seconds, *Suggest gains* confirmed by *Play assisted*, slider handles and number boxes.

uPlot draws its axes on a canvas: an init script records every text the page draws
(``fillText``), which is what a person reads under and beside the plots.
"""

from __future__ import annotations

import re

from browser import console_page, control, number_input, wait_until

from app.assist.presets import preset_words
from app.console.style import HANDLE_PX

RECORD_TEXT = """
window.__drawn = [];
const fill = CanvasRenderingContext2D.prototype.fillText;
CanvasRenderingContext2D.prototype.fillText = function (text, ...rest) {
  window.__drawn.push(String(text));
  return fill.call(this, text, ...rest);
};
"""
DATE = re.compile(r"(19|20)\d\d|\b[ap]m\b|\d+/\d+/\d+|:\d\d", re.IGNORECASE)


def _learn_in_page(page, console) -> None:
    page.get_by_role("button", name="Scripted demonstrations (5)").click()
    wait_until(lambda: console.state.session.model is not None, 60, "the model")
    wait_until(lambda: console.preview.last is not None, 20, "the first preview")


def test_plots_read_seconds_not_dates(chromium, console):
    with console_page(chromium, console) as page:
        page.add_init_script(RECORD_TEXT)
        page.reload()
        wait_until(lambda: len(console.server.get_clients()) >= 1, 30, "the page to reconnect")
        page.get_by_text("Assisted replay", exact=True).first.wait_for(timeout=20_000)
        page.wait_for_timeout(1500)
        empty = page.evaluate("window.__drawn.slice()")
        assert "time [s]" in empty and not [t for t in empty if DATE.search(t)], empty
        _learn_in_page(page, console)
        console.replay.speed.value = "×4"
        page.get_by_role("button", name="Play assisted").click()
        wait_until(lambda: len(console.state.session.runs) == 1, 60, "the run to be stored")
        page.evaluate("window.__drawn.length = 0")
        # the deviation plot (the folded Gains plots are hidden); viser redraws a plot's element
        # when its data arrives, so a scroll may meet a detached one: tried again
        plot = page.locator(".uplot:visible", has_text="How far the hand").first
        for attempt in range(5):
            try:
                plot.scroll_into_view_if_needed(timeout=5_000)
                break
            except Exception:
                if attempt == 4:
                    raise
                page.wait_for_timeout(500)
        box = plot.bounding_box()
        page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
        page.wait_for_timeout(1500)
        drawn = page.evaluate("window.__drawn.slice()")
        ticks = [t for t in drawn if re.fullmatch(r"-?\d+(\.\d+)?", t)]
        assert len(ticks) >= 4, drawn  # numbers on both axes
        assert not [t for t in drawn if DATE.search(t)], drawn
        for label in ("time [s]", "distance [mm]", "force [N]"):
            assert label in drawn, (label, drawn)
        legend = plot.locator(".u-legend").first.inner_text()
        assert "along [mm]" in legend and "across [mm]" in legend  # with the units
        assert not DATE.search(legend), legend  # the hovered time is a number of seconds


def test_suggest_gains_picks_a_setting_that_play_assisted_confirms(chromium, console):
    with console_page(chromium, console) as page:
        page.get_by_text("Gains", exact=True).first.wait_for(timeout=20_000)
        _learn_in_page(page, console)
        page.get_by_role("button", name="Suggest gains").click()
        wait_until(lambda: console.gains.suggest.last is not None, 30, "the suggestion")
        pick = console.gains.suggest.last.pick
        assert pick is not None and console.state.gains == pick.gains
        page.get_by_text("✔ pick").first.wait_for(timeout=10_000)  # the table in the page
        if pick.gains.preset:
            page.get_by_text(preset_words(pick.gains.preset)).first.wait_for(timeout=10_000)
        console.replay.speed.value = "×4"
        page.get_by_role("button", name="Play assisted").click()
        wait_until(lambda: len(console.state.session.runs) == 1, 60, "the run to be stored")
        run = console.state.session.runs[0]
        assert run.gains == pick.gains and run.metrics.success  # the token reached B


def test_slider_handles_are_bigger_and_a_number_box_keeps_its_number(chromium, console):
    with console_page(chromium, console) as page:
        page.get_by_text("Gains", exact=True).first.wait_for(timeout=20_000)
        slider = control(page, "Stiffness along the path")
        slider.scroll_into_view_if_needed()
        thumb = slider.locator(".mantine-Slider-thumb")
        size = thumb.bounding_box()
        assert size["width"] >= HANDLE_PX[0] - 0.5 and size["height"] >= HANDLE_PX[1] - 0.5, size
        box = number_input(page, "Stiffness along the path")
        before = box.input_value()
        k = console.state.gains.tangential.k
        box.click()
        box.press("Control+a")
        box.press_sequentially("abc")
        box.press("Tab")
        wait_until(lambda: box.input_value() == before, 5, "the box to show its number again")
        page.get_by_text("is not a number: kept").first.wait_for(timeout=5_000)
        assert console.state.gains.tangential.k == k
