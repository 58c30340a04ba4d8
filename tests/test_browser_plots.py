"""The console's plots in Chromium (the fixtures of tests/test_browser.py): each visible plot spans
its recording, 0 s to its end, on a fresh console's first assisted run, after a second run, after
the baseline (12 s) is picked in *Plot run* and after another trial is picked; its y range holds
the recording's values; and the plots grow while a run plays.

How it reads them: the time under the pointer is read in the plot's legend, hovered at 98 % of
the plot area's width; uPlot shows the time of the sample nearest the pointer, so it must be 98 %
of the recording's duration within one plotted sample (10 ms), the 10 ms rounding of the values
sent and one pixel of the plot area. A plot stuck at the empty plot's 0-1 s (seen on viser 1.1.1
before the ranges were sent) reads about 0.98 s there. The y range is read from the chart
itself (viser's testpoint ``window.__viserTestpoints.uplots``: uPlot's ``scales.y``) and
compared with the minimum and maximum of the recording's signals computed here from the session.
"""

from __future__ import annotations

import numpy as np
import pytest
from browser import console_page, control, plot_state, plot_time_under_pointer, wait_until

from app.console.panels.replay import BASELINE_LABEL, run_label

DEV = "How far the hand is from the moving target"
FORCE = "The child's force"
THERAPIST = "The therapist's force in the trial"
POINTER = 0.98  # of the plot area's width
STEP_S = 0.01  # one plotted sample (100 Hz)
ROUNDING_S = 0.005  # the times are sent rounded to 10 ms


DECIMALS = {DEV: 1, FORCE: 2, THERAPIST: 2}  # as the legend shows them (0.1 mm, 0.01 N)


def _shown(n: int) -> list[int]:
    """The samples a plot of a 1 kHz recording draws (100 Hz, and the last one)."""
    return sorted(set(range(0, n, 10)) | {n - 1})


def _signals(console) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The plotted recordings: (time [s], values in the plot's unit) by plot title."""
    session, replay = console.state.session, console.replay
    by_label = {run_label(r): r for r in [session.baseline, *session.runs] if r is not None}
    rec = by_label[replay.pick.value]
    trial = {f"Trial {t.id}": t for t in session.trials}[replay.trial_pick.value]
    return {
        DEV: (rec.t, rec.dev_tn * 1e3),
        FORCE: (rec.t, rec.f_child_tn),
        THERAPIST: (trial.t, trial.f_therapist_tn),
    }


def _check_spans(page, console, titles=(DEV, FORCE, THERAPIST)) -> list[str]:
    """Each plot's time at the pointer near its right end and its y range against the data."""
    seen = []
    for title in titles:
        t, values = _signals(console)[title]
        duration = float(t[-1])
        wait_until(
            lambda title=title, d=duration: (
                (plot_state(page, title) or {}).get("last") == pytest.approx(d, abs=ROUNDING_S)
            ),
            20,
            f"{title!r} to hold its recording",
        )
        read, at = plot_time_under_pointer(page, title, POINTER)
        state = plot_state(page, title)
        width = page.locator(".uplot:visible", has_text=title).first.locator(".u-over")
        px = duration / width.first.bounding_box()["width"]
        assert read == pytest.approx(at * duration, abs=STEP_S + ROUNDING_S + px), (
            title, read, duration, state,
        )  # fmt: skip
        assert state["x"] == pytest.approx([0.0, duration], abs=ROUNDING_S), (title, state)
        shown = np.round(values[_shown(len(t))], DECIMALS[title])
        lo, hi = float(np.nanmin(shown)), float(np.nanmax(shown))
        y0, y1 = state["y"]
        assert y0 <= lo + 1e-9 and y1 >= hi - 1e-9, (title, state, lo, hi)
        assert y1 - y0 <= 2.0 * (hi - lo) + 1e-9, (title, state, lo, hi)  # fits: not loose
        seen.append(f"{title}: {read:.2f} s at {at:.3f} of {duration:.2f} s, y {y0:g}..{y1:g}")
    return seen


def _pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the dropdown ``label`` with the mouse."""
    select = control(page, label)
    select.evaluate("el => el.scrollIntoView({block: 'center'})")
    select.click()
    page.get_by_role("option", name=option, exact=True).click()


def _play(page, console) -> None:
    n = len(console.state.session.runs)
    page.get_by_role("button", name="Play assisted").click()
    wait_until(lambda: len(console.state.session.runs) == n + 1, 60, "the run to be stored")
    console.owner.call(lambda: None)  # its plots were sent


def test_plots_span_their_recordings_and_grow_during_a_run(chromium, console):
    with console_page(chromium, console) as page:
        page.get_by_text("Assisted replay", exact=True).first.wait_for(timeout=20_000)
        page.get_by_role("button", name="Scripted demonstrations (5)").click()
        wait_until(lambda: console.state.session.model is not None, 60, "the model")
        wait_until(lambda: not console.state.recording_scripted, 60, "the demonstrations")
        # the first assisted run of a fresh console, watched while it plays at x0.5 (a loaded
        # machine's software-rendered page answers a query in 1-3 s while the scene moves)
        console.replay.speed.value = "×0.5"
        page.get_by_role("button", name="Play assisted").click()
        wait_until(lambda: console.replay.live.updates >= 2, 20, "the live plot")
        live = []
        while console.loop.mode is not None and len(live) < 60:
            state = plot_state(page, DEV)
            if state and (not live or state["n"] != live[-1]["n"]):
                live.append(state)
            page.wait_for_timeout(100)
        limit = console.loop.world.time_limit
        growing = [s for s in live if s["n"] > 2]
        assert len(growing) >= 2, live  # the plot changed in the page while the run played
        assert [s["n"] for s in growing] == sorted(s["n"] for s in growing)
        assert all(s["x"] == pytest.approx([0.0, limit]) for s in growing), growing
        wait_until(lambda: len(console.state.session.runs) == 1, 60, "the run to be stored")
        console.owner.call(lambda: None)
        first = _check_spans(page, console)
        console.replay.speed.value = "×4"
        console.gains.preset.value = "N<T SN=3"  # other gains
        _play(page, console)
        second = _check_spans(page, console, (DEV, FORCE))
        # the baseline misses B and runs to the time limit: picked in *Plot run*, the plots
        # span its 12 s
        page.get_by_role("button", name="Play unassisted baseline").click()
        wait_until(lambda: console.state.session.baseline is not None, 60, "the baseline")
        console.owner.call(lambda: None)
        _pick(page, "Plot run", BASELINE_LABEL)
        wait_until(lambda: console.replay.pick.value == BASELINE_LABEL, 10, "the baseline picked")
        console.owner.call(lambda: None)
        baseline = console.state.session.baseline
        assert abs(baseline.t[-1] - console.state.session.runs[-1].t[-1]) > 1.0  # another span
        alone = _check_spans(page, console, (DEV, FORCE))
        trials = console.state.session.trials
        other = next(
            f"Trial {t.id}" for t in trials if f"Trial {t.id}" != console.replay.trial_pick.value
        )
        _pick(page, "Therapist force of", other)
        wait_until(lambda: console.replay.trial_pick.value == other, 10, "the trial to be picked")
        console.owner.call(lambda: None)
        third = _check_spans(page, console, (THERAPIST,))
        print("\n".join(["first run:", *first, "second run:", *second, "baseline:", *alone,
                         f"{other}:", *third]))  # fmt: skip
