"""Pseudonyms: generated codes, and the warning when a code looks like a first name."""

from __future__ import annotations

import random

import pytest

from app.config import ChildConfig
from app.pseudonyms import ANIMALS, first_names, name_warning, new_pseudonym


@pytest.mark.parametrize("name", ["Emma", "Mohammed", "emma-07", "Lucas M", "Zoltan"])
def test_a_first_name_is_warned_about(name):
    assert name_warning(name) is not None


@pytest.mark.parametrize("code", ["lion-07", "otter-42", "child-1", "P12", "ZEBRA 3"])
def test_a_code_is_not(code):
    assert name_warning(code) is None


def test_generated_codes_are_valid_never_name_like_and_not_taken():
    assert not set(ANIMALS) & first_names()
    rng = random.Random(4)
    for _ in range(500):
        code = new_pseudonym(rng=rng)
        assert name_warning(code) is None
        assert ChildConfig(pseudonym=code).pseudonym == code  # the schema's rule holds
    taken = {f"{a}-{n}" for a in ANIMALS for n in range(10, 100)} - {"yak-50"}
    assert new_pseudonym(taken, random.Random(0)) == "yak-50"
