"""A long session in a real browser: 300 recordings, the run table paged (Chromium, Playwright;
skipped or failed without Chromium as in test_browser.py)."""

from __future__ import annotations

from browser import console_page, control, wait_until

from app.console.server import build_console
from app.session import replace
from app.store import SessionStore


def grown(session, n_runs: int):
    """The session with copies of its runs (new ids, arrays shared) up to ``n_runs`` runs."""
    runs, next_id = list(session.runs), max(r.id for r in session.runs) + 1
    while len(runs) < n_runs:
        runs.append(session.runs[len(runs) % len(session.runs)].model_copy(update={"id": next_id}))
        next_id += 1
    return replace(session, runs=runs, name="long")


def test_a_300_recording_session_pages_its_run_table_under_the_plots(
    chromium,
    tmp_path,
    demo_session,
):
    session = grown(demo_session, 300 - 1 - len(demo_session.trials))
    assert len(session.recordings()) == 300
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(session)
    console = build_console(store, "long", port=0)
    try:
        with console_page(chromium, console) as page:
            table = page.locator("table").filter(has_text="in tube")
            table.wait_for(timeout=30_000)
            rows = table.locator("tbody tr")
            assert rows.count() == 11  # the baseline and ten runs
            first_run = rows.nth(1).locator("td").first.inner_text()
            assert first_run.strip() == str(session.runs[-1].id)  # the newest first
            box = table.bounding_box()
            assert box["height"] < 600  # one screen, not 11,000 px
            plot = page.get_by_text("How far the hand is from the moving target").first
            assert plot.bounding_box()["y"] < box["y"]  # the plots above the table
            # the oldest page, picked in the page with the mouse
            control(page, "Runs shown").click()
            oldest = f"291-294 of {len(session.runs)}"
            page.get_by_role("option", name=oldest).click()
            wait_until(lambda: console.replay.page.value == oldest, 10, "the oldest page")
            wait_until(lambda: rows.count() == 5, 10, "the baseline and four runs")
            assert rows.nth(4).locator("td").first.inner_text().strip() == str(session.runs[0].id)
    finally:
        console.close()
        console.server.stop()
