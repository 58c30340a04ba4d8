"""The help of a run in words and numbers, shared by the console's run table, the metrics CSV,
the samples export and the report: its gains, their level in words, its law in short words, and
the run its fading help started from.

The help's level in words follows Table 1's three scales: a run's stiffer gain (the larger of
k_T and k_N) is called *light*, *moderate* or *firm* after the Table 1 scale whose stiffer k
(400, 800, 1200 N/m) is nearest on a logarithmic scale, i.e. below 566 N/m, below 980 N/m, or
above; the numbers follow in brackets.
"""

from __future__ import annotations

import math

from app.assist import words
from app.assist.presets import SCALES, table1
from app.assist.words import (  # noqa: F401 - the law's words, for the run table and the CSV
    FADING_OFF,
    fading_short,
    fading_words,
    law_short,
    long_words,
    short_words,
)
from app.config import AssistanceConfig, AssistGains
from app.kinds import RecordingKind
from app.session import Recording, Session

HELP_LEVELS = ("light", "moderate", "firm")  # Table 1's scales 1, 2, 3 in words
_STIFF_K = [max(table1("T<N", s).tangential.k, table1("T<N", s).normal.k) for s in SCALES]
# boundaries between the levels: the geometric means of neighbouring scales' stiffer k
LEVEL_BOUNDS = [math.sqrt(a * b) for a, b in zip(_STIFF_K, _STIFF_K[1:], strict=False)]

# the law in short words (the run table's legend): the same vocabulary as the long words of
# the console's lists, app.assist.words
TARGET_SHORT = short_words(words.TARGET)
STIFFNESS_SHORT = short_words(words.STIFFNESS)
FADING_SHORT = short_words(words.RULE)
# the therapist's choices around the fading help, in their words (the console's lists)
AFTER_MISS_WORDS = long_words(words.AFTER_MISS)
SERIES_END_WORDS = long_words(words.SERIES_END)


def help_level(gains: AssistGains) -> str:
    """*light*, *moderate* or *firm*: the Table 1 scale nearest to the stiffer of k_T, k_N."""
    k = max(gains.tangential.k, gains.normal.k)
    return HELP_LEVELS[sum(k >= b for b in LEVEL_BOUNDS)]


def gains_numbers(gains: AssistGains) -> str:
    """'k_T 400, k_N 800 N/m'."""
    return f"k_T {gains.tangential.k:.0f}, k_N {gains.normal.k:.0f} N/m"


def help_words(gains: AssistGains) -> str:
    """'moderate (k_T 400, k_N 800 N/m)'."""
    return f"{help_level(gains)} ({gains_numbers(gains)})"


def run_law(rec: Recording) -> AssistanceConfig:
    """The law a run ran under (a file before version 4: the paper's)."""
    return rec.assistance or AssistanceConfig()


def faded_from(session: Session, rec: Recording) -> Recording | None:
    """The run whose gains this run's fading help started from: the run before it in the
    session, when this run's law faded the help and that run's did too (a series of fading
    help: each run's gains are ``next_gains`` of the one before)."""
    if rec.kind is not RecordingKind.ASSISTED or not run_law(rec).adapt.enabled:
        return None
    runs = list(session.runs)
    i = next((n for n, r in enumerate(runs) if r.id == rec.id), 0)
    if i == 0 or not run_law(runs[i - 1]).adapt.enabled:
        return None
    return runs[i - 1]


def faded_words(before: Recording) -> str:
    """'faded from k_T 400, k_N 800 N/m (run 7)': where a faded run's help came from."""
    return f"faded from {gains_numbers(before.gains)} (run {before.id})"


def adapt_value(law: AssistanceConfig) -> str:
    """The fading help as a CSV value: the rule's name ('progressive', 'error') or 'off'."""
    return law.adapt.rule.value if law.adapt.enabled else FADING_OFF
