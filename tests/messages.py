"""Checks on messages written for people: the facts a user needs, not the exact wording.

A message must name the field or trial, state the bound or the value, and say what to do; how it
says so may improve without breaking a test. A fact is a substring, or a compiled regular
expression searched for (``re.compile(r"^trial 2:")`` also says that nothing is named before it).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

Fact = str | re.Pattern[str]


def _holds(message: str, fact: Fact) -> bool:
    return bool(fact.search(message)) if isinstance(fact, re.Pattern) else fact in message


def assert_says(message: str, *facts: Fact) -> None:
    """Every fact is in ``message``; the assertion lists those that are not."""
    assert facts, "a check on a message needs at least one fact"
    missing = [getattr(f, "pattern", f) for f in facts if not _holds(message, f)]
    assert not missing, f"the message {message!r} does not say {missing}"


def assert_notes_say(notes: Sequence[str], *facts_per_note: Sequence[Fact]) -> None:
    """As many notes as fact lists, note i saying every fact of list i."""
    assert len(notes) == len(facts_per_note), f"expected {len(facts_per_note)} notes: {notes}"
    for note, facts in zip(notes, facts_per_note, strict=True):
        assert_says(note, *facts)
