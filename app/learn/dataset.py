"""The demonstration data set D of (5) on a common time base.

Trials end at different times, so they are put on one time base before stacking. We use linear
time normalisation: trial m of duration T_m is resampled at N equally spaced phases
``s_n = n / (N - 1)`` and given the time ``s_n * T_bar``, where ``T_bar`` is the mean duration of
the trials and N = round(T_bar * fit_rate) + 1. Every trial then contributes exactly N samples, as
in (5), and the learnt trajectory lasts the average demonstration time. Linear interpolation of
the 1 kHz samples is used for the resampling.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class LearningInputError(ValueError):
    """The trials cannot be learnt from; the message says why."""


@dataclass(frozen=True)
class DemonstrationSet:
    """D of (5) as rows ``[x1, x2, t]`` (M*N x 3), with the common time base."""

    data: np.ndarray
    n_trials: int
    n_samples: int
    duration: float

    @property
    def time(self) -> np.ndarray:
        """The common time grid (N,) [s]."""
        return self.data[: self.n_samples, 2]


def common_time_base(
    trials: Sequence[tuple[np.ndarray, np.ndarray]], fit_rate_hz: float
) -> DemonstrationSet:
    """Stack trials given as (t (N_m,), xy (N_m, 2)) onto the normalised time base."""
    if len(trials) == 0:
        raise LearningInputError("no demonstrations to learn from: record at least one trial")
    durations = []
    for i, (t, xy) in enumerate(trials):
        t, xy = np.asarray(t, float), np.asarray(xy, float)
        if t.ndim != 1 or xy.shape != (t.size, 2):
            raise LearningInputError(f"trial {i}: t must be (N,) and xy (N, 2)")
        if t.size < 2:
            raise LearningInputError(f"trial {i}: needs at least 2 samples, has {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xy))):
            raise LearningInputError(f"trial {i}: samples contain NaN or infinity")
        if np.any(np.diff(t) <= 0):
            raise LearningInputError(f"trial {i}: sample times must increase")
        durations.append(t[-1] - t[0])
    t_bar = float(np.mean(durations))
    n = max(2, int(round(t_bar * fit_rate_hz)) + 1)
    phase = np.linspace(0.0, 1.0, n)
    blocks = []
    for t, xy in trials:
        t = np.asarray(t, float)
        xy = np.asarray(xy, float)
        tq = t[0] + phase * (t[-1] - t[0])
        blocks.append(
            np.column_stack([np.interp(tq, t, xy[:, 0]), np.interp(tq, t, xy[:, 1]), phase * t_bar])
        )
    return DemonstrationSet(np.vstack(blocks), len(trials), n, t_bar)
