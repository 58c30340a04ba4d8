"""The child's profile, the notes and the progress in the console, driven through its handles:
the stiffer side and fatigue reach the session's child, a name-like pseudonym is warned about
(and used only when Apply is pressed again), notes typed are stored and survive a reload, and
*Progress of this child* returns a page with this child's sessions only."""

from __future__ import annotations

from html.parser import HTMLParser

from app.config import Scenario
from app.console.server import build_console
from app.pseudonyms import name_warning
from app.session import Session, replace
from app.store import SessionStore


def warnings(console):
    return [m for m in console.messages if m.kind == "warning"]


def test_a_new_console_s_child_has_a_generated_code(console):
    code = console.state.scenario.child.pseudonym
    assert code != "child-1" and name_warning(code) is None
    assert console.demonstrate.child.pseudonym.value == code


def test_the_stiffer_side_and_fatigue_are_set_in_the_profile(console):
    d = console.demonstrate.child
    assert (d.side.value, d.left.value, d.right.value) == ("right", 20.0, 22.0)  # the paper's
    d.side.value = "left"  # the stronger pull moves to the left
    assert (d.left.value, d.right.value) == (22.0, 20.0)
    d.right.value = 40.0  # the right now pulls harder: the side shown follows
    assert d.side.value == "right"
    d.effort.value, d.fatigue.value = 6.0, 25.0
    d.apply()
    child = console.state.scenario.child
    assert child.stiff_side == "right" and child.stiffness == (22.0, 40.0)  # K1 left, K2 right
    assert child.effort.fatigue == 0.25 and child.effort.strength == 6.0
    assert d.fatigue.label == "Tires: strength lost per minute [%]"
    labels = [h.label for h in (d.left, d.right, d.tremor, d.tremor_hz, d.effort, d.pace,
                                d.fatigue, d.spasticity)]  # fmt: skip
    assert all(label.endswith("]") and "child." not in label for label in labels), labels


def test_a_name_like_pseudonym_is_warned_about_and_used_only_when_confirmed(console):
    d = console.demonstrate.child
    before = console.state.scenario.child.pseudonym
    for name in ("Emma", "Mohammed"):
        d.pseudonym.value = name
        assert name in d.warning.content  # beside the field, as typed
        d.apply_button.value = True
        assert name in warnings(console)[-1].body
        assert console.state.scenario.child.pseudonym == before  # not yet
    d.apply_button.value = True  # pressed again: the therapist's choice
    assert console.state.scenario.child.pseudonym == "Mohammed"
    n = len(warnings(console))
    d.pseudonym.value = "lion-07"
    assert d.warning.content == ""
    d.apply_button.value = True
    assert console.state.scenario.child.pseudonym == "lion-07" and len(warnings(console)) == n
    d.new_code_button.value = True
    assert d.pseudonym.value != "lion-07" and name_warning(d.pseudonym.value) is None


def test_notes_typed_are_stored_and_survive_a_reload(tmp_path):
    notes = "Goal: reach B alone.\nTired after the 4th run."
    store = SessionStore(tmp_path / "sessions", release=True)
    c = build_console(store, "therapy", port=0)
    try:
        c.notes.text.value = notes
        assert c.state.session.notes == notes
        c.state.flush()
    finally:
        c.close()
        c.server.stop()
    assert SessionStore(tmp_path / "sessions").load("therapy").notes == notes
    c = build_console(SessionStore(tmp_path / "sessions", release=True), "therapy", port=0)
    try:
        assert c.notes.text.value == notes  # shown again
    finally:
        c.close()
        c.server.stop()


class Rows(HTMLParser):
    def __init__(self, text):
        super().__init__()
        self.sessions: list[str] = []
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and "data-session" in a:
            self.sessions.append(a["data-session"])


def test_progress_download_holds_this_child_s_sessions(console, demo_session):
    store, code = console.state.store, console.state.scenario.child.pseudonym
    mine = Scenario.model_validate({**demo_session.scenario.model_dump(),
                                    "child": {"pseudonym": code}})  # fmt: skip
    store.save(replace(demo_session, name="earlier", scenario=mine,
                       created="2026-01-05T10:00:00+00:00"))  # fmt: skip
    store.save(replace(demo_session, name="another-child"))  # child-1's
    store.save(Session.new("empty-other", Scenario()))
    name, data = console.exports.progress()
    text = data.decode()
    assert name == f"{code}-progress.html" and f"Progress: {code}" in text
    assert Rows(text).sessions == ["earlier"] * len(demo_session.runs)  # the runs, by session
    assert "therapy" in text and "another-child" not in text and "empty-other" not in text
    sent = []  # what the button's callback hands to the browser
    console.exports._send = lambda client, name, data: sent.append((name, data)) or (name, data)
    console.exports.progress_button.value = True  # a click: the callback builds the page
    assert [n for n, _ in sent] == [name] and Rows(sent[0][1].decode()).sessions == Rows(
        text
    ).sessions
