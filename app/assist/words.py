"""The assistance laws in the therapist's words: one vocabulary for every choice of a law, each
in a long form (the console's lists, the *In use* line, the report, the event log) and a short
form (the run table's legend, the metrics CSV). The fading speed is the same word in both
(``slowly``, ``steadily``, ``quickly``: the value of :class:`FadeSpeed`).
"""

from __future__ import annotations

from typing import NamedTuple

from app.config import AssistanceConfig, NormalStiffness, TargetLaw
from app.config_assist import FADE_FACTORS, AdaptConfig, AdaptRule, AfterMiss, FadeSpeed, SeriesEnd


class Words(NamedTuple):
    """A choice in the therapist's words: ``long`` for the lists, ``short`` for tables."""

    long: str
    short: str


TARGET = {
    TargetLaw.TIME: Words("runs on with time (the paper)", "the paper's"),
    TargetLaw.PROGRESS: Words("waits for the child", "waiting"),
}
STIFFNESS = {
    NormalStiffness.FIXED: Words("the same all along (the paper)", "fixed"),
    NormalStiffness.VARIANCE: Words(
        "from your demonstrations: firm where they agreed", "from the demonstrations"
    ),
}
RULE = {
    AdaptRule.PROGRESSIVE: Words("less after each success, more after a miss", "progressive"),
    AdaptRule.ERROR: Words("from how far the child strayed (the earlier rule)", "error rule"),
}
FADE = {
    speed: Words(f"{speed.value} (×{FADE_FACTORS[speed]:g} after each success)", speed.value)
    for speed in FadeSpeed
}
AFTER_MISS = {
    AfterMiss.RAISE: Words("goes up again (never above what worked)", "raise"),
    AfterMiss.HOLD: Words("stays where it was", "hold"),
}
SERIES_END = {
    SeriesEnd.LAST: Words("the last run's help", "last"),
    SeriesEnd.LAST_SUCCESS: Words("the last help that worked", "last that worked"),
}
FADING_OFF = "off"  # no fading help: the word in the CSV's adapt column and in the legend


def long_words(table: dict) -> dict:
    """{choice: long words} of one of the tables above."""
    return {choice: words.long for choice, words in table.items()}


def short_words(table: dict) -> dict:
    """{choice: short words} of one of the tables above."""
    return {choice: words.short for choice, words in table.items()}


def law_words(law: AssistanceConfig) -> str:
    """An assistance law in plain words: 'target waits for the child, stiffness across the path
    the same all along (the paper), help fades steadily after each success'."""
    words = f"target {TARGET[law.target].long}, stiffness across the path "
    words += STIFFNESS[law.normal_stiffness].long
    adapt = law.adapt
    if not adapt.enabled:
        return words
    if adapt.rule is AdaptRule.PROGRESSIVE:
        return words + f", help fades {FADE[adapt.fade].short} after each success"
    return words + ", help fades with the errors"


def fading_short(law: AssistanceConfig) -> str:
    """'off', 'progressive (steadily)' or 'error rule'."""
    adapt = law.adapt
    if not adapt.enabled:
        return FADING_OFF
    rule = RULE[adapt.rule].short
    return f"{rule} ({FADE[adapt.fade].short})" if adapt.rule is AdaptRule.PROGRESSIVE else rule


def law_short(law: AssistanceConfig) -> str:
    """'target the paper's, across the path fixed, fading off'."""
    return (f"target {TARGET[law.target].short}, across the path "
            f"{STIFFNESS[law.normal_stiffness].short}, fading {fading_short(law)}")  # fmt: skip


def fading_words(adapt: AdaptConfig) -> str:
    """The fading rule in the therapist's words (the console's *In use* line), with the
    choices after a miss and after a series when they are not the rule's own."""
    words = RULE[adapt.rule].long
    if adapt.rule is AdaptRule.PROGRESSIVE:
        words += f", {FADE[adapt.fade].long}"
    if adapt.after_miss is AfterMiss.HOLD:
        words += f"; after a miss the help {AFTER_MISS[adapt.after_miss].long}"
    if adapt.after_series is SeriesEnd.LAST_SUCCESS:
        words += f"; after a series it keeps {SERIES_END[adapt.after_series].long}"
    return words
