"""The moving target mu_t and its T-N frame, from the learnt model: (17)-(18).

The heading (18) comes from the analytic time derivative of the GMR mean (not a finite difference
of a near-stationary mean) and is held while the mean is slower than ``heading_speed``, so the
frame stays defined at the start and the end of the task. :class:`TargetTable` precomputes target
and frame on the control grid for the 1 kHz loop.
"""

from __future__ import annotations

import numpy as np

from app.assist.frame import heading
from app.learn.geometry import tube_outline
from app.learn.model import TrajectoryModel


class TargetTable:
    """mu_t, its velocity and the heading on the control grid: the loop's GMR query.

    Row k is time ``k * dt`` for k = 0..n; beyond the end the final target is held at rest.
    ``rows[k]`` is a tuple ``(mu1, mu2, dmu1, dmu2, cos theta, sin theta)``: a list of tuples is the
    cheapest per-step look-up in Python.
    """

    def __init__(self, reference: ReferenceTrajectory, dt: float) -> None:
        n = max(1, int(round(reference.model.duration / dt)))
        self.dt, self.duration = dt, n * dt
        self.t = np.arange(n + 1) * dt
        res = reference.model.regress(self.t, covariance=False)
        self.mean, self.velocity = res.mean, res.velocity
        self.theta = heading(res.velocity, reference.heading_speed)
        cols = np.column_stack([self.mean, self.velocity, np.cos(self.theta), np.sin(self.theta)])
        self.rows: list[tuple[float, ...]] = [tuple(r) for r in cols.tolist()]
        last = self.rows[-1]
        self.hold = (last[0], last[1], 0.0, 0.0, last[4], last[5])  # arrived: target at rest

    def __len__(self) -> int:
        return len(self.rows)

    def row(self, k: int) -> tuple[float, ...]:
        """Row for step k; past the end, the held final target."""
        rows = self.rows
        return rows[k] if k < len(rows) else self.hold


class ReferenceTrajectory:
    """The learnt trajectory as the controller sees it: target and T-N frame at any time."""

    def __init__(self, model: TrajectoryModel, heading_speed: float) -> None:
        self.model = model
        self.heading_speed = heading_speed

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Target mu_t (n, 2) and heading theta_t (n,) at ascending times t.

        At the control grid's times this is exactly what :class:`TargetTable` holds.
        """
        res = self.model.regress(t, covariance=False)
        return res.mean, heading(res.velocity, self.heading_speed)

    def table(self, dt: float) -> TargetTable:
        """The per-step table for a control loop of period dt."""
        return TargetTable(self, dt)

    def tube_borders(self, n_sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """Left and right borders of the tube at n_sigma along the mean's normal (Fig. 8c)."""
        res = self.model.tube()
        return tube_outline(
            res.mean, res.covariance, heading(res.velocity, self.heading_speed), n_sigma
        )
