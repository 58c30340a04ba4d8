"""Configuration beyond the paper: an active child, and assistance laws beside the paper's.

Everything here is an option whose default is the paper's method: a passive spring child
(``child.effort.strength = 0``, ``child.spasticity.damping = 0``), a target that runs with time,
a fixed normal stiffness and no adaptation. ``app.config`` places these models in
``Scenario.child`` and ``Scenario.assistance``; import them from there. Sources of the models and
ranges: docs/assistance.md.
"""

from __future__ import annotations

import math
from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

# The validation context key of values read from a stored file (app.storage.files.validate_json):
# a stored law that does not name a field added later ran the only choice there was then.
STORED = "stored"


def _stored(info: ValidationInfo) -> bool:
    return bool(info.context and info.context.get(STORED))


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class EffortConfig(_Model):
    """The child's own voluntary effort towards box B.

    The child intends a minimum-jerk reach from A's centre to B's centre (Flash and Hogan 1985)
    lasting ``pace`` and starting after the reaction ``delay``, and pushes the handle towards
    the intended point with a saturated spring-damper. With ``fatigue`` its strength falls
    with the time under effort, within a run and over the session's runs (``prior_effort``).
    See :mod:`app.sim.active_child`.
    """

    strength: float = Field(
        default=0.0,
        ge=0.0,
        le=50.0,
        description="largest voluntary force of the child, before weakness; 0: a passive child "
        "(the paper's) [N]",
    )
    weakness: float = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        description="share of the voluntary strength lost to weakness: the force is "
        "saturated at (1 - weakness) x strength [-]",
    )
    pace: float = Field(
        default=6.0, gt=0.5, le=60.0, description="the child's preferred time from A to B [s]"
    )
    delay: float = Field(
        default=0.2,
        ge=0.0,
        le=1.0,
        description="reaction delay: the child starts its reach this long after the run starts [s]",
    )
    stiffness: float = Field(
        default=100.0,
        gt=0.0,
        le=2000.0,
        description="how strongly the child pulls the handle towards the intended point [N/m]",
    )
    damping: float = Field(
        default=15.0,
        ge=0.0,
        le=500.0,
        description="how strongly the child matches the intended speed [N s/m]",
    )
    fatigue: float = Field(
        default=0.0,
        ge=0.0,
        le=0.9,
        description="share of its strength the child loses in each minute under effort "
        "(an exponential decline, Ma et al. 2009; see app.sim.active_child); 0: does not tire "
        "(the paper's child) [-]",
    )
    prior_effort: float = Field(
        default=0.0,
        ge=0.0,
        le=1e7,
        description="time the child has already spent under effort in this session before the "
        "run: the sum of the durations of the session's recordings, set by the program "
        "(app.pipeline.with_effort) when fatigue is on; 0 in a new session [s]",
    )

    @property
    def fatigue_rate(self) -> float:
        """lambda [1/s] of F_max(tau) = F_max(0) exp(-lambda tau): the share ``fatigue`` lost
        per minute, exp(-60 lambda) = 1 - fatigue."""
        return -math.log1p(-self.fatigue) / 60.0


class SpasticityConfig(_Model):
    """Velocity-dependent resistance (spasticity, Lance 1980): a damping of the handle's motion
    above a threshold speed, ``-damping (|v| - threshold) v/|v|`` for ``|v| > threshold``."""

    damping: float = Field(
        default=0.0,
        ge=0.0,
        le=100.0,  # applied explicitly at the control rate: far more needs a heavier handle
        description="resistance per m/s of speed over the threshold; 0: none [N s/m]",
    )
    threshold: float = Field(
        default=0.02,
        ge=0.0,
        le=1.0,
        description="below this handle speed there is no velocity-dependent resistance [m/s]",
    )


class TargetLaw(StrEnum):
    """How the moving target advances along the learnt trajectory."""

    TIME = "time"  # the paper: mu_t at the run's time t
    PROGRESS = "progress"  # a phase that waits for the child


class NormalStiffness(StrEnum):
    """Where the normal stiffness k_N comes from."""

    FIXED = "fixed"  # the paper: the gains' k_N along the whole path
    VARIANCE = "variance"  # from the tube's normal variance (minimal intervention)


class WaitingLaw(StrEnum):
    """How the target that waits for the child (``target = "progress"``) sets its pace."""

    CARRY = "carry"  # as FOLLOW, and a child who pushes back is carried at the demos' pace
    FOLLOW = "follow"  # it follows a child who moves towards B on their own (lead shrinks)
    LEAD = "lead"  # the only pace before (stored laws without one): from the lag alone


class AdaptRule(StrEnum):
    """How the fading help updates the gains after a run."""

    PROGRESSIVE = "progressive"  # Krebs 2003: down after a success, up after a miss
    ERROR = "error"  # Emken 2007 / Wolbrecht 2008: k' = f k + g e (the only rule before)


class FadeSpeed(StrEnum):
    """How fast the progressive rule takes help away after a success, in the therapist's words."""

    SLOWLY = "slowly"
    STEADILY = "steadily"
    QUICKLY = "quickly"


class AfterMiss(StrEnum):
    """What the fading help does after a run that missed (the therapist's choice)."""

    RAISE = "raise"  # the rule's own step: more help (the only choice before)
    HOLD = "hold"  # the missed run's level is kept for the next run


class FadeTurns(StrEnum):
    """How the progressive rule fades k_T and k_N once the child has missed after a success."""

    IN_TURN = "in_turn"  # one direction at a time, in turn: the one the child held best first
    TOGETHER = "together"  # both at once, always (the only way before; stored laws without one)


class SeriesEnd(StrEnum):
    """Which gains stay in use when a series of fading help is over (the therapist's choice)."""

    LAST = "last"  # the last run's, whether it worked or not (the only choice before)
    LAST_SUCCESS = "last_success"  # those of the series' last run that worked


# the share of the stiffness kept after a successful run, per speed [-]
FADE_FACTORS: dict[FadeSpeed, float] = {
    FadeSpeed.SLOWLY: 0.85,
    FadeSpeed.STEADILY: 0.7,
    FadeSpeed.QUICKLY: 0.5,
}


class AdaptConfig(_Model):
    """Help that fades, by one of two rules (see docs/method.md, "Help that fades").

    ``progressive`` (the default; performance-based progressive therapy, Krebs et al. 2003):
    after a run that placed the token within the time allowance k_T and k_N are multiplied by
    the fading factor of ``fade`` (down to ``floor``); after a miss they rise by ``miss_factor``,
    never above the least help that has worked in the series; once the child has missed after
    a success they fade one direction at a time (``turns``). ``error`` (Emken et al. 2007,
    Wolbrecht et al. 2008): ``k_next = f k + g e`` from the run's errors. Either way m and c are
    scaled with k, so (31) and (32) keep their values. ``after_miss = "hold"`` keeps the level
    after a miss instead; ``after_series = "last_success"`` leaves the gains of the series' last
    run that worked in use when the series is over (:func:`app.assist.adapt.series_end_gains`).
    """

    @model_validator(mode="before")
    @classmethod
    def _stored_before_the_rules(cls, data: object, info: ValidationInfo) -> object:
        """A stored fading help without ``rule`` ran the error rule, the only one before; one
        without ``turns`` faded both directions together, the only way before."""
        if isinstance(data, dict) and _stored(info) and "rule" not in data:
            data = {**data, "rule": AdaptRule.ERROR.value}
        if isinstance(data, dict) and _stored(info) and "turns" not in data:
            data = {**data, "turns": FadeTurns.TOGETHER.value}  # the only way before
        return data

    enabled: bool = Field(default=False, description="update the gains after every run")
    rule: AdaptRule = Field(
        default=AdaptRule.PROGRESSIVE,
        description="'progressive': less help after each success, more after a miss; 'error': "
        "from the run's errors (k' = f k + g e)",
    )
    fade: FadeSpeed = Field(
        default=FadeSpeed.STEADILY,
        description="progressive rule: how fast the help fades after a success ('slowly', "
        "'steadily', 'quickly': x0.85, x0.7, x0.5)",
    )
    turns: FadeTurns = Field(
        default=FadeTurns.IN_TURN,
        description="progressive rule, once the child has missed after a success: 'in_turn': "
        "the help along and across the path fade one at a time, in turn, the one the child "
        "held best first; 'together': both at once",
    )
    time_allowance: float | None = Field(
        default=None,
        gt=0.0,
        le=600.0,
        description="progressive rule: a run succeeds if the token is in B within this time; "
        "none: the trial's time limit [s]",
    )
    miss_factor: float = Field(
        default=3.0,
        ge=1.0,
        le=10.0,
        description="progressive rule: the stiffness is multiplied by this after a miss "
        "(at most back to the least help that has worked) [-]",
    )
    floor: float = Field(
        default=0.0,
        ge=0.0,
        le=1e5,
        description="progressive rule: the stiffness is kept at least this; 0: no floor but the "
        "gains' own bound [N/m]",
    )
    ceiling: float = Field(
        default=10000.0,
        gt=0.0,
        le=1e5,
        description="progressive rule: the stiffness is kept at most this [N/m]",
    )
    after_miss: AfterMiss = Field(
        default=AfterMiss.RAISE,
        description="after a run that missed: 'raise': the rule's step, more help; 'hold': the "
        "next run keeps the missed run's gains",
    )
    after_series: SeriesEnd = Field(
        default=SeriesEnd.LAST,
        description="when a series is over, the gains in use: 'last': the last run's; "
        "'last_success': those of the series' last run that worked (the last run's if none did)",
    )
    forgetting: float = Field(
        default=0.85,
        gt=0.0,
        le=1.0,
        description="forgetting factor f: the share of the stiffness kept after a run whose "
        "error lies within the dead-band [-]",
    )
    gain_t: float = Field(
        default=500.0,
        ge=0.0,
        le=1e4,
        description="tangential stiffness added per unit of normalised error [N/m]",
    )
    gain_n: float = Field(
        default=500.0,
        ge=0.0,
        le=1e4,
        description="normal stiffness added per unit of normalised error [N/m]",
    )
    dead_band: float = Field(
        default=1.0,
        ge=0.0,
        le=10.0,
        description="errors within this many of the demonstrations' own standard deviations "
        "count as none [-]",
    )
    max_error: float = Field(
        default=10.0,
        gt=0.0,
        le=1000.0,
        description="the normalised error of one run counts at most this much [-]",
    )
    k_min: float = Field(
        default=50.0, gt=0.0, le=1e5, description="the stiffness is kept at least this [N/m]"
    )
    k_max: float = Field(
        default=10000.0, gt=0.0, le=1e5, description="the stiffness is kept at most this [N/m]"
    )

    @model_validator(mode="after")
    def _range(self) -> AdaptConfig:
        if self.k_min > self.k_max:
            raise ValueError(f"k_min {self.k_min} N/m is above k_max {self.k_max} N/m: swap them")
        if self.floor > self.ceiling:
            raise ValueError(
                f"floor {self.floor} N/m is above ceiling {self.ceiling} N/m: swap them"
            )
        return self

    @property
    def fade_factor(self) -> float:
        """The share of the stiffness kept after a successful run (progressive rule) [-]."""
        return FADE_FACTORS[self.fade]


class AssistanceConfig(_Model):
    """Which assistance law runs; the defaults are the paper's (see docs/method.md, "Beyond the
    paper")."""

    @model_validator(mode="before")
    @classmethod
    def _stored_before_following(cls, data: object, info: ValidationInfo) -> object:
        """A stored law without ``waiting`` waited by the lag alone, the only pace before."""
        if isinstance(data, dict) and _stored(info) and "waiting" not in data:
            return {**data, "waiting": WaitingLaw.LEAD.value}
        return data

    target: TargetLaw = Field(
        default=TargetLaw.TIME,
        description="'time': the target runs with time (the paper); 'progress': it waits for "
        "the child",
    )
    lag_free: float = Field(
        default=0.01,
        ge=0.0,
        le=0.2,
        description="progress target: it keeps the demonstrated pace while the child is at most "
        "this far behind it along the path [m]",
    )
    max_lead: float = Field(
        default=0.06,
        gt=0.0,
        le=0.3,
        description="progress target: it stops when it is this far ahead of the child along "
        "the path [m]",
    )
    waiting: WaitingLaw = Field(
        default=WaitingLaw.CARRY,
        description="progress target: 'carry': as 'follow', and a child who pushes back "
        "against the path is carried at the demonstrated pace (leading by at most max_lead), "
        "not waited for; 'follow': it follows a child who moves towards B on their own, its "
        "lead shrinking; 'lead': its pace from the lag alone",
    )
    stall_speed: float = Field(
        default=0.005,
        ge=0.0,
        le=0.2,
        description="following target: the child counts as moving on their own above this "
        "speed along the path, pushing towards B [m/s]",
    )
    normal_stiffness: NormalStiffness = Field(
        default=NormalStiffness.FIXED,
        description="'fixed': the gains' k_N (the paper); 'variance': k_N from the tube's "
        "normal variance",
    )
    k_normal_min: float = Field(
        default=50.0,
        gt=0.0,
        le=1e5,
        description="variance stiffness: k_N is kept at least this [N/m]",
    )
    k_normal_max: float = Field(
        default=4000.0,
        gt=0.0,
        le=1e5,
        description="variance stiffness: k_N is kept at most this [N/m]",
    )
    adapt: AdaptConfig = Field(default_factory=AdaptConfig)

    @model_validator(mode="after")
    def _ranges(self) -> AssistanceConfig:
        if self.lag_free >= self.max_lead:
            raise ValueError(f"lag_free {self.lag_free} m must be below max_lead {self.max_lead} m")
        if self.k_normal_min > self.k_normal_max:
            raise ValueError(
                f"k_normal_min {self.k_normal_min} N/m is above k_normal_max "
                f"{self.k_normal_max} N/m: swap them"
            )
        return self

    @property
    def is_paper(self) -> bool:
        """The paper's law: a time target and a fixed normal stiffness (adaptation aside)."""
        return self.target is TargetLaw.TIME and self.normal_stiffness is NormalStiffness.FIXED
