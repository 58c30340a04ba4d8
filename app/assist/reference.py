"""The moving target mu_t and its T-N frame, from the learnt model: (17)-(18).

The heading (18) comes from the analytic time derivative of the GMR mean (not a finite difference
of a near-stationary mean) and is held while the mean is slower than ``heading_speed``, so the
frame stays defined at the start and the end of the task. :class:`TargetTable` precomputes target
and frame on the control grid for the 1 kHz loop.
"""

from __future__ import annotations

import numpy as np

from app.assist.frame import heading, to_tn_vector
from app.learn.geometry import tube_outline
from app.learn.trajectory import TrajectoryModel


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
        self.theta = reference.heading_at(self.t)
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
    """The learnt trajectory as the controller sees it: target and T-N frame at any time.

    The held heading depends on the whole time course of the mean, so it is computed once on a
    1 kHz grid over the time base and looked up (interpolated) at the times asked for: the same
    time always gets the same heading, however it is queried.
    """

    HEADING_GRID_HZ = 1000.0

    def __init__(self, model: TrajectoryModel, heading_speed: float) -> None:
        self.model = model
        self.heading_speed = heading_speed
        n = max(2, int(round(model.duration * self.HEADING_GRID_HZ)) + 1)
        self._grid = np.arange(n) / self.HEADING_GRID_HZ
        velocity = model.regress(self._grid, covariance=False).velocity
        self._theta = np.unwrap(heading(velocity, heading_speed))

    def heading_at(self, t: np.ndarray) -> np.ndarray:
        """The held heading theta_t of (18) at times t (any order) [rad]."""
        return np.interp(np.asarray(t, float), self._grid, self._theta)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Target mu_t (n, 2) and heading theta_t (n,) at times t.

        At the control grid's times this is exactly what :class:`TargetTable` holds.
        """
        return self.model.regress(t, covariance=False).mean, self.heading_at(t)

    def to_tn(
        self,
        t: np.ndarray,
        master_xy: np.ndarray,
        forces_xy: dict[str, np.ndarray],
        mean: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Deviation of the master from mu_t (22) and each force (21) in the T-N frame at model
        times t, (n, 2) each; ``mean``: mu_t at t if already regressed (the same GMR mean)."""
        if mean is None:
            mean, theta = self.at(t)
        else:
            theta = self.heading_at(t)
        forces = {name: to_tn_vector(theta, f) for name, f in forces_xy.items()}
        return to_tn_vector(theta, master_xy - mean), forces

    def table(self, dt: float) -> TargetTable:
        """The per-step table for a control loop of period dt."""
        return TargetTable(self, dt)

    def tube_borders(self, n_sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """Left and right borders of the tube at n_sigma along the mean's normal (Fig. 8c)."""
        tube = self.model.tube
        return tube_outline(tube.mean, tube.cov, self.heading_at(tube.t), n_sigma)


def reference_for(model: TrajectoryModel, heading_speed: float) -> ReferenceTrajectory:
    """The reference of ``model``, built once per model and heading speed and kept on the model.

    Re-learning evaluates every trial against one model and each assisted run is recorded and
    then evaluated against it: they share one reference (its heading grid costs a few ms).
    """
    return model.derived(
        ("reference", heading_speed), lambda: ReferenceTrajectory(model, heading_speed)
    )
