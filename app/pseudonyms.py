"""Pseudonyms for children: a generated code (an animal and a number, e.g. ``otter-42``) and a
warning when a code looks like a real first name.

A pseudonym looks like a name when one of its words (letters between digits, spaces, ``-``,
``_`` or ``.``) is in the list of common first names ``app/data/first_names.txt``, or when it is
one capitalised word of letters only ("Zoltan"). Limits: the list is short and has ASCII
spellings only, surnames, nicknames and initials are not recognised, and a word of the list may
also be an ordinary word: the warning is a reminder to the therapist, never a guarantee, and
never refuses the code.
"""

from __future__ import annotations

import random
import re
from collections.abc import Collection
from functools import cache
from pathlib import Path

NAMES_FILE = Path(__file__).with_name("data") / "first_names.txt"
# animals whose names are no common first names (a test checks every code against the list)
ANIMALS = (
    "otter", "lion", "panda", "koala", "zebra", "tiger", "heron", "beaver", "badger", "bison",
    "camel", "crane", "eagle", "ferret", "gecko", "hippo", "ibis", "kiwi", "lemur", "llama",
    "lynx", "marmot", "moose", "newt", "okapi", "owl", "puffin", "rabbit", "seal", "sloth",
    "stork", "tapir", "toucan", "turtle", "walrus", "whale", "yak", "gazelle", "hedgehog",
    "meerkat", "narwhal", "pelican", "penguin", "raccoon", "squirrel", "swan", "wombat",
    "parrot", "falcon", "dolphin",
)  # fmt: skip
WORD = re.compile(r"[A-Za-z]+")


@cache
def first_names() -> frozenset[str]:
    """The list of common first names, lower case."""
    words = []
    for line in NAMES_FILE.read_text(encoding="utf-8").splitlines():
        if not line.lstrip().startswith("#"):
            words += line.lower().split()
    return frozenset(words)


def new_pseudonym(taken: Collection[str] = (), rng: random.Random | None = None) -> str:
    """A code such as ``otter-42`` that is not in ``taken``."""
    rng = rng or random.SystemRandom()
    for _ in range(100):
        code = f"{rng.choice(ANIMALS)}-{rng.randrange(10, 100)}"
        if code not in taken:
            return code
    free = [f"{a}-{n}" for a in ANIMALS for n in range(10, 100) if f"{a}-{n}" not in taken]
    if not free:
        raise RuntimeError(f"all {len(ANIMALS) * 90} generated codes are taken: type one")
    return rng.choice(free)


def name_warning(pseudonym: str) -> str | None:
    """Why ``pseudonym`` looks like a real first name, or None."""
    text = pseudonym.strip()
    for word in WORD.findall(text):
        if word.lower() in first_names():
            return (
                f"{text!r} contains {word!r}, a common first name: a pseudonym must never be "
                "the child's real name"
            )
    if WORD.fullmatch(text) and len(text) > 1 and text[0].isupper() and text[1:].islower():
        return (
            f"{text!r} is one capitalised word, as a first name is written: a pseudonym must "
            "never be the child's real name"
        )
    return None
