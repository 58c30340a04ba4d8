"""Help that fades (beyond the paper): the impedance levels updated after each assisted run, by
one of two rules (``AdaptConfig.rule``).

**Progressive** (the default; performance-based progressive therapy, Krebs et al. 2003: help
reduced after successful blocks; faded faster than the child learns, Emken et al. 2007, or the
child slacks, Wolbrecht et al. 2008). A run succeeds when the token is in B within the time
allowance T_a (``time_allowance``, default the trial's time limit); the run's errors are not
used, so a child's own slower pace is never counted against them. Per direction D in {T, N}:

    success:  k_D' = phi^(2^-n) k_D                 phi: FADE_FACTORS[fade]
    miss:     k_D' = min(u k_D, k_ok)    if k_D < k_ok  (back to the least help that worked)
              k_D' = u k_D               otherwise      u: miss_factor
    k_D' kept within [k_floor, k_ceil]
    m_D' = m_D k_D' / k_D,   c_D' = c_D k_D' / k_D      (31), (32) unchanged

k_ok is the lowest k_D of the series' successful runs so far (none: k_ceil), n the number of
misses after the series' first success: each such miss halves the next fading step (in log),
as an adaptive staircase does. After a child's first success every later run's help therefore
stays at or below it, and the series closes in on the least help with which the child
succeeds, without leaving the child to fail run after run.

**In turn** (``turns = "in_turn"``, the default; ``"together"``: the above throughout, the only
way before). A miss after a success says the child needs some of the help, not which: from
the run at which the child first missed after a success on, one direction fades at a time,
so that the help the child does not need goes while the help they need stays:

    miss:     k' = k of the last run that worked (both directions)
    success:  k_D' = phi^(2^-n_D) k_D for one D only; the other is kept
              D: the other direction than the one faded last; the first time, the direction
                 the child strayed less from in the run, e_D / d_D (d_D as below)

n_D counts the misses in which D had been faded. A miss at the level that last worked (nothing
faded) raises both as above.

**Error-based** (``rule = "error"``, the only rule before schema 5), with a forgetting factor
(Emken et al. 2007: ``u_{i+1} = f u_i + g e_i``; Wolbrecht et al. 2008). Per direction D in
{T, N}, with the demonstrations' own standard deviation d_D along D (the RMS
over the tube of ``sqrt(v^T S(t) v)``, v the frame's T or N axis (19) and S the GMR covariance
(16)) and the run's error e_D:

    eps_D = min( max(0, e_D - b d_D) / d_D,  eps_max )         b: the dead-band, in d_D
    k_D' = clip( f k_D + g_D eps_D,  k_min, k_max )
    m_D' = m_D k_D' / k_D,   c_D' = c_D k_D' / k_D              (31), (32) unchanged

(the factor k_D'/k_D limited where m, c or k would leave the gains' bounds).

e_T and e_N are the run's RMS tangential and normal deviations plus, when the token did not
reach B, the slave's final distance to B (the miss: its direction is not among the metrics, and
a child held short of B along T or beside it along N needs more help in either). Within the
dead-band the stiffness only decays (f < 1): a child who succeeds gets less help next time, one
who fails more (but the tangential error counts a slow child's lag behind the clock).

Either way the factor is limited where m, c or k would leave the bounds of
:class:`ImpedanceGains`. The safety layer still caps whatever the gains command.

The therapist's choices around either rule: ``after_miss = "hold"`` keeps the gains of a run
that missed (k_D' = k_D) instead of the rule's step; ``after_series = "last_success"`` leaves
the gains of the series' last run that worked in use once the series is over, instead of the
last run's (:func:`series_end_gains`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from app.assist.reference import reference_for
from app.config import AdaptConfig, AssistGains, ImpedanceGains, bounds
from app.config_assist import AdaptRule, AfterMiss, FadeTurns, SeriesEnd
from app.learn.trajectory import TrajectoryModel
from app.metrics import Metrics


def demo_variability(model: TrajectoryModel, heading_speed: float) -> tuple[float, float]:
    """(d_T, d_N): the demonstrations' RMS standard deviation along T and N over the tube [m]."""
    reference = reference_for(model, heading_speed)
    tube = model.tube
    theta = reference.heading_at(tube.t)
    c, s = np.cos(theta), np.sin(theta)
    out = []
    for v in (np.column_stack([c, s]), np.column_stack([-s, c])):  # T and N of (19)
        var = np.einsum("ni,nij,nj->n", v, tube.cov, v)
        out.append(float(np.sqrt(np.mean(var))))
    return out[0], out[1]


def run_errors(metrics: Metrics) -> tuple[float, float]:
    """(e_T, e_N) of one run [m]; the run must have been evaluated against a model."""
    if metrics.rms_dev_t is None or metrics.rms_dev_n is None:
        raise ValueError("the run has no T-N deviation (no model): it cannot adapt the gains")
    miss = 0.0 if metrics.success else metrics.final_distance_to_b  # direction unknown: both
    return metrics.rms_dev_t + miss, metrics.rms_dev_n + miss


def normalised_error(error: float, spread: float, config: AdaptConfig) -> float:
    """eps = min(max(0, e - b d) / d, eps_max)."""
    return min(max(0.0, error - config.dead_band * spread) / spread, config.max_error)


def _level(gains: ImpedanceGains, eps: float, gain: float, config: AdaptConfig) -> ImpedanceGains:
    """k' = clip(f k + g eps, k_min, k_max); m, c, k scaled by k'/k."""
    k = min(max(config.forgetting * gains.k + gain * eps, config.k_min), config.k_max)
    return scaled_gains(gains, k / gains.k)


def scaled_gains(gains: ImpedanceGains, r: float) -> ImpedanceGains:
    """m, c and k multiplied by r (so (31) and (32) keep their values), r limited further where
    m, c or k would leave the bounds of :class:`ImpedanceGains`."""
    for name in ("m", "c", "k"):
        lo, hi = bounds(ImpedanceGains, name)
        value = getattr(gains, name)
        r = min(r, hi / value) if hi is not None else r
        r = max(r, math.nextafter(lo / value, math.inf)) if lo else r  # gt: strictly above
    scaled = {}
    for name in ("m", "c", "k"):  # and kept within them after rounding (one ulp either way)
        lo, hi = bounds(ImpedanceGains, name)
        value = getattr(gains, name) * r
        value = min(value, hi) if hi is not None else value
        scaled[name] = max(value, math.nextafter(lo, math.inf)) if lo is not None else value
    return ImpedanceGains(**scaled)


def succeeded(metrics: Metrics, config: AdaptConfig, time_limit: float | None) -> bool:
    """The progressive rule's success: the token in B within the time allowance (the config's,
    else ``time_limit``, else any time)."""
    allowance = config.time_allowance if config.time_allowance is not None else time_limit
    if not metrics.success:
        return False
    return allowance is None or metrics.time_to_b is None or metrics.time_to_b <= allowance


def progressive_k(
    k: float, success: bool, k_ok: float | None, reversals: int, config: AdaptConfig
) -> float:
    """The progressive rule's next stiffness of one direction (module doc) [N/m]."""
    if success:
        step = config.fade_factor ** (0.5**reversals)  # each miss after a success halves it
        new = step * k  # down after a success
    elif k_ok is not None and k < k_ok:
        new = min(config.miss_factor * k, k_ok)  # back to the least help that worked
    else:
        new = config.miss_factor * k  # up after a miss
    return min(max(new, config.floor), config.ceiling)


def _ratio(metrics: Metrics, spread: tuple[float, float]) -> tuple[float, float]:
    """(e_T / d_T, e_N / d_N): how far the child strayed along T and N, in the demonstrations'
    own standard deviations (inf where the run has no T-N deviation)."""
    if metrics.rms_dev_t is None or metrics.rms_dev_n is None:
        return math.inf, math.inf
    return metrics.rms_dev_t / spread[0], metrics.rms_dev_n / spread[1]


SIDES = ("tangential", "normal")


def _lowered(gains: AssistGains, than: AssistGains) -> list[str]:
    """The directions in which ``gains`` has a lower stiffness than ``than``."""
    return [side for side in SIDES if getattr(gains, side).k < getattr(than, side).k]


def _in_turn(
    runs: list[tuple[AssistGains, Metrics, bool]],
    split: int,
    config: AdaptConfig,
    spread: tuple[float, float],
) -> AssistGains | None:
    """The next gains when the directions fade in turn, once the run at index ``split``
    missed after a success (module doc); None where the rule is the together one's (a miss
    at the level that last worked)."""
    gains, metrics, ok = runs[-1]
    last_ok = next(g for g, _, worked in reversed(runs) if worked)
    if not ok:  # back to the last help that worked, unless nothing had been taken away
        if not _lowered(gains, last_ok):
            return None
        return AssistGains(tangential=last_ok.tangential, normal=last_ok.normal)
    misses = {side: 0 for side in SIDES}  # the misses in which each direction had faded
    tried: str | None = None  # the direction faded last since the split
    for i in range(split, len(runs)):
        before = next(g for g, _, worked in reversed(runs[:i]) if worked)
        lowered = _lowered(runs[i][0], before)
        if i > split and len(lowered) == 1:
            tried = lowered[0]
        if not runs[i][2]:
            for side in lowered:
                misses[side] += 1
    if tried is None:  # the first turn: the direction the child held best, in the demos' sd
        r_t, r_n = _ratio(metrics, spread)
        side = "normal" if r_n < r_t else "tangential"
    else:
        side = "normal" if tried == "tangential" else "tangential"
    out = {s: getattr(gains, s) for s in SIDES}
    for turn in (side, *(s for s in SIDES if s != side)):  # the other one if it is at the floor
        imp: ImpedanceGains = getattr(gains, turn)
        k = imp.k * config.fade_factor ** (0.5 ** misses[turn])  # halved per miss (Levitt 1971)
        k = min(max(k, config.floor), config.ceiling)
        if k < imp.k:
            out[turn] = scaled_gains(imp, k / imp.k)
            break
    return AssistGains(**out)


def _progressive(
    gains: AssistGains,
    run_metrics: Metrics,
    config: AdaptConfig,
    time_limit: float | None,
    earlier: Sequence[tuple[AssistGains, Metrics]],
    spread: Callable[[], tuple[float, float]],
) -> AssistGains:
    runs = [(g, m, succeeded(m, config, time_limit)) for g, m in (*earlier, (gains, run_metrics))]
    success = runs[-1][2]
    first = next((i for i, (_, _, ok) in enumerate(runs) if ok), len(runs))
    split = next((i for i in range(first + 1, len(runs)) if not runs[i][2]), None)
    if config.turns is FadeTurns.IN_TURN and split is not None:
        turned = _in_turn(runs, split, config, spread())
        if turned is not None:
            return turned
    worked = [g for g, _, ok in runs if ok]
    reversals = sum(not ok for _, _, ok in runs[first:])  # misses after the first success
    out = {}
    for side in SIDES:
        imp: ImpedanceGains = getattr(gains, side)
        k_ok = min((getattr(g, side).k for g in worked), default=None)
        k = progressive_k(imp.k, success, k_ok, reversals, config)
        out[side] = scaled_gains(imp, k / imp.k)
    return AssistGains(**out)


def next_gains(
    gains: AssistGains,
    run_metrics: Metrics,
    model: TrajectoryModel,
    config: AdaptConfig,
    *,
    heading_speed: float,
    time_limit: float | None = None,
    earlier: Sequence[tuple[AssistGains, Metrics]] = (),
) -> AssistGains:
    """The gains of the next run after a run with ``run_metrics`` under ``gains``; ``earlier``:
    the series' runs before it (gains, metrics), oldest first; ``time_limit``: the trial's, the
    default time allowance of the progressive rule [s]."""
    if config.after_miss is AfterMiss.HOLD and not worked(run_metrics, config, time_limit):
        return gains  # the therapist holds the level after a miss
    if config.rule is AdaptRule.PROGRESSIVE:
        spread = lambda: demo_variability(model, heading_speed)  # noqa: E731 - only if needed
        return _progressive(gains, run_metrics, config, time_limit, earlier, spread)
    d_t, d_n = demo_variability(model, heading_speed)
    e_t, e_n = run_errors(run_metrics)
    eps_t, eps_n = normalised_error(e_t, d_t, config), normalised_error(e_n, d_n, config)
    return AssistGains(  # no longer a Table 1 row: no preset name
        tangential=_level(gains.tangential, eps_t, config.gain_t, config),
        normal=_level(gains.normal, eps_n, config.gain_n, config),
    )


def worked(metrics: Metrics, config: AdaptConfig, time_limit: float | None) -> bool:
    """A run of a series worked: within the allowance (progressive rule), or in B (error)."""
    if config.rule is AdaptRule.PROGRESSIVE:
        return succeeded(metrics, config, time_limit)
    return metrics.success


def series_end_gains(
    runs: Sequence[tuple[AssistGains, Metrics]], config: AdaptConfig, time_limit: float | None
) -> AssistGains:
    """The gains in use once a series of ``runs`` (gains, metrics; oldest first) is over: the
    last run's, or with ``after_series = "last_success"`` those of the last run that worked
    (the last run's if none did)."""
    if not runs:
        raise ValueError("a series without runs has no gains to end on")
    if config.after_series is SeriesEnd.LAST_SUCCESS:
        for gains, metrics in reversed(runs):
            if worked(metrics, config, time_limit):
                return gains
    return runs[-1][0]
