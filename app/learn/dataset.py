"""The demonstration data set D of (5) on a common time base.

Trials end at different times, so they are put on one time base before stacking. We use linear
time normalisation: trial m of duration T_m is resampled at N equally spaced phases
``s_n = n / (N - 1)`` and given the time ``s_n * T_bar``, where ``T_bar`` is the mean duration of
the trials and N = round(T_bar * fit_rate) + 1. Every trial then contributes exactly N samples, as
in (5), and the learnt trajectory lasts the average demonstration time. Linear interpolation of
the 1 kHz samples is used for the resampling.

A trial that cannot be used is refused with a :class:`LearningInputError` naming it (``trial 1``
is the first trial given, unless ``labels`` say otherwise, e.g. the console's trial numbers).
:func:`common_time_base` refuses what cannot be stacked: wrong shapes, fewer than 2 samples,
NaN or infinite values, sample times that do not increase. :func:`check_demonstrations` (called
by :func:`app.learn.model.learn_trajectory` before fitting) refuses what is no demonstration:

- a *jump*: one sample step longer than ``JUMP_MIN_STEP`` and faster than ``JUMP_SPEED``, which
  no hand moving the master makes (a recording fault);
- *no motion*: the handle stayed within ``MIN_MOTION`` on both axes. Every such trial is named in
  one message (discard them); if no trial moved at all, the message says so instead.

A fit from one trial, or from identical trials, is sound (the GMM's regularisation keeps every
covariance positive definite), so those are not refused: the model's ``notes``
says what such a model does and does not show.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MIN_MOTION = 1e-3  # [m]: a trial whose handle stayed within this on both axes did not move
JUMP_SPEED = 20.0  # [m/s]: beyond any hand (a child's reach is < 1 m/s, the simulation's < 10)
JUMP_MIN_STEP = 0.01  # [m]: and a jump is a macroscopic step, not sample noise at a high rate


class LearningInputError(ValueError):
    """The trials cannot be learnt from; the message says why."""


@dataclass(frozen=True)
class DemonstrationSet:
    """D of (5) as rows ``[x1, x2, t]`` (M*N x 3), with the common time base."""

    data: np.ndarray
    n_trials: int
    n_samples: int
    duration: float
    labels: tuple[str, ...] = ()  # the trials' names in messages ("trial 3")
    samples_per_trial: tuple[int, ...] = ()  # recorded samples of each trial (before resampling)

    @property
    def time(self) -> np.ndarray:
        """The common time grid (N,) [s]."""
        return self.data[: self.n_samples, 2]

    def positions(self) -> np.ndarray:
        """The resampled positions as (M, N, 2): trial m at the common times."""
        return self.data[:, :2].reshape(self.n_trials, self.n_samples, 2)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _are(n: int, word: str) -> str:
    return f"{_plural(n, word)} {'is' if n == 1 else 'are'}"


def _labels(n: int, labels: Sequence[str] | None) -> tuple[str, ...]:
    out = tuple(labels) if labels is not None else tuple(f"trial {i + 1}" for i in range(n))
    if len(out) != n:
        raise ValueError(f"{len(out)} labels for {n} trials")
    return out


def _check_trial(label: str, t: np.ndarray, xy: np.ndarray) -> None:
    """Refuse a trial that is malformed or not finite (see the module's docstring)."""
    if t.ndim != 1 or xy.shape != (t.size, 2):
        raise LearningInputError(
            f"{label}: t must be (N,) and xy (N, 2), got {t.shape} and {xy.shape}"
        )
    if t.size < 2:
        raise LearningInputError(f"{label}: needs at least 2 samples, has {t.size}")
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        raise LearningInputError(
            f"{label}: {_are(int(bad_t.sum()), 'sample time')} NaN or infinite (the first is "
            f"sample {int(np.argmax(bad_t))}): a recording fault; discard the trial"
        )
    bad_xy = ~np.all(np.isfinite(xy), axis=1)
    if bad_xy.any():
        first = int(np.argmax(bad_xy))
        raise LearningInputError(
            f"{label}: {_are(int(bad_xy.sum()), 'handle position')} NaN or "
            f"infinite (the first at t = {t[first]:.3f} s): a recording fault; discard the trial"
        )
    if np.any(np.diff(t) <= 0):
        raise LearningInputError(f"{label}: sample times must increase")


def check_demonstrations(
    trials: Sequence[tuple[np.ndarray, np.ndarray]], labels: Sequence[str] | None = None
) -> None:
    """Refuse trials (already accepted by :func:`common_time_base`) that are no demonstration:
    a jump, or a handle that did not move (see the module's docstring)."""
    labels = _labels(len(trials), labels)
    arrays = [(np.asarray(t, float), np.asarray(xy, float)) for t, xy in trials]
    for label, (t, xy) in zip(labels, arrays, strict=True):
        _check_jump(label, t, xy)
    extent = [float(np.ptp(xy, axis=0).max()) for _t, xy in arrays]
    still = [i for i, e in enumerate(extent) if e < MIN_MOTION]
    if not still:
        return
    moved = f"{MIN_MOTION * 1e3:g} mm"
    widest = max(extent[i] for i in still) * 1e3
    if len(still) == len(arrays):
        where = "the trial" if len(arrays) == 1 else f"any of the {len(arrays)} trials"
        raise LearningInputError(
            f"the handle did not move in {where} (it "
            f"stayed within {widest:.2f} mm; a demonstration moves it more than {moved}): "
            "there is no path to learn; record a demonstration that carries the token from "
            "A to B"
        )
    names = ", ".join(labels[i] for i in still)
    them = "it" if len(still) == 1 else "them"
    raise LearningInputError(
        f"{names}: the handle did not move (it stayed within {widest:.2f} mm; a "
        f"demonstration moves it more than {moved}): no path to learn from; discard {them}"
    )


def _check_jump(label: str, t: np.ndarray, xy: np.ndarray) -> None:
    dt = np.diff(t)
    step = np.hypot(*np.diff(xy, axis=0).T)
    speed = step / dt
    jumps = (step > JUMP_MIN_STEP) & (speed > JUMP_SPEED)
    if jumps.any():
        i = int(np.argmax(np.where(jumps, step, 0.0)))
        raise LearningInputError(
            f"{label}: the handle jumped {step[i] * 1e3:.1f} mm in {dt[i] * 1e3:.1f} ms, from "
            f"t = {t[i]:.3f} s to {t[i + 1]:.3f} s ({speed[i]:.0f} m/s; no hand moves faster "
            f"than {JUMP_SPEED:.0f} m/s): a recording fault, not a demonstration; discard the "
            "trial"
        )


def common_time_base(
    trials: Sequence[tuple[np.ndarray, np.ndarray]],
    fit_rate_hz: float,
    labels: Sequence[str] | None = None,
) -> DemonstrationSet:
    """Stack trials given as (t (N_m,), xy (N_m, 2)) onto the normalised time base.

    ``labels`` name the trials in messages (default ``trial 1``, ``trial 2``, ... in order).
    """
    if len(trials) == 0:
        raise LearningInputError("no demonstrations to learn from: record at least one trial")
    labels = _labels(len(trials), labels)
    arrays = [(np.asarray(t, float), np.asarray(xy, float)) for t, xy in trials]
    for label, (t, xy) in zip(labels, arrays, strict=True):
        _check_trial(label, t, xy)
    durations = [t[-1] - t[0] for t, _xy in arrays]
    t_bar = float(np.mean(durations))  # T_bar, the mean duration (5)
    n = max(2, int(round(t_bar * fit_rate_hz)) + 1)
    phase = np.linspace(0.0, 1.0, n)  # s_n = n / (N - 1) of (5)
    blocks = []
    for t, xy in arrays:
        tq = t[0] + phase * (t[-1] - t[0])
        blocks.append(
            np.column_stack([np.interp(tq, t, xy[:, 0]), np.interp(tq, t, xy[:, 1]), phase * t_bar])
        )  # one block of D (5): [x1, x2, s_n T_bar]
    return DemonstrationSet(
        np.vstack(blocks), len(arrays), n, t_bar, labels, tuple(t.size for t, _xy in arrays)
    )
