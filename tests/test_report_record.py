"""The report for the child's file: its first section holds a plain summary computed from the
session, the child's profile and the therapist's notes; the help of every run (its gains, its
law, where a fading help came from) follows; then the figures."""

from __future__ import annotations

from html.parser import HTMLParser

import pytest

from app.assist.presets import law_words, table1_presets
from app.assist.run_help import HELP_LEVELS, help_level
from app.config import AssistanceConfig, Scenario
from app.pipeline import record_series, set_notes
from app.report.html import render_report
from app.session import replace


class Sections(HTMLParser):
    """The text of each section, and the rows of the help table (cells' text)."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.order: list[str] = []
        self.text: dict[str, str] = {}
        self.help_rows: list[list[str]] = []
        self._section = self._cell = None
        self._in_help = False
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self._section = a["id"]
            self.order.append(a["id"])
            self.text[a["id"]] = ""
        elif tag == "table" and a.get("id") == "help-table":
            self._in_help = True
        elif tag == "tr" and self._in_help:
            self.help_rows.append([])
        elif tag == "td" and self._in_help:
            self.help_rows[-1].append("")
            self._cell = True

    def handle_endtag(self, tag):
        if tag == "section":
            self._section = None
        elif tag == "table":
            self._in_help = False
        elif tag == "td":
            self._cell = None

    def handle_data(self, data):
        if self._section is not None:
            self.text[self._section] += data
        if self._cell:
            self.help_rows[-1][-1] += data


NOTES = "Goal: reach B alone by March.\nTires after 3 runs; <loves> the red token & music."


@pytest.fixture(scope="module")
def page(demo_session):
    return Sections(render_report(set_notes(demo_session, NOTES)))


def test_the_first_section_holds_the_summary_the_profile_and_the_notes(demo_session, page):
    assert page.order[:2] == ["summary-page", "help"]
    assert page.order.index("baseline") > page.order.index("help")  # the figures after
    first = page.text["summary-page"]
    runs = demo_session.runs
    ok = sum(r.metrics.success for r in runs)
    assert f"reached B in {ok} of {len(runs)} run(s)" in first
    times = [r.metrics.time_to_b for r in runs if r.metrics.success]
    assert f"mean {sum(times) / len(times):.1f} s" in first
    g0, g1 = runs[0].gains, runs[-1].gains
    assert (f"went from {help_level(g0)} (k_T {g0.tangential.k:.0f}, k_N {g0.normal.k:.0f} "
            f"N/m) to {help_level(g1)}") in first  # fmt: skip
    assert "did not reach B" in first and not demo_session.baseline.metrics.success
    assert "stiffer side" in first and "right (pull towards the left 20 N/m" in first
    assert NOTES in first  # as typed, escaped markup read back as text


def test_each_run_s_gains_and_law_appear(demo_session, page):
    rows = [r for r in page.help_rows if r]
    assert len(rows) == len(demo_session.runs)
    for row, rec in zip(rows, demo_session.runs, strict=True):
        assert row[0] == str(rec.id)
        assert float(row[3]) == rec.gains.tangential.k and float(row[4]) == rec.gains.normal.k
        assert row[5] == law_words(rec.assistance or AssistanceConfig())
        assert row[6] == ""  # the paper's law: no fading


def test_table1_scales_are_light_moderate_firm():
    for name, gains in table1_presets().items():
        assert help_level(gains) == HELP_LEVELS[int(name[-1]) - 1]


def test_a_faded_run_says_where_its_help_came_from(demo_session):
    law = demo_session.scenario.assistance.model_dump()
    law["adapt"]["enabled"] = True
    scenario = Scenario.model_validate({**demo_session.scenario.model_dump(), "assistance": law})
    session = replace(demo_session, runs=[], scenario=scenario)
    session = record_series(session, table1_presets()["T<N ST=3"], 3)
    page = Sections(render_report(session))
    rows = [r for r in page.help_rows if r]
    assert rows[0][6] == ""  # the series' first run starts from the gains given
    for row, before in zip(rows[1:], session.runs, strict=False):
        g = before.gains
        assert row[6] == (f"faded from k_T {g.tangential.k:.0f}, k_N {g.normal.k:.0f} N/m "
                          f"(run {before.id})")  # fmt: skip
        assert row[5] == law_words(session.runs[0].assistance)  # the series' law, in words
        assert "help fades" in row[5]


def test_no_notes_and_no_runs_are_said(demo_session):
    page = Sections(render_report(replace(demo_session, runs=[])))
    assert "No notes were written" in page.text["summary-page"]
    assert "No assisted run yet" in page.text["summary-page"]
    assert "No assisted run yet" in page.text["help"]


def test_older_files_load_with_no_notes_and_notes_round_trip(demo_session, tmp_path):
    import json
    from pathlib import Path

    from app.session import SCHEMA_VERSION
    from app.store import SessionStore, parse_session, read_session

    assert SCHEMA_VERSION == 4  # notes are an addition within version 4
    v2 = read_session(Path(__file__).parent / "data" / "session_v2.json")
    assert v2.notes == "" and v2.scenario.child.effort.fatigue == 0.0
    raw = json.loads(demo_session.model_dump_json())
    del raw["notes"]
    for name in ("fatigue", "prior_effort"):
        del raw["scenario"]["child"]["effort"][name]
    raw["schema_version"] = 4  # as the version-4 program wrote it, before notes existed
    old = parse_session(json.dumps(raw))
    assert old.notes == "" and old.schema_version == 4
    store = SessionStore(tmp_path)
    store.save(set_notes(old, NOTES))
    assert store.load(old.name).notes == NOTES
    with pytest.raises(ValueError, match="characters is more than"):
        set_notes(old, "x" * 20_001)
