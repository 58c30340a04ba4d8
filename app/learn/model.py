"""The learnt demonstration model: GMM parameters plus the regressions derived from them.

``learn_trajectory`` is the whole learning step of the method: stack the trials on the common time
base (5), fit the GMM by EM (6)-(9); a :class:`TrajectoryModel` then evaluates GMR (10)-(16) at
any time and gives the variability tube and the component ellipses to draw.

What cannot be learnt from is refused with a :class:`LearningInputError` that says why and what
to do: no trial, a malformed, non-finite, jumping or motionless trial (see
:mod:`app.learn.dataset`), demonstrations too short for the time regularisation, a K larger than
the time base supports, and a fit whose parameters or tube are not finite (nothing non-finite is
ever handed on). One trial, or identical trials, are learnt: the regularisation keeps every
covariance positive definite and the tube is then the regularisation width;
the model's ``notes`` say so in sentences the console and the CLI show.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from app.config import LearnConfig
from app.learn.dataset import (
    DemonstrationSet,
    LearningInputError,
    check_demonstrations,
    common_time_base,
)
from app.learn.geometry import component_ellipses
from app.learn.gmm import TrajectoryGMM, max_components
from app.learn.gmr import GMRResult
from app.learn.trajectory import TrajectoryModel, Tube, regress, tube_time

TUBE_RATE_HZ = 100.0  # the stored tube: finer than any figure needs, small in the file
IDENTICAL = 1e-9  # [m]: resampled trials closer than this everywhere are identical copies
MAX_FLATTENING = 0.01  # the time regularisation may shrink the mean's slope by at most 1 %


def _mm(x: float) -> str:
    return f"{x * 1e3:.2f} mm"


def _seconds(x: float) -> str:
    return f"{x:.2f} s" if x >= 1.0 else f"{x * 1e3:.1f} ms"


def _notes(data: DemonstrationSet, config: LearnConfig, converged: bool, n_iter: int) -> list[str]:
    reg = f"reg_position = {_mm(config.reg_position)}"
    notes = []
    xy = data.positions()  # (M, N, 2)
    labels = data.labels or tuple(f"trial {i + 1}" for i in range(data.n_trials))
    if data.n_trials == 1:
        notes.append(
            f"one trial: the tube shows only the regularisation width ({reg}); record more "
            "trials for a meaningful variability"
        )
    else:
        # largest distance between two trials at one common time (the variability (16) shows)
        spread = float(np.hypot(*(xy[:, None] - xy[None, :]).transpose(3, 0, 1, 2)).max())
        if spread <= IDENTICAL:
            notes.append(
                f"the {data.n_trials} trials are identical: the tube shows only the "
                f"regularisation width ({reg}); record trials that differ for a meaningful "
                "variability"
            )
        elif spread < config.reg_position:
            notes.append(
                f"the {data.n_trials} trials differ by at most {_mm(spread)}, less than the "
                f"regularisation width ({reg}): the tube shows mostly the regularisation"
            )
        else:
            copies: set[int] = set()
            for a in range(data.n_trials):
                if a in copies:
                    continue
                same = [
                    b
                    for b in range(a + 1, data.n_trials)
                    if np.abs(xy[a] - xy[b]).max() <= IDENTICAL
                ]
                copies.update(same)
                if same:
                    one = len(same) == 1
                    notes.append(
                        f"{', '.join(labels[b] for b in same)} "
                        f"{'is a copy' if one else 'are copies'} of {labels[a]}: a copy adds no "
                        f"variability and weighs that path more; discard {'it' if one else 'them'}"
                        " unless meant"
                    )
    for label, n in zip(labels, data.samples_per_trial, strict=False):
        if n < data.n_samples:
            notes.append(
                f"{label} has only {n} samples for the {data.n_samples} of the common time "
                "base: between them its path is a straight-line interpolation"
            )
    if not converged:
        notes.append(
            f"EM did not converge in {n_iter} iterations (learn.max_iter): the fit may be poor; "
            "try another K"
        )
    return notes


def check_duration(data: DemonstrationSet, config: LearnConfig) -> None:
    """Refuse a time base too short for the time regularisation.

    With K = 1, (12) gives the slope ``S^Pt / S^t = C^Pt / (C^t + reg_time^2)``: the data's slope
    shrunk by ``C^t / (C^t + reg_time^2)``, C^t the variance of the time grid. When that shrinks
    it by more than ``MAX_FLATTENING`` the mean no longer follows the demonstrations (the trials
    last about as long as reg_time): refused, saying how long they must last.
    """
    c_t = float(np.var(data.time))  # C^t of the whole time base (ddof 0, as EM's M-step)
    rt2 = config.reg_time**2
    flattening = rt2 / (c_t + rt2)  # 1 - C^t / (C^t + rt^2), from (12)
    if flattening > MAX_FLATTENING:
        # C^t ~ T^2 / 12 for a uniform grid of duration T: the flattening is 1 % at T_min
        t_min = float(np.sqrt(12.0 * rt2 * (1.0 - MAX_FLATTENING) / MAX_FLATTENING))
        raise LearningInputError(
            f"the demonstrations last {_seconds(data.duration)} on average, too short for the "
            f"time regularisation (reg_time = {_seconds(config.reg_time)}): the learnt mean "
            f"would cover only {1.0 - flattening:.1%} of the demonstrated motion (they must "
            f"last {_seconds(t_min)} or more); record complete demonstrations from A to B, or "
            "lower learn.reg_time"
        )


def check_finite(model: TrajectoryModel, rate_hz: float = TUBE_RATE_HZ) -> GMRResult:
    """Refuse a model with a non-finite parameter or tube, or a covariance that is not positive
    definite (GMR (12)-(16) divides by and inverts them); returns its tube on the grid of
    ``rate_hz``. ``model`` may be unvalidated (``model_construct``): this check comes first."""
    k = len(model.priors)
    problems = []
    for name in ("priors", "means", "covariances"):
        value = np.asarray(getattr(model, name), float)
        bad = ~np.all(np.isfinite(value.reshape(k, -1)), axis=1)
        if bad.any():
            problems.append(
                f"{name} of component(s) {', '.join(str(i + 1) for i in np.flatnonzero(bad))} "
                "not finite"
            )
    if not problems:
        eig = np.linalg.eigvalsh(np.asarray(model.covariances, float))
        bad = eig.min(axis=1) <= 0
        if bad.any():
            problems.append(
                "covariances of component(s) "
                f"{', '.join(str(i + 1) for i in np.flatnonzero(bad))} not positive definite"
            )
    if not np.isfinite(model.log_likelihood) or not np.isfinite(model.duration):
        problems.append(
            f"{'log-likelihood' if np.isfinite(model.duration) else 'duration'} not finite"
        )
    tube = None
    if not problems:
        tube = regress(model.priors, model.means, model.covariances, model.duration,
                       model.covariance_rule, tube_time(model.duration, rate_hz))  # fmt: skip
        if not (np.all(np.isfinite(tube.mean)) and np.all(np.isfinite(tube.covariance))):
            problems.append("GMR tube not finite")
        elif not np.all(np.isfinite(component_ellipses(model.means, model.covariances, 1.0, 8))):
            problems.append("component ellipses not finite")
    if problems:
        raise LearningInputError(
            f"the fit gave unusable values ({'; '.join(problems)}), so nothing was learnt; "
            "try another K, or look for an outlying trial and discard it"
        )
    return tube


def learn_trajectory(
    trials: Sequence[tuple[np.ndarray, np.ndarray]],
    config: LearnConfig,
    labels: Sequence[str] | None = None,
    trial_ids: Sequence[int] | None = None,
    version: int = 1,
) -> TrajectoryModel:
    """Fit the model to trials given as (t, master_xy) pairs.

    ``labels`` name the trials in messages and notes (default ``trial 1``, ``trial 2``, ...);
    ``trial_ids`` are stored with the model (default 1, 2, ...), as is its ``version``.
    Raises :class:`LearningInputError` if the trials cannot be learnt from (the message says why
    and what to do); the model's ``notes`` say what it does not show.
    """
    data = common_time_base(trials, config.fit_rate_hz, labels)  # D of (5)
    check_demonstrations(trials, data.labels)
    check_duration(data, config)
    k, k_max = config.n_components, max_components(data.n_samples)
    if k > k_max:
        raise LearningInputError(
            f"K = {k} is too large for these demonstrations: their common time base has "
            f"{data.n_samples} samples ({_seconds(data.duration)} at {config.fit_rate_hz:g} Hz) "
            "and "
            f"each Gaussian needs at least 2 of them, so the data supports at most K = {k_max}; "
            f"learn with K <= {k_max}, or record longer demonstrations"
        )
    gmm = TrajectoryGMM(
        n_components=k,
        reg_position=config.reg_position,
        reg_time=config.reg_time,
        max_iter=config.max_iter,
        tol=config.tol,
    )
    with threadpool_limits(1):  # one BLAS thread: a fit never competes with the 1 kHz loop
        gmm.fit(data.data)  # EM of (6)-(9)
    fields = dict(
        n_components=k,
        priors=gmm.priors_,
        means=gmm.means_,
        covariances=gmm.covariances_,
        duration=data.duration,
        log_likelihood=gmm.log_likelihood_,
        converged=gmm.converged_,
        n_iter=gmm.n_iter_,
        covariance_rule=config.covariance_rule,
        version=version,
        trial_ids=list(range(1, len(trials) + 1) if trial_ids is None else trial_ids),
        notes=_notes(data, config, gmm.converged_, gmm.n_iter_),
    )
    tube = check_finite(TrajectoryModel.model_construct(**fields),
                        min(config.fit_rate_hz, TUBE_RATE_HZ))  # fmt: skip
    return TrajectoryModel(**fields, tube=Tube(t=tube.t, mean=tube.mean, cov=tube.covariance))
