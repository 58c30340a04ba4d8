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

from app.assist.presets import FADE_WORDS, RULE_WORDS, SCALES, table1
from app.config import AdaptConfig, AssistanceConfig, AssistGains, NormalStiffness, TargetLaw
from app.config_assist import AdaptRule, AfterMiss, SeriesEnd
from app.kinds import RecordingKind
from app.session import Recording, Session

HELP_LEVELS = ("light", "moderate", "firm")  # Table 1's scales 1, 2, 3 in words
_STIFF_K = [max(table1("T<N", s).tangential.k, table1("T<N", s).normal.k) for s in SCALES]
# boundaries between the levels: the geometric means of neighbouring scales' stiffer k
LEVEL_BOUNDS = [math.sqrt(a * b) for a, b in zip(_STIFF_K, _STIFF_K[1:], strict=False)]

# the law in short words (the run table's legend); the long words: app.assist.presets.law_words
TARGET_SHORT = {TargetLaw.TIME: "the paper's", TargetLaw.PROGRESS: "waiting"}
STIFFNESS_SHORT = {
    NormalStiffness.FIXED: "fixed",
    NormalStiffness.VARIANCE: "from the demonstrations",
}
FADING_OFF = "off"  # no fading help: the word in the CSV's adapt column and in the legend
FADING_SHORT = {AdaptRule.PROGRESSIVE: "progressive", AdaptRule.ERROR: "error rule"}
# the therapist's choices around the fading help, in their words (the console's lists)
AFTER_MISS_WORDS = {
    AfterMiss.RAISE: "goes up again (never above what worked)",
    AfterMiss.HOLD: "stays where it was",
}
SERIES_END_WORDS = {
    SeriesEnd.LAST: "the last run's help",
    SeriesEnd.LAST_SUCCESS: "the last help that worked",
}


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


def fading_short(law: AssistanceConfig) -> str:
    """'off', 'progressive (steadily)' or 'error rule'."""
    adapt = law.adapt
    if not adapt.enabled:
        return FADING_OFF
    rule = FADING_SHORT[adapt.rule]
    return f"{rule} ({adapt.fade.value})" if adapt.rule is AdaptRule.PROGRESSIVE else rule


def law_short(law: AssistanceConfig) -> str:
    """'target the paper's, across the path fixed, fading off'."""
    return (f"target {TARGET_SHORT[law.target]}, across the path "
            f"{STIFFNESS_SHORT[law.normal_stiffness]}, fading {fading_short(law)}")  # fmt: skip


def adapt_value(law: AssistanceConfig) -> str:
    """The fading help as a CSV value: the rule's name ('progressive', 'error') or 'off'."""
    return law.adapt.rule.value if law.adapt.enabled else FADING_OFF


def fading_words(adapt: AdaptConfig) -> str:
    """The fading rule in the therapist's words (the console's *In use* line), with the
    choices after a miss and after a series when they are not the rule's own."""
    words = RULE_WORDS[adapt.rule]
    if adapt.rule is AdaptRule.PROGRESSIVE:
        words += f", {FADE_WORDS[adapt.fade]}"
    if adapt.after_miss is AfterMiss.HOLD:
        words += f"; after a miss the help {AFTER_MISS_WORDS[adapt.after_miss]}"
    if adapt.after_series is SeriesEnd.LAST_SUCCESS:
        words += f"; after a series it keeps {SERIES_END_WORDS[adapt.after_series]}"
    return words
