"""Help that fades (beyond the paper): the impedance levels updated after each assisted run from
that run's errors, error-based with a forgetting factor (Emken et al. 2007: ``u_{i+1} = f u_i +
g e_i``; Wolbrecht et al. 2008: assistance as needed with a forgetting term).

Per direction D in {T, N}, with the demonstrations' own standard deviation d_D along D (the RMS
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
who fails more. The safety layer still caps whatever the gains command.
"""

from __future__ import annotations

import math

import numpy as np

from app.assist.reference import reference_for
from app.config import AdaptConfig, AssistGains, ImpedanceGains, bounds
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
    """k' = clip(f k + g eps, k_min, k_max); m, c, k scaled by k'/k, the factor limited further
    where m, c or k would leave the bounds of :class:`ImpedanceGains`."""
    k = min(max(config.forgetting * gains.k + gain * eps, config.k_min), config.k_max)
    r = k / gains.k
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


def next_gains(
    gains: AssistGains,
    run_metrics: Metrics,
    model: TrajectoryModel,
    config: AdaptConfig,
    *,
    heading_speed: float,
) -> AssistGains:
    """The gains of the next run after a run with ``run_metrics`` under ``gains``."""
    d_t, d_n = demo_variability(model, heading_speed)
    e_t, e_n = run_errors(run_metrics)
    eps_t, eps_n = normalised_error(e_t, d_t, config), normalised_error(e_n, d_n, config)
    return AssistGains(  # no longer a Table 1 row: no preset name
        tangential=_level(gains.tangential, eps_t, config.gain_t, config),
        normal=_level(gains.normal, eps_n, config.gain_n, config),
    )
